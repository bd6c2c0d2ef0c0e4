"""Segmentation mask -> COCO labels of the balls in a frame.

For each ball (its body id in the renderer's segmentation mask): the tight box of its visible
pixels in edge coordinates (pixels ``u0..u1`` give ``x1 = u0, x2 = u1 + 1``, see
:mod:`vlink.geometry`), an RLE mask (pycocotools), the area (visible pixel count), the
visible fraction and the centre in the camera and world frames.

The visible fraction is ``visible pixels / pixels of the unoccluded silhouette``; the
silhouette is computed analytically: pixel (u, v) sees the ball when its ray
``d = K^-1 (u, v, 1)`` passes within the radius of the centre ``c``,
``|c|^2 - (c . d)^2 / |d|^2 <= r^2`` with ``c . d > 0``, over the whole image plane (so a ball
cut by the image border counts as partly hidden).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from pycocotools import mask as mask_utils

from vlink.geometry import check_K, deproject, invert_transform, transform_points

#: Silhouettes larger than this (per side, px) are counted inside the image only.
_MAX_GRID = 4096


def silhouette_pixels(
    center_cam: NDArray[np.float64], radius: float, K: NDArray[np.float64], shape: tuple[int, int]
) -> int:
    """Number of pixel centres whose rays hit the sphere (module docstring), whole image plane.

    When the sphere reaches behind the camera or its silhouette is huge, only the ``shape``
    (H, W) image is counted.
    """
    K = check_K(K)
    c = np.asarray(center_cam, dtype=np.float64)
    H, W = shape
    dist = float(np.linalg.norm(c))
    if dist <= radius:
        return H * W
    u0, u1, v0, v1 = 0, W - 1, 0, H - 1
    if c[2] - radius > 1e-3:
        # bounding box of the silhouette from the tangency circle, padded by 2 px
        a = np.arcsin(radius / dist)
        axis = c / dist
        e1 = np.cross(axis, [0.0, 1.0, 0.0] if abs(axis[1]) < 0.9 else [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(axis, e1)
        phi = np.linspace(0, 2 * np.pi, 72, endpoint=False)
        rim = (
            dist
            * np.cos(a)
            * (
                np.cos(a) * axis
                + np.sin(a) * (np.outer(np.cos(phi), e1) + np.outer(np.sin(phi), e2))
            )
        )
        uv = rim[:, :2] / rim[:, 2:] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
        lo, hi = np.floor(uv.min(0)) - 2, np.ceil(uv.max(0)) + 2
        if np.all(hi - lo < _MAX_GRID):
            u0, v0, u1, v1 = int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])
    u = np.arange(u0, u1 + 1, dtype=np.float64)
    v = np.arange(v0, v1 + 1, dtype=np.float64)
    yb = ((v - K[1, 2]) / K[1, 1])[:, None]
    xb = (u[None, :] - K[0, 2] - K[0, 1] * yb) / K[0, 0]
    cd = c[0] * xb + c[1] * yb + c[2]
    dd = xb**2 + yb**2 + 1.0
    hit = (c @ c - cd**2 / dd <= radius**2) & (cd > 0)
    return int(hit.sum())


def tight_box(mask: NDArray[np.bool_]) -> tuple[float, float, float, float]:
    """Edge-coordinate ``xyxy`` of a non-empty (H, W) mask."""
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        raise ValueError("empty mask has no box")
    return float(cols[0]), float(rows[0]), float(cols[-1] + 1), float(rows[-1] + 1)


def encode_rle(mask: NDArray[np.bool_]) -> dict[str, Any]:
    """COCO RLE ``{"size": [H, W], "counts": str}`` of an (H, W) bool mask."""
    rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    return {"size": [int(rle["size"][0]), int(rle["size"][1])], "counts": rle["counts"].decode()}


def on_sphere(
    mask: NDArray[np.bool_],
    depth_m: NDArray[np.floating],
    K: NDArray[np.float64],
    center_cam: NDArray[np.float64],
    radius: float,
) -> NDArray[np.bool_]:
    """The pixels of ``mask`` whose depth deprojects onto the sphere, within 1 mm + 1 % of r.

    pybullet's EGL plugin draws the segmentation in a second pass, and at a ball's rim the two
    passes now and then disagree by a pixel (seen: one pixel in eight frames, reading the floor
    2.7 m behind the ball); such a pixel would wreck any fit of the label to the depth.
    """
    v, u = np.nonzero(mask)
    z = np.asarray(depth_m, dtype=np.float64)[v, u]
    pts = deproject(u, v, z, K)
    ok = np.abs(np.linalg.norm(pts - center_cam, axis=1) - radius) <= 1e-3 + 0.01 * radius
    out = np.zeros_like(mask)
    out[v[ok], u[ok]] = True
    return out


def ball_annotations(
    seg: NDArray[np.int32],
    balls: list[tuple[int, int, NDArray[np.float64], float]],
    K: NDArray[np.float64],
    T_world_cam: NDArray[np.float64],
    min_visible_pixels: int,
    depth_m: NDArray[np.floating] | None = None,
) -> list[dict[str, Any]]:
    """COCO annotations (without ``id``/``image_id``) of the visible balls of one frame.

    Args:
        seg: (H, W) body id per pixel.
        balls: ``(body_id, category_id, center_world (3,), radius)`` per ball; category ids
            from 1.
        K, T_world_cam: the frame's camera.
        min_visible_pixels: balls with fewer visible pixels get ``iscrowd = 1``.
        depth_m: the clean (noise-free) depth of the same render; when given, the mask keeps
            only pixels whose depth lies on the ball (:func:`on_sphere`).

    Balls with no visible pixel get no annotation. Order follows ``balls``.
    """
    T_cam_world = invert_transform(T_world_cam)
    out = []
    for body, cat, center_world, radius in balls:
        mask = seg == body
        center_cam = transform_points(T_cam_world, center_world)
        if depth_m is not None and mask.any():
            mask = on_sphere(mask, depth_m, K, center_cam, radius)
        n = int(mask.sum())
        if n == 0:
            continue
        x1, y1, x2, y2 = tight_box(mask)
        full = silhouette_pixels(center_cam, radius, K, seg.shape)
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
