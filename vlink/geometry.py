"""Camera and rigid-transform geometry shared by every stage.

Conventions (docs/design.md, "Frames, units, conventions"), written once here:

- Camera frame: OpenCV optical frame, x right, y down, z forward, metres.
- Pixel *indices*: the pixel at column ``u``, row ``v`` (integers, ``depth[v, u]``)
  looks along ``((u - cx)/fx, (v - cy)/fy, 1)``. ``K`` acts on indices, so a pixel's
  centre sits at integer coordinates.
- Boxes are COCO-style *edge* coordinates: pixel ``(u, v)`` covers ``[u, u+1) x [v, v+1)``,
  so the tight box of pixels ``u0..u1`` is ``x1 = u0, x2 = u1 + 1``. Moving from edge to
  index coordinates subtracts half a pixel (:func:`box_center_index`).
- ``T_a_b`` (4, 4) maps points in frame b to frame a: ``p_a = T_a_b @ [p_b, 1]``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vlink.errors import InputError

F64 = NDArray[np.float64]


#: how far K's zeros and its 1 may be off (relative to fy for K[1, 0])
K_TOL = 1e-6
#: how far a rigid transform's R^T R may be from I, and its bottom row from [0, 0, 0, 1]: a
#: rotation printed to 4 decimals is off by ~1e-4; a scale of 1.001 or a shear of 1e-3 by more
RIGID_TOL = 1e-3


def check_K(K: ArrayLike) -> F64:
    """Validate a 3x3 pinhole intrinsic matrix; return it as float64.

    Raises InputError when the shape is not (3, 3), an entry is not finite, fx, fy are not
    positive, or K is not upper triangular with bottom row [0, 0, 1] to :data:`K_TOL` (a
    transposed K has [cx, cy, 1] there, and would place every point metres off; a K that a
    decomposition returns has 1 + 2e-16 and is fine).
    """
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise InputError(f"K must have shape (3, 3), got {K.shape}")
    if not np.all(np.isfinite(K)):
        raise InputError("K has non-finite entries")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(f"K must have positive fx, fy, got fx={K[0, 0]}, fy={K[1, 1]}")
    if abs(K[1, 0]) > K_TOL * K[1, 1] or np.abs(K[2] - [0.0, 0.0, 1.0]).max() > K_TOL:
        raise InputError(
            f"K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got rows {K[1].tolist()} and "
            f"{K[2].tolist()} (a transposed K?)"
        )
    return K


def intrinsics(fx: float, fy: float, cx: float, cy: float) -> F64:
    """K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] in pixel-index coordinates."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def project(p_cam: ArrayLike, K: ArrayLike) -> F64:
    """Pixel indices (u, v) of camera-frame points.

    Args:
        p_cam: (..., 3) points in the camera frame [m], z > 0.
        K: (3, 3) intrinsics.

    Returns:
        (..., 2) pixel-index coordinates ``u = fx x/z + cx``, ``v = fy y/z + cy``.
    """
    p = np.asarray(p_cam, dtype=np.float64)
    K = check_K(K)
    z = p[..., 2]
    u = K[0, 0] * p[..., 0] / z + K[0, 1] * p[..., 1] / z + K[0, 2]
    v = K[1, 1] * p[..., 1] / z + K[1, 2]
    return np.stack([u, v], axis=-1)


def deproject(u: ArrayLike, v: ArrayLike, z: ArrayLike, K: ArrayLike) -> F64:
    """Camera-frame points of pixel indices ``(u, v)`` at depth ``z``.

    Args:
        u, v: pixel-index coordinates (broadcastable), z: depth along the optical axis [m].
        K: (3, 3) intrinsics.

    Returns:
        (..., 3) points ``z * ((u - cx)/fx, (v - cy)/fy, 1)`` [m] (skew honoured).
    """
    K = check_K(K)
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    y = (v - K[1, 2]) / K[1, 1]
    x = (u - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return np.stack(np.broadcast_arrays(x * z, y * z, z), axis=-1)


def depth_to_points(
    depth_m: ArrayLike, K: ArrayLike, mask: ArrayLike | None = None
) -> tuple[F64, NDArray[np.intp], NDArray[np.intp]]:
    """Deproject the valid pixels of a depth image.

    Args:
        depth_m: (H, W) depth [m]; 0 or NaN is invalid.
        K: (3, 3) intrinsics.
        mask: optional (H, W) bool, pixels to use.

    Returns:
        ``(points (N, 3) [m], v (N,), u (N,))`` for the valid (and masked) pixels.
    """
    d = np.asarray(depth_m, dtype=np.float64)
    if d.ndim != 2:
        raise InputError(f"depth must have shape (H, W), got {d.shape}")
    valid = np.isfinite(d) & (d > 0)
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape != d.shape:
            raise InputError(f"mask shape {m.shape} differs from depth shape {d.shape}")
        valid &= m
    v, u = np.nonzero(valid)
    return deproject(u, v, d[v, u], K), v, u


def box_center_index(box_xyxy: ArrayLike) -> F64:
    """Centre of an edge-coordinate box in pixel-index coordinates, shape (2,)."""
    b = np.asarray(box_xyxy, dtype=np.float64)
    return np.array([(b[0] + b[2]) / 2 - 0.5, (b[1] + b[3]) / 2 - 0.5])


def transform_points(T_a_b: ArrayLike, p_b: ArrayLike) -> F64:
    """Map (..., 3) points from frame b into frame a with the 4x4 ``T_a_b``."""
    T = np.asarray(T_a_b, dtype=np.float64)
    if T.shape != (4, 4):
        raise InputError(f"transform must have shape (4, 4), got {T.shape}")
    p = np.asarray(p_b, dtype=np.float64)
    return p @ T[:3, :3].T + T[:3, 3]


def check_rigid(T: ArrayLike, name: str = "transform") -> F64:
    """``T`` as a float64 (4, 4) rigid transform; InputError naming ``name`` where it is not
    one: the shape, a non-finite entry, a bottom row other than [0, 0, 0, 1], or a rotation
    part that is not orthonormal with determinant +1 (to :data:`RIGID_TOL`: a scale, a shear
    or a reflection; a pose from a calibration file printed to 4-6 decimals passes)."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise InputError(f"{name} must have shape (4, 4), got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise InputError(f"{name} has non-finite entries")
    if np.abs(T[3] - [0.0, 0.0, 0.0, 1.0]).max() > RIGID_TOL:
        raise InputError(f"{name} must have bottom row [0, 0, 0, 1], got {T[3].tolist()}")
    R = T[:3, :3]
    off, det = float(np.abs(R.T @ R - np.eye(3)).max()), float(np.linalg.det(R))
    if off > RIGID_TOL or det < 0:
        raise InputError(
            f"{name}'s rotation part is not a rotation (|R^T R - I| = {off:.2g}, "
            f"det {det:.3g}): a scale, shear or reflection"
        )
    return T


def invert_transform(T_a_b: ArrayLike) -> F64:
    """``T_b_a`` from ``T_a_b`` (rigid: R^T, -R^T t)."""
    T = np.asarray(T_a_b, dtype=np.float64)
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def make_transform(R: ArrayLike, t: ArrayLike) -> F64:
    """4x4 transform from a (3, 3) rotation and a (3,) translation."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=np.float64)
    T[:3, 3] = np.asarray(t, dtype=np.float64)
    return T
