"""Robust sphere fit: RANSAC on 4-point algebraic fits, then robust geometric least squares.

Pure numpy/scipy; reusable on any point set (camera frame expected for the visibility test).

Model. A sphere of centre ``c`` and radius ``r``; a point's geometric residual is
``e_i = ||p_i - c|| - r`` [m].

1. Hypotheses (algebraic). ``||p||² + D·p + G = 0`` is linear in ``(D, G)``: four points give
   the 4x4 system ``[p_i, 1] (D, G) = -||p_i||²``, solved for many random quadruples at once
   (batched ``np.linalg.solve``); ``c = -D/2``, ``r² = ||c||² - G``. Points are centred and
   scaled first so the systems are well conditioned.
2. Scoring (MSAC). Over a random subsample of at most ``max_points`` points, each hypothesis
   scores ``Σ min(e_i², τ²)``, where a point also counts as an outlier (τ²) unless it lies
   on the half of the sphere that faces the camera, ``(p_i - c)·p_i < 0``: the camera sees
   only the near hemisphere, so a concave fit (a sphere in front of the points, or one
   through a table and the ball's rim) cannot win. Hypotheses with a radius outside
   ``radius_range`` (or far from a known radius) are dropped before scoring, which is what
   keeps a plane (an infinite-radius sphere) from capturing the fit.
3. Refinement. Robust least squares ``Σ ρ(e_i²)`` (``loss="soft_l1"``, scale ``τ/2.5``) over
   the inliers, with the analytic Jacobian ``∂e_i/∂c = -(p_i - c)/||p_i - c||``,
   ``∂e_i/∂r = -1`` (known radius: only ``c`` free), by reweighted Gauss-Newton
   (:mod:`.irls`) or ``scipy.optimize.least_squares`` (``solver="scipy"``), which agree.
   Optionally (``lateral``) the Kinect v2 model: the expected depth bias of lateral pixel
   noise is removed and each point weighted by its σ (:mod:`.lateral`); and (``silhouette``)
   the box's silhouette edges join as measurements (:mod:`.silhouette`).
4. Uncertainty. ``Σ = s² (JᵀJ)⁻¹`` with ``s² = Σ e_i² / (n - k)`` at the solution (k = 4
   free, 3 with a known radius; residuals normalised when weighted). On a small cap the
   radius and the centre's depth trade off and ``Σ`` grows; fits whose centre sigma exceeds
   ``max_center_sigma`` are refused.

>>> rng = np.random.default_rng(0)
>>> d = rng.normal(size=(300, 3)); d /= np.linalg.norm(d, axis=1, keepdims=True)
>>> d[:, 2] = -np.abs(d[:, 2])                       # near hemisphere only
>>> fit = fit_sphere(np.array([0.0, 0.0, 1.5]) + 0.05 * d, rng)
>>> bool(np.allclose(fit.center, [0, 0, 1.5], atol=1e-6)), round(fit.radius, 6)
(True, 0.05)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Annotated

import numpy as np

from vlink.errors import InputError, VlinkError
from vlink.localizer.irls import robust_gauss_newton
from vlink.localizer.lateral import depth_bias, kinect_sigma
from vlink.localizer.options import (
    Loss,
    MethodOptions,
    Positive,
    RadiusRange,
    Share,
    Solver,
    at_least,
    number,
    rule,
)
from vlink.localizer.silhouette import SilhouettePrior


class SphereFitRefused(VlinkError):
    """No acceptable sphere in the points; the message says why (one line)."""


@dataclass(frozen=True)
class SphereFit:
    """An accepted sphere fit.

    Attributes:
        center: (3,) [m], in the frame of the input points.
        radius: [m] (the known radius when one was given).
        cov: (3, 3) covariance of ``center`` [m²].
        radius_sigma: standard deviation of ``radius`` [m] (0 for a known radius).
        inliers: (N,) bool over the input points.
        residual_rms: RMS geometric residual of the inliers [m].
    """

    center: np.ndarray
    radius: float
    cov: np.ndarray
    radius_sigma: float
    inliers: np.ndarray
    residual_rms: float

    @cached_property
    def n_inliers(self) -> int:
        return int(np.count_nonzero(self.inliers))


class FitOptions(MethodOptions):
    """The sphere fit's thresholds (steps 1-4 of the module docstring).

    Attributes:
        radius_range: accepted radii [m] (hypotheses and final fit).
        inlier_tol: τ, the residual [m] that separates inliers from outliers.
        n_hypotheses: RANSAC quadruples drawn.
        max_points: points scored per hypothesis and used in the refinement (subsampled).
        min_inliers, min_inlier_fraction: support the fit needs (count; share of N).
        max_residual: largest accepted RMS residual of the inliers [m].
        max_center_sigma: largest accepted standard deviation of a centre coordinate [m].
        max_incidence_deg: largest angle [deg] between a point's ray and the sphere's
            normal for the point to count as an inlier.
        lateral_iterations: bias-removal and refinement rounds of the Kinect model.
        loss: robust loss, as ``scipy.optimize.least_squares`` names them (``"soft_l1"``,
            ``"huber"``, ``"cauchy"``, ``"linear"``).
        solver: ``"irls"`` (reweighted Gauss-Newton on the same objective) or ``"scipy"``
            (``least_squares``, trust region); they agree to micrometres.
    """

    radius_range: RadiusRange = (0.02, 0.15)
    inlier_tol: Positive = 0.008
    n_hypotheses: Annotated[int, rule(at_least(1))] = 64
    max_points: Annotated[int, rule(at_least(4))] = 250
    min_inliers: Annotated[int, rule(at_least(0))] = 12
    min_inlier_fraction: Share = 0.2
    max_residual: Positive = 0.006
    max_center_sigma: Positive = 0.01
    max_incidence_deg: Annotated[float, rule(number(0.0, 90.0, open_lo=True))] = 80.0
    lateral_iterations: Annotated[int, rule(at_least(0))] = 1
    loss: Loss = "soft_l1"
    solver: Solver = "irls"


_DEFAULT_FIT = FitOptions()


def _hypotheses(Q: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Algebraic spheres through quadruples ``Q[idx]`` (M, 4): centres (M', 3), radii (M',)."""
    P4 = Q[idx]  # (M, 4, 3)
    A = np.concatenate([P4, np.ones((*P4.shape[:2], 1))], axis=2)  # (M, 4, 4)
    b = -np.einsum("mij,mij->mi", P4, P4)  # (M, 4)
    ok = np.abs(np.linalg.det(A)) > 1e-6
    if not np.any(ok):
        return np.zeros((0, 3)), np.zeros(0)
    x = np.linalg.solve(A[ok], b[ok][..., None])[..., 0]  # (M', 4)
    c = -0.5 * x[:, :3]
    r2 = np.einsum("mi,mi->m", c, c) - x[:, 3]
    good = r2 > 0
    return c[good], np.sqrt(r2[good])


def _msac_cost(S: np.ndarray, c: np.ndarray, r: np.ndarray | float, tol: float) -> np.ndarray:
    """MSAC costs (M,) of spheres (c (M, 3), r (M,) or scalar) over points S (N, 3) [m²].

    ``cost_m = Σ_i min(e_mi², τ²)`` over the points on the sphere's near half, ``τ²`` for
    the others, with ``e_mi = ||p_i - c_m|| - r_m``. ``||p - c||² = ||p||² - 2 c·p + ||c||²``
    and the facing test ``(p - c)·p < 0`` (i.e. ``c·p > ||p||²``) come from one (M, N)
    product; the (M, N) work is done in place (this is RANSAC's hot loop).
    """
    pp = np.einsum("nk,nk->n", S, S)  # (N,)
    cp = c @ S.T  # (M, N)
    tol2 = tol**2
    back = (cp <= pp) * tol2  # (M, N): τ² where the point is on the far half, else 0
    e = cp * -2.0
    e += pp
    e += np.einsum("mk,mk->m", c, c)[:, None]  # ||p - c||²
    np.maximum(e, 0.0, out=e)
    np.sqrt(e, out=e)
    e -= np.asarray(r, dtype=np.float64).reshape(-1, 1)  # e_mi
    np.multiply(e, e, out=e)
    np.minimum(e, tol2, out=e)
    np.maximum(e, back, out=e)  # min(e², τ²) <= τ²: far-half points cost τ²
    return e.sum(axis=1)


def _inliers(
    P: np.ndarray,
    pp: np.ndarray,
    p_norm: np.ndarray,
    c: np.ndarray,
    r: float,
    inlier_tol: float,
    cos_max: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Residuals ``e_i = ||p_i - c|| - r`` (N,) [m] and the inlier mask (N,) of one sphere.

    Inliers: ``|e_i| < inlier_tol`` and an incidence angle under ``acos(cos_max)``, with
    ``cos θ_i = -(p_i - c)·p_i / (||p_i - c|| ||p_i||)``. ``pp`` (N,) = ``||p_i||²`` and
    ``p_norm`` (N,) = ``||p_i||`` are the points' own; ``c·p_i`` gives both
    ``||p_i - c||² = ||p_i||² - 2 c·p_i + ||c||²`` (as :func:`_msac_cost`) and
    ``-(p_i - c)·p_i = c·p_i - ||p_i||²``.
    """
    cp = P @ c  # (N,)
    d = np.sqrt(np.maximum(pp - 2.0 * cp + c @ c, 0.0))  # ||p_i - c||
    e = d - r
    cos_inc = (cp - pp) / np.maximum(d * p_norm, 1e-12)
    return e, (np.abs(e) < inlier_tol) & (cos_inc > cos_max)


def ransac_sphere(
    P: np.ndarray, rng: np.random.Generator, radius: float | None, options: FitOptions
) -> tuple[np.ndarray, float]:
    """Steps 1-2 only: the best MSAC hypothesis ``(center (3,), radius)`` [m], unrefined.

    Uses ``options.radius_range``, ``inlier_tol``, ``n_hypotheses`` and ``max_points``.
    Raises :class:`SphereFitRefused` when no hypothesis has a radius in ``radius_range``.
    """
    radius_range, inlier_tol = options.radius_range, options.inlier_tol
    n_hypotheses, max_points = options.n_hypotheses, options.max_points
    P = np.asarray(P, dtype=np.float64)
    if len(P) < 4:
        raise SphereFitRefused(f"{len(P)} points, a sphere needs at least 4")
    n = len(P)
    r_lo, r_hi = radius_range
    # 1. hypotheses on centred, scaled points (well-conditioned 4x4 systems)
    sub = rng.choice(n, size=min(n, max_points), replace=False)
    S = P[sub]
    mu = S.mean(axis=0)
    scale = max(float(np.sqrt(((S - mu) ** 2).sum(axis=1).mean())), 1e-6)
    quads = rng.integers(0, len(S), size=(n_hypotheses, 4))  # repeats -> singular, dropped
    c, r = _hypotheses((S - mu) / scale, quads)
    c, r = c * scale + mu, r * scale
    keep = (r >= r_lo) & (r <= r_hi)
    if radius is not None:
        keep &= np.abs(r - radius) <= 0.3 * radius
    c, r = c[keep], r[keep]
    if len(c) == 0:
        raise SphereFitRefused(f"no sphere hypothesis with a radius in {list(radius_range)} m")

    # 2. MSAC scoring over the subsample, visible-hemisphere test included
    cost = _msac_cost(S, c, r if radius is None else radius, inlier_tol)
    best = int(np.argmin(cost))
    c0, r0 = c[best], float(r[best] if radius is None else radius)

    return c0, r0


def fit_sphere(
    points: np.ndarray,
    rng: np.random.Generator,
    options: FitOptions | None = None,
    *,
    radius: float | None = None,
    lateral: tuple[float, float, float] | None = None,
    silhouette: SilhouettePrior | None = None,
    init: tuple[np.ndarray, float] | None = None,
) -> SphereFit:
    """Fit a sphere robustly to ``points`` (N, 3) [m] seen from the origin (camera frame).

    Args:
        points: (N, 3) finite points, camera frame (the camera at the origin).
        rng: seeded generator for the RANSAC samples and subsamples.
        options: the fit's thresholds (:class:`FitOptions`; its defaults when None).
        radius: known radius [m]; None fits it.
        lateral: ``(sigma_px, fx, fy)``: model the sensor's lateral pixel displacement
            (:mod:`.lateral`: expected depth bias removed, points weighted by their σ).
        silhouette: box edges as measurements of the sphere's image (:mod:`.silhouette`),
            added to the final refinement.
        init: ``(center, radius)`` to start from; skips RANSAC (steps 1-2).

    Returns:
        The accepted :class:`SphereFit`.

    Raises:
        InputError: malformed points (shape, non-finite values) or a radius that is not > 0.
        SphereFitRefused: no acceptable sphere; the message names the failed check.
    """
    o = _DEFAULT_FIT if options is None else options
    radius_range, inlier_tol, max_points = o.radius_range, o.inlier_tol, o.max_points
    loss, solver, lateral_iterations = o.loss, o.solver, o.lateral_iterations
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise InputError(f"points must have shape (N, 3), got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise InputError("points contain non-finite values")
    r_lo, r_hi = radius_range
    if radius is not None and not radius > 0:
        raise InputError(f"radius must be positive, got {radius}")
    cos_max = float(np.cos(np.deg2rad(o.max_incidence_deg)))
    n = len(P)
    need = max(o.min_inliers, 4 if radius is None else 3)
    if n < need:
        raise SphereFitRefused(f"{n} points, a sphere fit needs at least {need}")

    if init is not None:
        c0, r0 = np.asarray(init[0], dtype=np.float64), float(init[1])
    else:
        c0, r0 = ransac_sphere(P, rng, radius, o)

    # 3. robust refinement on the inliers of the best hypothesis
    pp = np.einsum("nk,nk->n", P, P)  # (N,) ||p_i||²
    p_norm = np.sqrt(pp)
    _, inl = _inliers(P, pp, p_norm, c0, r0, inlier_tol, cos_max)
    idx = np.flatnonzero(inl)
    if len(idx) < need:
        raise SphereFitRefused(f"best sphere has {len(idx)} inliers, needs {need}")
    if len(idx) > max_points:
        idx = rng.choice(idx, size=max_points, replace=False)
    R = P[idx]
    use_sil = silhouette is not None and bool(silhouette.use.any())
    x, res = np.append(c0, r0), None
    if init is None or lateral is None:
        x, J, res = _refine(R, c0, r0, radius, loss, inlier_tol / 2.5, solver=solver)
    Rw, sig = R, None
    if lateral is not None:
        # 3b. Kinect model (lateral.py): weight by each point's σ and remove the expected
        # depth bias of lateral noise, then refine again from the current sphere
        sigma_px, fx, fy = lateral
        for it in range(lateral_iterations):
            bias, usable = depth_bias(R, x[:3], float(x[3]), sigma_px, fx, fy)
            if np.count_nonzero(usable) < need:
                break
            Ru = R[usable]
            Rw = Ru * (1.0 - bias[usable] / Ru[:, 2])[:, None]  # z -> z - b
            sig = kinect_sigma(Rw, x[:3], float(x[3]), sigma_px, 0.5 * (fx + fy))
            if use_sil and it == lateral_iterations - 1:
                break  # the last round is the silhouette refinement below
            x, J, res = _refine(Rw, x[:3], float(x[3]), radius, loss, 2.0, sig, solver=solver)
    if use_sil:
        # 3c. the box's silhouette edges join the (normalised) point residuals
        if sig is None:
            e0 = np.linalg.norm(Rw - x[:3], axis=1) - x[3]
            sig = np.full(len(Rw), max(1.4826 * float(np.median(np.abs(e0))), 2e-4))
        x, J, res = _refine(
            Rw, x[:3], float(x[3]), radius, loss, 2.0, sig, silhouette, solver=solver
        )
    if res is None:  # started from init and no lateral round ran
        x, J, res = _refine(R, x[:3], float(x[3]), radius, loss, inlier_tol / 2.5, solver=solver)
    center = x[:3]
    r_fit = float(x[3]) if radius is None else float(radius)

    # 4. final inliers, residual and covariance s² (JᵀJ)⁻¹
    e_fit, inl = _inliers(P, pp, p_norm, center, r_fit, inlier_tol, cos_max)
    k = J.shape[1]
    dof = max(len(res) - k, 1)
    s2 = float(res @ res) / dof
    try:
        cov_full = s2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        raise SphereFitRefused("sphere fit is degenerate (singular normal equations)") from None
    cov = cov_full[:3, :3]
    r_sigma = float(np.sqrt(max(cov_full[3, 3], 0.0))) if radius is None else 0.0
    n_inl = int(np.count_nonzero(inl))
    rms = float(np.sqrt(np.mean(e_fit[inl] ** 2))) if n_inl else float("inf")

    if not r_lo <= r_fit <= r_hi:
        raise SphereFitRefused(f"fitted radius {r_fit * 100:.1f} cm outside {list(radius_range)} m")
    if n_inl < max(need, o.min_inlier_fraction * n):
        raise SphereFitRefused(
            f"sphere supported by {n_inl} of {n} points "
            f"(needs {max(need, int(np.ceil(o.min_inlier_fraction * n)))})"
        )
    if rms > o.max_residual:
        raise SphereFitRefused(
            f"sphere residual {rms * 1e3:.1f} mm > {o.max_residual * 1e3:.1f} mm"
        )
    sig = float(np.sqrt(max(np.max(np.diag(cov)), 0.0)))
    if not np.isfinite(sig) or sig > o.max_center_sigma:
        raise SphereFitRefused(
            f"centre too uncertain: sigma {sig * 1e3:.1f} mm > {o.max_center_sigma * 1e3:.1f} mm"
        )
    return SphereFit(center, r_fit, cov, r_sigma, inl, rms)


def _refine(
    R: np.ndarray,
    c0: np.ndarray,
    r0: float,
    radius: float | None,
    loss: str,
    f_scale: float,
    sigma: np.ndarray | None = None,
    silhouette: SilhouettePrior | None = None,
    solver: str = "irls",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Robust (weighted) geometric least squares; returns ``((c, r), J (n, k), residuals (n,))``.

    With ``sigma`` (n,) [m] the residuals are ``e_i / σ_i`` (``f_scale`` then in units of σ);
    the returned Jacobian and residuals are the weighted ones. ``silhouette`` appends the
    box-edge residuals (already normalised).
    """
    free_r = radius is None
    n, k = len(R), 4 if free_r else 3
    w = np.ones(n) if sigma is None else 1.0 / sigma  # (n,)
    neg_w = -w
    n_sil = 0 if silhouette is None else int(np.count_nonzero(silhouette.use))

    def fun_jac(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residuals ``e_i = (||p_i - c|| - r) w_i`` (+ silhouette) and J (n + n_sil, k)."""
        c = x[:3]
        rr = float(x[3]) if free_r else float(radius)
        q = R - c  # (n, 3)
        d = np.sqrt(np.einsum("nk,nk->n", q, q))  # (n,) ||p_i - c||
        f = np.empty(n + n_sil)
        J = np.empty((n + n_sil, k))
        np.multiply(d - rr, w, out=f[:n])
        # ∂e_i/∂c = -w_i (p_i - c) / ||p_i - c||, ∂e_i/∂r = -w_i
        np.multiply(q, (neg_w / np.maximum(d, 1e-12))[:, None], out=J[:n, :3])
        if free_r:
            J[:n, 3] = neg_w
        if silhouette is not None:
            f[n:], J[n:] = silhouette.residuals_and_jacobian(c, rr, free_r)
        return f, J

    x0 = np.append(c0, r0) if free_r else c0.copy()
    if solver == "scipy":
        from scipy.optimize import least_squares  # a heavy import: only where chosen

        sol = least_squares(
            lambda x: fun_jac(x)[0], x0, jac=lambda x: fun_jac(x)[1], loss=loss,
            f_scale=f_scale, method="trf", max_nfev=15, xtol=1e-6, ftol=1e-6,
        )  # fmt: skip
        xs = sol.x
        f, J = fun_jac(xs)
    else:
        xs, f, J = robust_gauss_newton(fun_jac, x0, loss, f_scale)
    x = xs if free_r else np.append(xs, radius)
    return x, J, f
