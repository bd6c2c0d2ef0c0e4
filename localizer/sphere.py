"""Method ``"sphere"`` (the one to deploy): a robust sphere fit to the box's near points.

Steps, on checked inputs (camera frame, metres; :mod:`.method`):

1. :func:`select_points`: the box's valid pixels within ``depth_window * r_max`` behind the
   nearest dense surface (:func:`near_surface_depth`), ``r_max`` = 1.5 x the radius the
   box's longer side implies, clipped to ``radius_range``: far background is dropped, the
   ball and what touches it stay; RANSAC sorts out the rest.
2. :func:`fit_free`: RANSAC, then which box edges are the ball's silhouette, then one
   refinement with the Kinect model and those edges (:func:`.sphere_fit.fit_sphere`).
3. :func:`fit_box_radius`: where the free-radius fit is refused (a small or cut cap whose
   radius and depth trade off), the centre with the radius the box implies.
4. :func:`refusal`: refuse flat patches, fits that explain few of the pixels that would
   see them, and radii that disagree with the box.
5. :func:`estimate`: the centre, the radius and the covariance ``Σ`` (plus the box
   radius's quantisation error along the ray, for step 3's fits).

>>> from vlink.geometry import intrinsics
>>> from vlink.localizer.analytic import render_depth, sphere_box
>>> K = intrinsics(365.0, 365.0, 255.5, 211.5)
>>> c = np.array([0.05, -0.02, 1.2])
>>> depth = render_depth(K, (424, 512), [(c, 0.06)])
>>> res = sphere(depth, sphere_box(K, (424, 512), c, 0.06), K, SphereOptions(lateral_sigma_px=0))
>>> bool(np.linalg.norm(res.estimate.center - c) < 1e-3)
True
"""

from __future__ import annotations

from typing import Annotated

import numpy as np

from vlink.detector.postprocess import box_iou_np
from vlink.geometry import box_center_index, deproject, project
from vlink.localizer.bias import box_half_width, radius_from_box
from vlink.localizer.crop import Crop, crop_box, plane_rms
from vlink.localizer.lateral import sphere_depth
from vlink.localizer.method import LocalisationMethod
from vlink.localizer.options import (
    Flag,
    NonNegative,
    Positive,
    Seed,
    Share,
    interval,
    known_radius,
    rule,
)
from vlink.localizer.silhouette import SilhouettePrior, silhouette_edges
from vlink.localizer.sphere_fit import (
    FitOptions,
    SphereFit,
    SphereFitRefused,
    fit_sphere,
    ransac_sphere,
)
from vlink.localizer.types import Estimate, LocalizeResult, failure


class SphereOptions(FitOptions):
    """Options of ``"sphere"``: the fit's (:class:`~.sphere_fit.FitOptions`) and these.

    Attributes:
        seed: seeds the generator of RANSAC samples (results are reproducible per call).
        radius: a known radius [m]; None fits it.
        box_ratio_range: accepted ratio of the fitted radius to the one the box implies.
        depth_window: depth band of the point selection, in units of ``r_max``.
        lateral_sigma_px: the sensor's per-pixel lateral displacement σ [px] (Kinect v2 model
            of ``vlink.data.kinect``: 1.6), modelled by :mod:`.lateral`; 0 switches it off
            (for depth without that noise, e.g. analytic or noise-free renders).
        box_radius_fallback: when the free-radius fit is refused, fit the centre with the
            radius the box implies (:func:`fit_box_radius`); its pixel-quantisation error is
            added to the covariance along the ray. Such a fit is kept only when the
            projected ball and the box overlap by IoU >= ``min_box_fill`` and its points
            are not flat (:func:`.crop.flat_reason`).
        flat_ratio, flat_snr: refuse fits whose inliers' plane RMS exceeds their sphere RMS
            by less than ``flat_ratio * r`` or ``sqrt(flat_snr)`` x the sphere RMS (in
            quadrature): a flat patch, a too-shallow sliver, or noise a sphere overfits.
        min_disc_support: share of the box's valid pixels whose rays hit the fitted ball
            that must be inliers of the fit.
        box_sigma_px: σ [px] of the box's edges as measurements of the ball's silhouette
            (:mod:`.silhouette`; 0.29 px for a tight ground-truth box, more for a detector's);
            the edges that are silhouette edges join the final refinement. 0 switches it off.
    """

    seed: Seed = 0
    radius: Annotated[float | None, rule(known_radius)] = None
    box_ratio_range: Annotated[tuple[float, float], rule(interval(strict_low=False))] = (0.5, 3.0)
    depth_window: Positive = 5.0
    lateral_sigma_px: NonNegative = 1.6
    box_radius_fallback: Flag = True
    min_box_fill: Share = 0.6
    flat_ratio: NonNegative = 0.05
    flat_snr: NonNegative = 1.0
    min_disc_support: Share = 0.5
    box_sigma_px: NonNegative = 1.0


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


def select_points(crop: Crop, K: np.ndarray, o: SphereOptions) -> np.ndarray:
    """Step 1: the crop's points (M, 3) [m] within ``depth_window * r_max`` of the front."""
    z, pts = crop.z, crop.points
    if len(pts) < 4:
        return pts
    z_near = near_surface_depth(z)
    h = box_half_width(crop.box_xyxy, "max")
    r_box = h * z_near / (0.5 * (K[0, 0] + K[1, 1]))
    r_max = min(max(1.5 * r_box, o.radius_range[0]), o.radius_range[1])  # clip to the range
    return pts[z <= z_near + o.depth_window * r_max]


def _lateral(K: np.ndarray, o: SphereOptions) -> tuple[float, float, float] | None:
    return (o.lateral_sigma_px, K[0, 0], K[1, 1]) if o.lateral_sigma_px > 0 else None


def fit_free(
    depth: np.ndarray, crop: Crop, pts: np.ndarray, K: np.ndarray, o: SphereOptions
) -> SphereFit:
    """Step 2: RANSAC, the silhouette edges, one refinement. Raises SphereFitRefused."""
    rng = np.random.default_rng(o.seed)
    c0, r0 = ransac_sphere(pts, rng, o.radius, o)
    prior = None
    if o.box_sigma_px > 0:
        use = silhouette_edges(depth, crop.box_xyxy, c0, r0)
        if use.sum() >= 2:
            prior = SilhouettePrior(crop.box_xyxy, use, K, o.box_sigma_px)
    return fit_sphere(
        pts, rng, o, radius=o.radius, lateral=_lateral(K, o), init=(c0, r0), silhouette=prior
    )


def fit_box_radius(
    crop: Crop, pts: np.ndarray, K: np.ndarray, o: SphereOptions, refused: SphereFitRefused
) -> tuple[SphereFit, float] | str:
    """Step 3: the fit with the radius the box implies and that radius's σ [m], or why not.

    The box's longer side (the one occlusion cuts least) gives the radius; the ball must
    fill its box (IoU >= ``min_box_fill``) and rest on 30 inliers or more. Box edges are
    quantised to pixels: ``σ_w = sqrt(2/12)`` px on a width of ``2h``.
    """
    p_near = deproject(*box_center_index(crop.box_xyxy), near_surface_depth(pts[:, 2]), K)
    r_b = radius_from_box(crop.box_xyxy, p_near, K, 1.0, use="max")
    if not o.radius_range[0] <= r_b <= o.radius_range[1]:
        return f"{refused}; box radius {r_b * 100:.1f} cm outside {list(o.radius_range)} m"
    try:
        fit = fit_sphere(pts, np.random.default_rng(o.seed), o, radius=r_b, lateral=_lateral(K, o))
    except SphereFitRefused as e2:
        return f"{refused}; with the box radius {r_b * 100:.1f} cm: {e2}"
    f = 0.5 * (K[0, 0] + K[1, 1])
    uc, vc = project(fit.center, K)
    hh = f * r_b / fit.center[2]
    disc = np.array([uc - hh + 0.5, vc - hh + 0.5, uc + hh + 0.5, vc + hh + 0.5])
    fill = float(box_iou_np(disc[None], np.asarray(crop.box_xyxy, np.float64)[None])[0, 0])
    if fill < o.min_box_fill:
        return f"{refused}; a ball of the box radius fills {fill:.2f} of the box"
    if fit.n_inliers < 30:
        return f"{refused}; with the box radius: {fit.n_inliers} inliers, too sparse"
    return fit, r_b * np.sqrt(2 / 12) / (2 * box_half_width(crop.box_xyxy, "max"))


def refusal(
    crop: Crop, pts: np.ndarray, fit: SphereFit, K: np.ndarray, o: SphereOptions, boxed: bool
) -> str | None:
    """Step 4: why the fit is no ball (flat, unsupported, wrong size), or None.

    Flat: the inliers' spread about their plane is no more than their noise about the
    sphere (a ball's visible cap adds about (0.24 r)² to it, :func:`.crop.flat_reason`).
    Support: the fitted ball must explain most box pixels whose rays would hit it. Pixels
    nearer than the fitted surface count too, though they may be an occluder hiding the
    ball (docs/localizer.md, "Limits"). Size: a free radius must agree with the box's
    (``box_ratio_range``); ``boxed`` fits (step 3) have the box's.
    """
    inl = pts[fit.inliers]
    excess = plane_rms(inl) ** 2 - fit.residual_rms**2 if len(inl) >= 3 else 0.0
    if excess < max((o.flat_ratio * fit.radius) ** 2, o.flat_snr * fit.residual_rms**2):
        return (
            f"depth in the box is flat: no ball (plane RMS {plane_rms(inl) * 1e3:.1f} mm, "
            f"sphere RMS {fit.residual_rms * 1e3:.1f} mm)"
        )
    _, hit = sphere_depth(crop.points / crop.points[:, 2:3], fit.center, fit.radius)
    if fit.n_inliers < o.min_disc_support * int(hit.sum()):
        return (
            f"fitted ball explains {fit.n_inliers} of the {int(hit.sum())} box pixels "
            f"that would see it (needs {o.min_disc_support:.0%})"
        )
    r_box = radius_from_box(crop.box_xyxy, fit.center, K, 0.0, use="max")
    ratio = fit.radius / r_box
    lo, hi = o.box_ratio_range
    if o.radius is None and not boxed and not lo <= ratio <= hi:
        return (
            f"fitted radius {fit.radius * 100:.1f} cm disagrees with the box "
            f"({r_box * 100:.1f} cm at z {fit.center[2]:.2f} m)"
        )
    return None


def estimate(fit: SphereFit, box_r_sigma: float) -> Estimate:
    """Step 5: the estimate; ``box_r_sigma`` [m] (step 3) adds ``σ_r² r̂ r̂ᵀ`` along the ray."""
    cov = fit.cov
    if box_r_sigma:  # the radius's error moves the centre along the ray
        ray = fit.center / np.linalg.norm(fit.center)
        cov = cov + box_r_sigma**2 * np.outer(ray, ray)
    return Estimate(
        fit.center, "sphere", fit.n_inliers, fit.residual_rms, radius=fit.radius, cov=cov
    )


def sphere(depth: np.ndarray, box: np.ndarray, K: np.ndarray, o: SphereOptions) -> LocalizeResult:
    """The ball in ``box`` by steps 1-5 (module docstring), or the reason there is none."""
    crop = crop_box(depth, box, K)
    if isinstance(crop, str):
        return failure(crop)
    pts = select_points(crop, K, o)
    box_r_sigma = 0.0
    try:
        fit = fit_free(depth, crop, pts, K, o)
    except SphereFitRefused as e:
        if o.radius is not None or not o.box_radius_fallback or len(pts) < 4:
            return failure(str(e))
        boxed = fit_box_radius(crop, pts, K, o, e)
        if isinstance(boxed, str):
            return failure(boxed)
        fit, box_r_sigma = boxed
    why = refusal(crop, pts, fit, K, o, bool(box_r_sigma))
    return failure(why) if why is not None else LocalizeResult(estimate(fit, box_r_sigma))


SPHERE = LocalisationMethod(
    "sphere", SphereOptions, sphere, summary="robust sphere fit; unbiased, with a covariance"
)
