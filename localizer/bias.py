"""Radius from the box size, and the along-ray bias corrections of the naive methods.

A ball of radius r whose centre is at depth ``z_c`` projects to a disc (an ellipse off
the optical axis, stretched radially) whose extent perpendicular to its ray is close to
``h = f r / z_c`` pixels (f = (fx + fy)/2; the neglected terms are O((r/z)², h²/f²)).
The naive methods measure a point ``p`` in front of the centre along its ray:
``c ≈ p + k r p/||p||``, so ``z_c ≈ p_z + k r cos θ`` with ``cos θ = p_z/||p||``, and

- ``k = 1`` for the depth at the box centre (the ray through the centre meets the sphere
  r in front of it): :data:`BOX_CENTER_OFFSET`;
- ``k = 2/3`` for the centroid of the cap's depth pixels (the paper's K-means centre of
  gravity): pixels sample the visible disc uniformly, their depth offsets
  ``sqrt(r² - ρ²)`` average ``2r/3`` over the disc (orthographic limit; the perspective
  correction is O((r/D)²)): :data:`CENTROID_OFFSET`.

Solving ``h (p_z + k r cos θ) = f r`` gives ``r = h p_z / (f - k h cos θ)``
(:func:`radius_from_box`), and the corrected centre is ``p + k r p/||p||``
(:func:`push_along_ray`).
"""

from __future__ import annotations

import numpy as np

from vlink.localizer.crop import flat_reason
from vlink.localizer.types import Estimate, LocalizeResult, failure

BOX_CENTER_OFFSET = 1.0
CENTROID_OFFSET = 2.0 / 3.0


def box_half_width(box: np.ndarray, use: str = "mean") -> float:
    """Half the box's size [px]: ``(w + h)/4`` (``"mean"``) or ``max(w, h)/2`` (``"max"``)."""
    w, h = float(box[2] - box[0]), float(box[3] - box[1])
    return (w + h) / 4 if use == "mean" else max(w, h) / 2


def radius_from_box(
    box: np.ndarray, p_cam: np.ndarray, K: np.ndarray, k: float, use: str = "mean"
) -> float:
    """Ball radius [m] implied by a box and a point ``p`` measured ``k r`` in front of the centre.

    Args:
        box: (4,) edge-coordinate box [px]; p_cam: (3,) the measured point [m];
        K: (3, 3) intrinsics; k: the offset factor (module docstring; 0 when ``p`` is the
        centre itself); use: ``"mean"`` or ``"max"`` of the box's sides.
    """
    h = box_half_width(box, use)
    f = 0.5 * (K[0, 0] + K[1, 1])
    p = np.asarray(p_cam, dtype=np.float64)
    cos_t = p[2] / np.linalg.norm(p)
    return float(h * p[2] / (f - k * h * cos_t))


def push_along_ray(p_cam: np.ndarray, dist: float) -> np.ndarray:
    """``p + dist · p/||p||``: move a camera-frame point ``dist`` [m] further along its ray."""
    p = np.asarray(p_cam, dtype=np.float64)
    return p + dist * p / np.linalg.norm(p)


def naive_result(
    p_cam: np.ndarray,
    r_box: float,
    support: np.ndarray,
    *,
    method: str,
    offset: float,
    radius_range: tuple[float, float],
    flat_ratio: float,
    bias_correction: bool,
    n_points: int,
    residual_m: float,
) -> LocalizeResult:
    """The shared end of ``bbox_center`` and ``kmeans``: refuse, then optionally correct.

    Refuses a box whose size implies a radius outside ``radius_range`` [m], or whose
    ``support`` points (N, 3) are flat (:func:`.crop.flat_reason`); otherwise returns
    ``p_cam`` (3,), pushed ``offset * r_box`` along its ray with ``bias_correction``
    (method name ``+bc``, radius ``r_box``).
    """
    if not radius_range[0] <= r_box <= radius_range[1]:
        return failure(
            f"box size implies a {r_box * 100:.1f} cm radius at {p_cam[2]:.2f} m, "
            f"outside {list(radius_range)} m"
        )
    reason = flat_reason(support, r_box, flat_ratio)
    if reason:
        return failure(reason)
    if bias_correction:
        p_cam = push_along_ray(p_cam, offset * r_box)
        method += "+bc"
    return LocalizeResult(
        Estimate(p_cam, method, n_points, residual_m, radius=r_box if bias_correction else None)
    )
