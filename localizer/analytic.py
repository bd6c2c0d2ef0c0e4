"""Analytic depth maps of spheres (ray-sphere intersection) for tests and benchmarks.

The pixel at index ``(u, v)`` looks along ``d = ((u - cx)/fx, (v - cy)/fy, 1)`` (docs/design.md),
so a ray point ``t d`` has depth ``z = t``. A sphere ``||p - c|| = r`` is hit at the smaller
root of ``(d·d) t² - 2 (d·c) t + (c·c - r²) = 0``; a plane ``n·p = o`` at ``t = o/(n·d)``.
The nearer positive hit wins.

>>> from vlink.geometry import intrinsics
>>> K = intrinsics(365.0, 365.0, 255.5, 211.5)
>>> depth = render_depth(K, (424, 512), [(np.array([0.0, 0.0, 1.0]), 0.05)])
>>> round(float(depth[211, 255]), 4)            # pixel (255, 211): 0.5 px off the axis
0.95
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vlink.errors import InputError


def pixel_rays(K: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(H, W, 3) ray directions with unit z of every pixel index."""
    H, W = shape
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    y = (v - K[1, 2]) / K[1, 1]
    x = (u - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return np.stack([x, y, np.ones_like(x)], axis=-1)


def render_depth(
    K: np.ndarray,
    shape: tuple[int, int],
    spheres: Sequence[tuple[np.ndarray, float]],
    plane: tuple[np.ndarray, float] | None = None,
) -> np.ndarray:
    """(H, W) float32 depth [m] of spheres ``(center_cam, radius)`` and an optional plane.

    ``plane = (n, o)`` is the plane ``n·p = o`` (camera frame). Pixels that hit nothing are 0.
    """
    d = pixel_rays(K, shape)  # (H, W, 3)
    a = np.einsum("hwk,hwk->hw", d, d)
    t = np.full(shape, np.inf)
    for c, r in spheres:
        c = np.asarray(c, dtype=np.float64)
        b = d @ c  # (H, W): d·c
        disc = b * b - a * (c @ c - r * r)
        hit = disc >= 0
        root = (b - np.sqrt(np.where(hit, disc, 0.0))) / a
        t = np.where(hit & (root > 0) & (root < t), root, t)
    if plane is not None:
        n, o = np.asarray(plane[0], dtype=np.float64), float(plane[1])
        nd = d @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            tp = np.where(np.abs(nd) > 1e-12, o / nd, np.inf)
        t = np.where((tp > 0) & (tp < t), tp, t)
    return np.where(np.isfinite(t), t, 0.0).astype(np.float32)


def sphere_box(
    K: np.ndarray, shape: tuple[int, int], center: np.ndarray, radius: float
) -> np.ndarray:
    """(4,) tight edge-coordinate box of the pixels whose rays hit the sphere."""
    depth = render_depth(K, shape, [(np.asarray(center), radius)])
    v, u = np.nonzero(depth > 0)
    if len(u) == 0:
        raise InputError("the sphere is not in the image")
    return np.array([u.min(), v.min(), u.max() + 1, v.max() + 1], dtype=np.float64)


def add_noise(
    depth: np.ndarray,
    rng: np.random.Generator,
    sigma: float = 0.0,
    outlier_fraction: float = 0.0,
    outlier_range: tuple[float, float] = (0.3, 5.0),
) -> np.ndarray:
    """Gaussian axial noise ``sigma`` [m] on valid pixels, and a share of uniform outliers."""
    out = depth.astype(np.float64).copy()
    valid = out > 0
    out[valid] += rng.normal(0.0, sigma, size=int(valid.sum())) if sigma > 0 else 0.0
    if outlier_fraction > 0:
        m = rng.random(out.shape) < outlier_fraction
        out[m] = rng.uniform(*outlier_range, size=int(m.sum()))
    return out.astype(np.float32)
