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

import numpy as np
from scipy.optimize import least_squares

from vlink.errors import VlinkError
from vlink.localizer.irls import LOSSES, robust_gauss_newton
from vlink.localizer.lateral import depth_bias, kinect_sigma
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

    @property
    def n_inliers(self) -> int:
        return int(self.inliers.sum())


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


def _residuals(
    P: np.ndarray, c: np.ndarray, r: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """Residuals (M, N) of points P (N, 3) about spheres (c (M, 3), r (M,)), and facing mask.

    ``||p - c||² = ||p||² - 2 c·p + ||c||²`` and ``(p - c)·p = ||p||² - c·p`` from one
    (M, N) product, so no (M, N, 3) array is formed.
    """
    pp = np.einsum("nk,nk->n", P, P)  # (N,)
    cp = c @ P.T  # (M, N)
    d2 = pp[None, :] - 2.0 * cp + np.einsum("mk,mk->m", c, c)[:, None]
    e = np.sqrt(np.maximum(d2, 0.0)) - np.asarray(r, dtype=np.float64).reshape(-1, 1)
    facing = (pp[None, :] - cp) < 0
    return e, facing


def _incidence_cos(P: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(N,) cosine of the incidence angle at each point: ``-(p - c)·p / (||p - c|| ||p||)``."""
    q = P - c
    num = -np.einsum("nk,nk->n", q, P)
    return num / np.maximum(np.linalg.norm(q, axis=1) * np.linalg.norm(P, axis=1), 1e-12)


def ransac_sphere(
    P: np.ndarray,
    rng: np.random.Generator,
    radius: float | None,
    radius_range: tuple[float, float],
    inlier_tol: float,
    n_hypotheses: int,
    max_points: int,
) -> tuple[np.ndarray, float]:
    """Steps 1-2 only: the best MSAC hypothesis ``(center (3,), radius)`` [m], unrefined.

    Raises :class:`SphereFitRefused` when no hypothesis has a radius in ``radius_range``.
    """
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
    e, facing = _residuals(S, c, r if radius is None else radius)
    cost = np.where(facing, np.minimum(e * e, inlier_tol**2), inlier_tol**2).sum(axis=1)
    best = int(np.argmin(cost))
    c0, r0 = c[best], float(r[best] if radius is None else radius)

    return c0, r0


def fit_sphere(
    points: np.ndarray,
    rng: np.random.Generator,
    *,
    radius: float | None = None,
    radius_range: tuple[float, float] = (0.02, 0.15),
    inlier_tol: float = 0.008,
    n_hypotheses: int = 64,
    max_points: int = 250,
    min_inliers: int = 12,
    min_inlier_fraction: float = 0.2,
    max_residual: float = 0.006,
    max_center_sigma: float = 0.01,
    max_incidence_deg: float = 80.0,
    lateral: tuple[float, float, float] | None = None,
    lateral_iterations: int = 1,
    silhouette: SilhouettePrior | None = None,
    init: tuple[np.ndarray, float] | None = None,
    loss: str = "soft_l1",
    solver: str = "irls",
) -> SphereFit:
    """Fit a sphere robustly to ``points`` (N, 3) [m] seen from the origin (camera frame).

    Args:
        points: (N, 3) finite points, camera frame (the camera at the origin).
        rng: seeded generator for the RANSAC samples and subsamples.
        radius: known radius [m]; None fits it.
        radius_range: accepted radii [m] (hypotheses and final fit).
        inlier_tol: τ, the residual [m] that separates inliers from outliers.
        n_hypotheses: RANSAC quadruples drawn.
        max_points: points scored per hypothesis and used in the refinement (subsampled).
        min_inliers, min_inlier_fraction: support the fit needs (count; share of N).
        max_residual: largest accepted RMS residual of the inliers [m].
        max_center_sigma: largest accepted standard deviation of a centre coordinate [m].
        lateral: ``(sigma_px, fx, fy)``: model the sensor's lateral pixel displacement
            (:mod:`.lateral`: expected depth bias removed, points weighted by their σ).
        lateral_iterations: bias-removal and refinement rounds.
        silhouette: box edges as measurements of the sphere's image (:mod:`.silhouette`),
            added to the final refinement.
        init: ``(center, radius)`` to start from; skips RANSAC (steps 1-2).
        loss: robust loss, as ``scipy.optimize.least_squares`` names them (``"soft_l1"``,
            ``"huber"``, ``"cauchy"``, ``"linear"``).
        solver: ``"irls"`` (reweighted Gauss-Newton on the same objective, fast) or
            ``"scipy"`` (``least_squares``, trust region); they agree to micrometres.

    Returns:
        The accepted :class:`SphereFit`.

    Raises:
        ValueError: malformed arguments (shape, non-finite points, bad ranges).
        SphereFitRefused: no acceptable sphere; the message names the failed check.
    """
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ValueError("points contain non-finite values")
    r_lo, r_hi = radius_range
    if not 0 < r_lo < r_hi:
        raise ValueError(f"radius_range must be 0 < lo < hi, got {radius_range}")
    if radius is not None and not radius > 0:
        raise ValueError(f"radius must be positive, got {radius}")
    if inlier_tol <= 0 or n_hypotheses < 1 or max_points < 4:
        raise ValueError("inlier_tol must be > 0, n_hypotheses >= 1, max_points >= 4")
    if loss not in LOSSES or solver not in ("irls", "scipy"):
        raise ValueError(
            f"loss must be one of {sorted(LOSSES)} and solver 'irls' or 'scipy', "
            f"got {loss!r}, {solver!r}"
        )
    if not 0 < max_incidence_deg <= 90:
        raise ValueError(f"max_incidence_deg must be in (0, 90], got {max_incidence_deg}")
    cos_max = float(np.cos(np.deg2rad(max_incidence_deg)))
    n = len(P)
    need = max(min_inliers, 4 if radius is None else 3)
    if n < need:
        raise SphereFitRefused(f"{n} points, a sphere fit needs at least {need}")

    if init is not None:
        c0, r0 = np.asarray(init[0], dtype=np.float64), float(init[1])
    else:
        c0, r0 = ransac_sphere(P, rng, radius, radius_range, inlier_tol, n_hypotheses, max_points)

    # 3. robust refinement on the inliers of the best hypothesis
    e_all, _ = _residuals(P, c0[None], r0)
    inl = (np.abs(e_all[0]) < inlier_tol) & (_incidence_cos(P, c0) > cos_max)
    if inl.sum() < need:
        raise SphereFitRefused(f"best sphere has {int(inl.sum())} inliers, needs {need}")
    idx = np.flatnonzero(inl)
    if len(idx) > max_points:
        idx = rng.choice(idx, size=max_points, replace=False)
    R = P[idx]
    use_sil = silhouette is not None and bool(silhouette.use.any())
    x, res = np.r_[c0, r0], None
    if init is None or lateral is None:
        x, J, res = _refine(R, c0, r0, radius, loss, inlier_tol / 2.5, solver=solver)
    Rw, sig = R, None
    if lateral is not None:
        # 3b. Kinect model (lateral.py): weight by each point's σ and remove the expected
        # depth bias of lateral noise, then refine again from the current sphere
        sigma_px, fx, fy = lateral
        for it in range(lateral_iterations):
            bias, usable = depth_bias(R, x[:3], float(x[3]), sigma_px, fx, fy)
            if usable.sum() < need:
                break
            Rw = R[usable] * (1.0 - bias[usable] / R[usable, 2])[:, None]  # z -> z - b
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
    e_all, _ = _residuals(P, center[None], r_fit)
    inl = (np.abs(e_all[0]) < inlier_tol) & (_incidence_cos(P, center) > cos_max)
    k = J.shape[1]
    dof = max(len(res) - k, 1)
    s2 = float(res @ res) / dof
    try:
        cov_full = s2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        raise SphereFitRefused("sphere fit is degenerate (singular normal equations)") from None
    cov = cov_full[:3, :3]
    r_sigma = float(np.sqrt(max(cov_full[3, 3], 0.0))) if radius is None else 0.0
    rms = float(np.sqrt(np.mean(e_all[0][inl] ** 2))) if inl.any() else float("inf")

    if not r_lo <= r_fit <= r_hi:
        raise SphereFitRefused(f"fitted radius {r_fit * 100:.1f} cm outside {list(radius_range)} m")
    if inl.sum() < max(need, min_inlier_fraction * n):
        raise SphereFitRefused(
            f"sphere supported by {int(inl.sum())} of {n} points "
            f"(needs {max(need, int(np.ceil(min_inlier_fraction * n)))})"
        )
    if rms > max_residual:
        raise SphereFitRefused(f"sphere residual {rms * 1e3:.1f} mm > {max_residual * 1e3:.1f} mm")
    sig = float(np.sqrt(max(np.max(np.diag(cov)), 0.0)))
    if not np.isfinite(sig) or sig > max_center_sigma:
        raise SphereFitRefused(
            f"centre too uncertain: sigma {sig * 1e3:.1f} mm > {max_center_sigma * 1e3:.1f} mm"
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
    w = np.ones(len(R)) if sigma is None else 1.0 / sigma

    def unpack(x: np.ndarray) -> tuple[np.ndarray, float]:
        return x[:3], float(x[3]) if free_r else float(radius)

    def fun(x: np.ndarray) -> np.ndarray:
        c, rr = unpack(x)
        e = (np.linalg.norm(R - c, axis=1) - rr) * w
        return e if silhouette is None else np.r_[e, silhouette.residuals(c, rr)]

    def jac(x: np.ndarray) -> np.ndarray:
        c, rr = unpack(x)
        q = R - c
        dc = -q / np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-12)
        J = np.hstack([dc, -np.ones((len(R), 1))]) if free_r else dc
        J = J * w[:, None]
        return J if silhouette is None else np.vstack([J, silhouette.jacobian(c, rr, free_r)])

    x0 = np.r_[c0, r0] if free_r else c0.copy()
    if solver == "scipy":
        sol = least_squares(
            fun, x0, jac=jac, loss=loss, f_scale=f_scale, method="trf", max_nfev=15,
            xtol=1e-6, ftol=1e-6,
        )  # fmt: skip
        xs = sol.x
    else:
        xs = robust_gauss_newton(fun, jac, x0, loss, f_scale)
    x = xs if free_r else np.r_[xs, radius]
    return x, jac(xs), fun(xs)
