"""Box -> the depth pixels inside it -> camera-frame points.

Boxes are edge-coordinate ``xyxy`` pixels (``vlink.geometry``): pixel ``(u, v)`` covers
``[u, u+1) x [v, v+1)`` and belongs to a box when its centre ``(u + 0.5, v + 0.5)`` lies in
``[x1, x2) x [y1, y2)``. A box reaching past the image is clipped to it; depth 0 or NaN is
an invalid pixel (docs/design.md, "Frames, units, conventions").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from vlink.errors import InputError
from vlink.geometry import check_K, deproject


@dataclass(frozen=True)
class Crop:
    """The pixels of a box clipped to the image.

    Attributes:
        box_xyxy: (4,) the clipped box, edge coordinates [px].
        points: (N, 3) camera-frame points of the valid pixels [m].
        u, v: (N,) pixel indices of those points.
        n_pixels: pixels in the clipped box (valid or not).
    """

    box_xyxy: np.ndarray
    points: np.ndarray
    u: np.ndarray
    v: np.ndarray
    n_pixels: int

    @property
    def z(self) -> np.ndarray:
        """(N,) depth of the points along the optical axis [m]."""
        return self.points[:, 2]


def check_inputs(
    depth_m: ArrayLike, box_xyxy: ArrayLike, K: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate the arguments of every localisation method.

    Returns ``(depth (H, W) floating, box (4,) float64, K (3, 3) float64)``.

    Raises:
        InputError: depth not a 2-D floating array (uint16 millimetres must be converted to
            metres first), a box not 4 finite numbers with ``x1 <= x2`` and ``y1 <= y2``, or
            a malformed ``K``.
    """
    depth = np.asarray(depth_m)
    if depth.ndim != 2 or depth.shape[0] == 0 or depth.shape[1] == 0:
        raise InputError(f"depth must have shape (H, W), got {depth.shape}")
    if not np.issubdtype(depth.dtype, np.floating):
        raise InputError(
            f"depth must be floating-point metres, got dtype {depth.dtype} "
            "(convert uint16 millimetres with depth_mm * 0.001)"
        )
    try:
        box = np.asarray(box_xyxy, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"box must be 4 numbers x1, y1, x2, y2, got {box_xyxy!r}") from None
    if box.shape != (4,):
        raise InputError(f"box must have shape (4,) (x1, y1, x2, y2), got {box.shape}")
    if not np.all(np.isfinite(box)):
        raise InputError(f"box has non-finite coordinates: {box.tolist()}")
    if box[2] < box[0] or box[3] < box[1]:
        raise InputError(f"box must be xyxy with x1 <= x2 and y1 <= y2, got {box.tolist()}")
    return depth, box, check_K(K)


def clip_box(box: np.ndarray, height: int, width: int) -> np.ndarray:
    """The box clipped to the image's edges ``[0, W] x [0, H]``."""
    return np.array(
        [
            min(max(box[0], 0.0), width),
            min(max(box[1], 0.0), height),
            min(max(box[2], 0.0), width),
            min(max(box[3], 0.0), height),
        ]
    )


def pixel_range(lo: float, hi: float) -> tuple[int, int]:
    """Index range ``[a, b)`` of the pixels whose centres lie in ``[lo, hi)``."""
    return math.ceil(lo - 0.5), math.ceil(hi - 0.5)


def crop_box(depth: np.ndarray, box: np.ndarray, K: np.ndarray) -> Crop | str:
    """The valid depth pixels of ``box`` as camera points, or the reason there are none.

    Args:
        depth: (H, W) depth [m], 0 or NaN invalid (checked by :func:`check_inputs`).
        box: (4,) edge-coordinate box [px]; K: (3, 3) intrinsics.

    Returns:
        A :class:`Crop` (possibly with zero points), or a one-line reason string when the
        box lies outside the image or covers no pixel centre.
    """
    H, W = depth.shape
    if box[2] <= 0 or box[3] <= 0 or box[0] >= W or box[1] >= H:
        return f"box {box.round(1).tolist()} lies outside the {W}x{H} image"
    b = clip_box(box, H, W)
    u0, u1 = pixel_range(b[0], b[2])
    v0, v1 = pixel_range(b[1], b[3])
    if u1 <= u0 or v1 <= v0:
        return f"box {box.round(2).tolist()} covers no pixel centre"
    sub = np.asarray(depth[v0:v1, u0:u1], dtype=np.float64)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(sub) & (sub > 0)
    vv, uu = np.nonzero(valid)
    z = sub[vv, uu]
    uu = uu + u0
    vv = vv + v0
    pts = deproject(uu, vv, z, K).reshape(-1, 3)
    return Crop(b, pts, uu, vv, (u1 - u0) * (v1 - v0))


def plane_rms(points: np.ndarray) -> float:
    """RMS distance [m] of (N, 3) points to their least-squares plane (smallest singular value)."""
    q = points - points.mean(axis=0)
    return float(np.sqrt(max(np.linalg.eigvalsh(q.T @ q / len(q))[0], 0.0)))


def flat_reason(points: np.ndarray, r_box: float, flat_ratio: float) -> str:
    """A reason string when ``points`` look like a flat patch rather than a ball, else "".

    The visible cap of a ball of radius r, sampled uniformly in the image, deviates from its
    best plane by ``sqrt(1/18) r ≈ 0.24 r`` RMS (depth offsets ``sqrt(r² - ρ²)``, ρ uniform
    on the disc: mean 2r/3, variance r²/18). A table or wall deviates by the sensor noise
    only. Points whose plane RMS is below ``flat_ratio * r_box`` are called flat.
    """
    if len(points) < 3:
        return f"{len(points)} valid depth pixels"
    rms = plane_rms(points)
    if rms < flat_ratio * r_box:
        return (
            f"depth in the box is flat (plane RMS {rms * 1e3:.1f} mm < "
            f"{flat_ratio:.2f} x box radius {r_box * 1e3:.0f} mm): no ball"
        )
    return ""
