"""Clean depth -> COCO labels of the balls in a frame.

A pixel belongs to ball ``k`` (centre ``c``, radius ``r``, camera frame) when its ray
``d = K^-1 (u, v, 1)`` hits the sphere and the rendered depth lies on it:

    silhouette:  |c|^2 - (c . d)^2 / |d|^2 <= r^2  and  c . d > 0
    on sphere:   | |z d - c| - r | <= 1 mm + 1 % of r      (z: the clean depth, > 0)

Anything in front of the ball (the arm, another ball, a distractor) puts its own depth on
the ray and fails the second test, so occlusion comes from the depth buffer itself. Where two
spheres both pass (at a contact point), the pixel goes to the one with the smaller residual.
The renderer's segmentation pass is not used (docs/decisions.md, "Labels from depth"): its
rim pixels can disagree with the depth pass by one pixel; the masks are tested against
that pass.

For each ball: the tight box of its visible pixels in edge coordinates (pixels ``u0..u1``
give ``x1 = u0, x2 = u1 + 1``, see :mod:`vlink.geometry`), an RLE mask (pycocotools), the
area (visible pixel count), the visible fraction and the centre in the camera and world
frames. The visible fraction is ``visible pixels / pixels of the unoccluded silhouette``,
counted over the whole image plane (a ball cut by the image border counts as partly hidden).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from pycocotools import mask as mask_utils

from vlink.errors import InputError
from vlink.geometry import check_K, invert_transform, transform_points

#: Silhouettes larger than this (per side, px) are counted inside the image only.
_MAX_GRID = 4096


def _window(
    c: NDArray[np.float64], radius: float, K: NDArray[np.float64], shape: tuple[int, int]
) -> tuple[int, int, int, int]:
    """Pixel window ``(u0, u1, v0, v1)`` (inclusive) of the sphere's silhouette, padded by
    2 px, on the whole image plane; the image itself when the sphere reaches behind the camera
    or the silhouette is huge."""
    H, W = shape
    dist = float(np.linalg.norm(c))
    if c[2] - radius <= 1e-3 or dist <= radius:
        return 0, W - 1, 0, H - 1
    # bounding box of the tangency circle
    a = np.arcsin(radius / dist)
    axis = c / dist
    e1 = np.cross(axis, [0.0, 1.0, 0.0] if abs(axis[1]) < 0.9 else [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    phi = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    ring = np.outer(np.cos(phi), e1) + np.outer(np.sin(phi), e2)
    rim = dist * np.cos(a) * (np.cos(a) * axis + np.sin(a) * ring)
    uv = rim[:, :2] / rim[:, 2:] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    lo, hi = np.floor(uv.min(0)) - 2, np.ceil(uv.max(0)) + 2
    if np.any(hi - lo >= _MAX_GRID):
        return 0, W - 1, 0, H - 1
    return int(lo[0]), int(hi[0]), int(lo[1]), int(hi[1])


def _rays(
    K: NDArray[np.float64], u0: int, u1: int, v0: int, v1: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``xb`` (h, w) and ``yb`` (h, 1) of ``K^-1 (u, v, 1)`` over the window."""
    u = np.arange(u0, u1 + 1, dtype=np.float64)
    v = np.arange(v0, v1 + 1, dtype=np.float64)
    yb = ((v - K[1, 2]) / K[1, 1])[:, None]
    xb = (u[None, :] - K[0, 2] - K[0, 1] * yb) / K[0, 0]
    return xb, yb


def _hits(
    c: NDArray[np.float64], radius: float, xb: NDArray[np.float64], yb: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """Whether each ray ``(xb, yb, 1)`` of the window meets the sphere (module docstring)."""
    cd = c[0] * xb + c[1] * yb + c[2]
    dd = xb**2 + yb**2 + 1.0
    return (c @ c - cd**2 / dd <= radius**2) & (cd > 0)


def silhouette_pixels(
    center_cam: NDArray[np.float64], radius: float, K: NDArray[np.float64], shape: tuple[int, int]
) -> int:
    """Number of pixel centres whose rays hit the sphere (module docstring), whole image plane.

    When the sphere reaches behind the camera or its silhouette is huge, only the ``shape``
    (H, W) image is counted.
    """
    K = check_K(K)
    c = np.asarray(center_cam, dtype=np.float64)
    if float(np.linalg.norm(c)) <= radius:
        return shape[0] * shape[1]
    xb, yb = _rays(K, *_window(c, radius, K, shape))
    return int(_hits(c, radius, xb, yb).sum())


def sphere_residual(
    center_cam: NDArray[np.float64],
    radius: float,
    K: NDArray[np.float64],
    depth_m: NDArray[np.floating],
) -> tuple[tuple[slice, slice], NDArray[np.float64]]:
    """Where the depth lies on the sphere: ``(window, residual)``, residual (h, w) [m] of
    ``| |z d - c| - r |`` inside the silhouette, ``inf`` elsewhere (and where z <= 0).

    ``window`` is the (rows, cols) slice of the image that holds the silhouette.
    """
    c = np.asarray(center_cam, dtype=np.float64)
    H, W = depth_m.shape
    u0, u1, v0, v1 = _window(c, radius, K, (H, W))
    u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, W - 1), min(v1, H - 1)
    if u0 > u1 or v0 > v1:  # the silhouette lies outside the image
        return (slice(0, 0), slice(0, 0)), np.full((0, 0), np.inf)
    win = (slice(v0, v1 + 1), slice(u0, u1 + 1))
    xb, yb = _rays(K, u0, u1, v0, v1)
    z = np.asarray(depth_m[win], dtype=np.float64)
    dx, dy, dz = z * xb - c[0], z * yb - c[1], z - c[2]
    res = np.abs(np.sqrt(dx * dx + dy * dy + dz * dz) - radius)
    res[~(_hits(c, radius, xb, yb) & (z > 0))] = np.inf
    return win, res


def visible_masks(
    spheres_cam: list[tuple[NDArray[np.float64], float]],
    K: NDArray[np.float64],
    depth_m: NDArray[np.floating],
) -> list[NDArray[np.bool_]]:
    """(H, W) visible mask of each sphere ``(center_cam, radius)`` from the clean depth
    (module docstring: silhouette, on-sphere within 1 mm + 1 % of r, smaller residual wins)."""
    K = check_K(K)
    H, W = depth_m.shape
    owner = np.full((H, W), -1, np.int32)
    best = np.full((H, W), np.inf)
    for k, (c, r) in enumerate(spheres_cam):
        win, res = sphere_residual(c, r, K, depth_m)
        take = (res <= 1e-3 + 0.01 * r) & (res < best[win])
        best[win][take] = res[take]
        owner[win][take] = k
    return [owner == k for k in range(len(spheres_cam))]


def tight_box(mask: NDArray[np.bool_]) -> tuple[float, float, float, float]:
    """Edge-coordinate ``xyxy`` of a non-empty (H, W) mask."""
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        raise InputError("empty mask has no box")
    return float(cols[0]), float(rows[0]), float(cols[-1] + 1), float(rows[-1] + 1)


def encode_rle(mask: NDArray[np.bool_]) -> dict[str, Any]:
    """COCO RLE ``{"size": [H, W], "counts": str}`` of an (H, W) bool mask."""
    rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    return {"size": [int(rle["size"][0]), int(rle["size"][1])], "counts": rle["counts"].decode()}


def ball_annotations(
    balls: list[tuple[int, NDArray[np.float64], float]],
    K: NDArray[np.float64],
    T_world_cam: NDArray[np.float64],
    min_visible_pixels: int,
    depth_m: NDArray[np.floating],
) -> list[dict[str, Any]]:
    """COCO annotations (without ``id``/``image_id``) of the visible balls of one frame.

    Args:
        balls: ``(category_id, center_world (3,), radius)`` per ball; category ids from 1.
        K, T_world_cam: the frame's camera.
        min_visible_pixels: balls with fewer visible pixels get ``iscrowd = 1``.
        depth_m: (H, W) the clean (noise-free) depth of the frame [m], 0 = nothing hit.

    Balls with no visible pixel get no annotation. Order follows ``balls``.
    """
    T_cam_world = invert_transform(T_world_cam)
    spheres = [(transform_points(T_cam_world, cw), r) for _, cw, r in balls]
    masks = visible_masks(spheres, K, depth_m)
    out = []
    for (cat, center_world, _), (center_cam, radius), mask in zip(
        balls, spheres, masks, strict=True
    ):
        n = int(mask.sum())
        if n == 0:
            continue
        x1, y1, x2, y2 = tight_box(mask)
        full = silhouette_pixels(center_cam, radius, K, mask.shape)
        out.append(
            {
                "category_id": int(cat),
                "bbox": [x1, y1, x2 - x1, y2 - y1],
                "area": float(n),
                "iscrowd": int(n < min_visible_pixels),
                "segmentation": encode_rle(mask),
                "center_cam": [float(x) for x in center_cam],
                "center_world": [float(x) for x in center_world],
                "radius": float(radius),
                "visible_fraction": float(min(1.0, n / max(full, 1))),
            }
        )
    return out
