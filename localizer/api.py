"""``localize(depth_m, box_xyxy, K, method=...)``: one box + depth -> the ball's 3-D centre.

Methods (camera frame, metres; docs/design.md, "Python API"):

- ``"sphere"`` (default, the one to deploy): robust sphere fit (:mod:`.sphere_fit`) to the
  box's near points; unbiased, with a covariance.
- ``"kmeans"``: the paper's K-means centroid (:mod:`.kmeans`), about 2r/3 in front of the centre.
- ``"bbox_center"``: the deprojected depth at the box centre (:mod:`.bbox_center`), about r
  in front.
- ``"kmeans+bc"``, ``"bbox_center+bc"``: the same with ``bias_correction=True``.

:func:`localize` returns None when there is no estimate; :func:`localize_ex` returns a
:class:`~.types.LocalizeResult` that also says why. Malformed arguments (shapes, dtypes, an
unknown method or option) raise :class:`~vlink.errors.InputError` (a ValueError and a
VlinkError); bad data (no valid depth, a box outside the image, a flat patch, an
implausible fit) give None with a reason.

>>> from vlink.geometry import intrinsics
>>> K = intrinsics(365.0, 365.0, 255.5, 211.5)
>>> localize_ex(np.zeros((424, 512), np.float32), [250, 200, 270, 220], K).reason
'0 points, a sphere needs at least 4'
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from vlink.detector.postprocess import box_iou_np
from vlink.errors import InputError
from vlink.geometry import box_center_index, deproject, project
from vlink.localizer.bbox_center import bbox_center
from vlink.localizer.bias import box_half_width, radius_from_box
from vlink.localizer.crop import check_inputs, crop_box, plane_rms
from vlink.localizer.kmeans import kmeans_centroid
from vlink.localizer.lateral import sphere_depth
from vlink.localizer.options import check_options
from vlink.localizer.silhouette import SilhouettePrior, silhouette_edges
from vlink.localizer.sphere_fit import SphereFitRefused, fit_sphere, ransac_sphere
from vlink.localizer.types import Estimate, LocalizeResult, failure

#: Every accepted ``method`` name.
METHODS: tuple[str, ...] = ("sphere", "kmeans", "kmeans+bc", "bbox_center", "bbox_center+bc")


def near_surface_depth(z: np.ndarray, share: float = 0.05, band: float = 0.01) -> float:
    """Depth [m] of the nearest surface: least z with ``share`` of the points in ``[z, z+band]``.

    The first centimetre of a ball's cap holds a third or more of its pixels
    (``(2rt - t²)/r²`` for depth t behind its front), while isolated outliers in front are
    sparse, so they do not set the depth. Falls back to the median when no band is dense.
    """
    zs = np.sort(z)
    k = max(int(share * len(zs)), 1)
    if len(zs) <= k:
        return float(np.median(zs))
    dense = np.flatnonzero(zs[k:] - zs[:-k] <= band)
    return float(zs[dense[0]]) if len(dense) else float(np.median(zs))


def sphere(
    depth: np.ndarray,
    box: np.ndarray,
    K: np.ndarray,
    *,
    seed: int = 0,
    radius: float | None = None,
    radius_range: tuple[float, float] = (0.02, 0.15),
    box_ratio_range: tuple[float, float] = (0.5, 3.0),
    depth_window: float = 5.0,
    inlier_tol: float = 0.008,
    n_hypotheses: int = 64,
    max_points: int = 250,
    min_inliers: int = 12,
    min_inlier_fraction: float = 0.2,
    max_residual: float = 0.006,
    max_center_sigma: float = 0.01,
    max_incidence_deg: float = 80.0,
    lateral_sigma_px: float = 1.6,
    lateral_iterations: int = 1,
    loss: str = "soft_l1",
    solver: str = "irls",
    box_radius_fallback: bool = True,
    min_box_fill: float = 0.6,
    flat_ratio: float = 0.05,
    flat_snr: float = 1.0,
    min_disc_support: float = 0.5,
    box_sigma_px: float = 1.0,
) -> LocalizeResult:
    """Robust sphere fit to the near points of the box (checked inputs).

    Point selection: the valid pixels of the box whose depth is within
    ``depth_window * r_max`` behind the nearest dense surface (:func:`near_surface_depth`;
    stray pixels in front do not count) (``r_max`` = 1.5 x the radius the
    box's longer side implies, clipped to ``radius_range``): far background is dropped,
    the ball and what touches it stay; RANSAC sorts out the rest.

    Args:
        seed: seeds the generator of RANSAC samples (results are reproducible per call).
        radius: a known radius [m]; None fits it.
        box_ratio_range: accepted ratio of the fitted radius to the one the box implies.
        depth_window: depth band of the point selection, in units of ``r_max``.
        lateral_sigma_px: the sensor's per-pixel lateral displacement σ [px] (Kinect v2 model
            of ``vlink.data.kinect``: 1.6), modelled by :mod:`.lateral`; 0 switches it off
            (for depth without that noise, e.g. analytic or noise-free renders).
        box_radius_fallback: when the free-radius fit is refused (a small or cut cap whose
            radius and depth trade off), fit the centre with the radius the box implies;
            its pixel-quantisation error is added to the covariance along the ray. Such a fit
            is kept only when the projected ball and the box overlap by IoU >= ``min_box_fill``
            and its points are not flat (:func:`.crop.flat_reason`).
        flat_ratio, flat_snr: refuse fits whose inliers' plane RMS exceeds their sphere RMS
            by less than ``flat_ratio * r`` or ``sqrt(flat_snr)`` x the sphere RMS (in
            quadrature): a flat patch, a too-shallow sliver, or noise a sphere overfits.
        min_disc_support: share of the box's valid pixels whose rays hit the fitted ball
            that must be inliers of the fit.
        box_sigma_px: σ [px] of the box's edges as measurements of the ball's silhouette
            (:mod:`.silhouette`; 0.29 px for a tight ground-truth box, more for a detector's);
            the edges that are silhouette edges join the final refinement. 0 switches it off.
        Others: :func:`.sphere_fit.fit_sphere`.
    """
    crop = crop_box(depth, box, K)
    if isinstance(crop, str):
        return failure(crop)
    z = crop.z
    pts = crop.points
    if len(pts) >= 4:
        z_near = near_surface_depth(z)
        h = box_half_width(crop.box_xyxy, "max")
        r_box = h * z_near / (0.5 * (K[0, 0] + K[1, 1]))
        r_max = min(max(1.5 * r_box, radius_range[0]), radius_range[1])  # clip to the range
        pts = pts[z <= z_near + depth_window * r_max]
    fit_opts = dict(
        radius_range=radius_range,
        inlier_tol=inlier_tol,
        n_hypotheses=n_hypotheses,
        max_points=max_points,
        min_inliers=min_inliers,
        min_inlier_fraction=min_inlier_fraction,
        max_residual=max_residual,
        max_center_sigma=max_center_sigma,
        max_incidence_deg=max_incidence_deg,
        lateral=(lateral_sigma_px, K[0, 0], K[1, 1]) if lateral_sigma_px > 0 else None,
        lateral_iterations=lateral_iterations,
        loss=loss,
        solver=solver,
    )
    box_r_sigma = 0.0
    rng = np.random.default_rng(seed)
    fit = None
    try:
        # RANSAC, then which box edges are the ball's silhouette, then one refinement with
        # the Kinect model and those edges
        c0, r0 = ransac_sphere(pts, rng, radius, radius_range, inlier_tol, n_hypotheses, max_points)
        prior = None
        if box_sigma_px > 0:
            use = silhouette_edges(depth, crop.box_xyxy, c0, r0)
            if use.sum() >= 2:
                prior = SilhouettePrior(crop.box_xyxy, use, K, box_sigma_px)
        fit = fit_sphere(pts, rng, radius=radius, init=(c0, r0), silhouette=prior, **fit_opts)
    except SphereFitRefused as e_:
        e = e_
    if fit is None:
        if radius is not None or not box_radius_fallback or len(pts) < 4:
            return failure(str(e))
        # small or cut caps: the free radius trades off against the centre's depth; fix the
        # radius to the box's (longer side, the one occlusion cuts least) and fit the centre
        p_near = deproject(*box_center_index(crop.box_xyxy), near_surface_depth(pts[:, 2]), K)
        r_b = radius_from_box(crop.box_xyxy, p_near, K, 1.0, use="max")
        if not radius_range[0] <= r_b <= radius_range[1]:
            return failure(f"{e}; box radius {r_b * 100:.1f} cm outside {list(radius_range)} m")
        try:
            fit = fit_sphere(pts, np.random.default_rng(seed), radius=r_b, **fit_opts)
        except SphereFitRefused as e2:
            return failure(f"{e}; with the box radius {r_b * 100:.1f} cm: {e2}")
        # accept only a ball that fills its box and is not a flat patch
        f = 0.5 * (K[0, 0] + K[1, 1])
        uc, vc = project(fit.center, K)
        hh = f * r_b / fit.center[2]
        disc = np.array([uc - hh + 0.5, vc - hh + 0.5, uc + hh + 0.5, vc + hh + 0.5])
        fill = float(box_iou_np(disc[None], np.asarray(crop.box_xyxy, np.float64)[None])[0, 0])
        if fill < min_box_fill:
            return failure(f"{e}; a ball of the box radius fills {fill:.2f} of the box")
        if fit.n_inliers < 30:
            return failure(f"{e}; with the box radius: {fit.n_inliers} inliers, too sparse")
        # box edges are quantised to pixels: σ_w = sqrt(2/12) px on a width of 2h
        box_r_sigma = r_b * np.sqrt(2 / 12) / (2 * box_half_width(crop.box_xyxy, "max"))
    # flat: the inliers' spread about their plane is no more than their noise about the
    # sphere (a ball's visible cap adds about (0.24 r)² to it, crop.flat_reason)
    inl = pts[fit.inliers]
    excess = plane_rms(inl) ** 2 - fit.residual_rms**2 if len(inl) >= 3 else 0.0
    if excess < max((flat_ratio * fit.radius) ** 2, flat_snr * fit.residual_rms**2):
        return failure(
            f"depth in the box is flat: no ball (plane RMS {plane_rms(inl) * 1e3:.1f} mm, "
            f"sphere RMS {fit.residual_rms * 1e3:.1f} mm)"
        )
    # support: the fitted ball must explain most box pixels whose rays would hit it
    # (a sphere through a noisy patch and a few stray pixels explains few of them). Pixels
    # nearer than the fitted surface count too, though they may be an occluder hiding the
    # ball: leaving them out recovers most balls hidden by half or more, but also accepts
    # fits locked onto the occluder, 17-33 cm off (docs/localizer.md, "Limits")
    _, hit = sphere_depth(crop.points / crop.points[:, 2:3], fit.center, fit.radius)
    if fit.n_inliers < min_disc_support * int(hit.sum()):
        return failure(
            f"fitted ball explains {fit.n_inliers} of the {int(hit.sum())} box pixels "
            f"that would see it (needs {min_disc_support:.0%})"
        )
    r_box = radius_from_box(crop.box_xyxy, fit.center, K, 0.0, use="max")
    ratio = fit.radius / r_box
    if radius is None and not box_r_sigma and not box_ratio_range[0] <= ratio <= box_ratio_range[1]:
        return failure(
            f"fitted radius {fit.radius * 100:.1f} cm disagrees with the box "
            f"({r_box * 100:.1f} cm at z {fit.center[2]:.2f} m)"
        )
    cov = fit.cov
    if box_r_sigma:  # the radius's error moves the centre along the ray
        ray = fit.center / np.linalg.norm(fit.center)
        cov = cov + box_r_sigma**2 * np.outer(ray, ray)
    est = Estimate(
        fit.center, "sphere", fit.n_inliers, fit.residual_rms, radius=fit.radius, cov=cov
    )
    return LocalizeResult(est)


_IMPL: dict[str, tuple[Callable[..., LocalizeResult], dict[str, object]]] = {
    "sphere": (sphere, {}),
    "kmeans": (kmeans_centroid, {}),
    "kmeans+bc": (kmeans_centroid, {"bias_correction": True}),
    "bbox_center": (bbox_center, {}),
    "bbox_center+bc": (bbox_center, {"bias_correction": True}),
}


def method_options(method: str) -> list[str]:
    """The option names that ``method`` accepts."""
    return list(_options(method))


@functools.cache
def _options(method: str) -> tuple[str, ...]:
    fn, preset = _resolve(method)
    names = inspect.signature(fn).parameters
    return tuple(p for p in names if p not in ("depth", "box", "K") and p not in preset)


def _resolve(method: str) -> tuple[Callable[..., LocalizeResult], dict[str, object]]:
    if method not in _IMPL:
        raise InputError(f"unknown localisation method {method!r}; methods: {', '.join(METHODS)}")
    return _IMPL[method]


def localize_ex(
    depth_m: ArrayLike, box_xyxy: ArrayLike, K: ArrayLike, method: str = "sphere", **options
) -> LocalizeResult:
    """Localise the ball in one box; the result says why when there is no estimate.

    Args:
        depth_m: (H, W) float depth [m], 0 or NaN invalid.
        box_xyxy: (4,) edge-coordinate box [px] (``0 <= x1 <= x2 <= W`` expected; a box
            reaching past the image is clipped).
        K: (3, 3) intrinsics in pixel-index coordinates.
        method: one of :data:`METHODS`.
        **options: the method's keyword options (:func:`method_options`).

    Raises:
        InputError: malformed arguments, unknown method or option, or an option's value
            out of its range (:mod:`.options`).
    """
    fn, preset = _resolve(method)
    accepted = _options(method)
    unknown = sorted(set(options) - set(accepted))
    if unknown:
        raise InputError(
            f"unknown option(s) {', '.join(unknown)} for method {method!r}; "
            f"accepted: {', '.join(accepted)}"
        )
    check_options(method, options)
    depth, box, K = check_inputs(depth_m, box_xyxy, K)
    return fn(depth, box, K, **{**options, **preset})


def localize(
    depth_m: ArrayLike, box_xyxy: ArrayLike, K: ArrayLike, method: str = "sphere", **options
) -> Estimate | None:
    """The ball's centre in one box (camera frame, metres), or None (see :func:`localize_ex`)."""
    return localize_ex(depth_m, box_xyxy, K, method, **options).estimate
