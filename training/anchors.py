"""Anchors by k-means over the training boxes with the distance d = 1 - IoU (YOLO9000, 2.2).

Boxes are compared by shape only (both centred at the origin), so IoU(b, c) =
min(w_b, w_c) min(h_b, h_c) / (w_b h_b + w_c h_c - min(w_b, w_c) min(h_b, h_c)).
Sizes are in network-input pixels (the letterbox applied to each image's boxes).
"""

from __future__ import annotations

import numpy as np

from vlink.errors import InputError


def wh_iou(wh: np.ndarray, centroids: np.ndarray) -> np.ndarray:
    """Shape IoU of (M, 2) sizes against (K, 2) centroids -> (M, K)."""
    inter = np.minimum(wh[:, None, 0], centroids[None, :, 0]) * np.minimum(
        wh[:, None, 1], centroids[None, :, 1]
    )
    union = (wh[:, 0] * wh[:, 1])[:, None] + (centroids[:, 0] * centroids[:, 1])[None] - inter
    return inter / union


def kmeans_anchors(
    wh: np.ndarray, k: int, rng: np.random.Generator, iters: int = 300
) -> np.ndarray:
    """``k`` anchors (k, 2) from box sizes ``wh`` (M, 2) [px], sorted by area.

    k-means++-style seeding on 1 - IoU, then Lloyd iterations (centroid = median of its
    members, which is robust for 1 - IoU). With fewer distinct sizes than ``k``, the
    missing anchors are spread geometrically over the observed range.
    """
    wh = np.asarray(wh, dtype=np.float64).reshape(-1, 2)
    wh = wh[(wh > 0).all(axis=1)]
    if len(wh) == 0:
        raise InputError("no boxes to compute anchors from")
    if len(np.unique(wh, axis=0)) < k:
        lo, hi = wh.min(axis=0), wh.max(axis=0) * 1.0001
        t = np.linspace(0, 1, k)[:, None]
        return np.exp(np.log(lo) * (1 - t) + np.log(hi) * t)
    c = [wh[rng.integers(len(wh))]]
    for _ in range(1, k):
        d = 1 - wh_iou(wh, np.array(c)).max(axis=1)
        p = d**2 / (d**2).sum() if d.sum() > 0 else None
        c.append(wh[rng.choice(len(wh), p=p)])
    centroids = np.array(c)
    for _ in range(iters):
        assign = np.argmax(wh_iou(wh, centroids), axis=1)
        new = np.array(
            [
                np.median(wh[assign == j], axis=0) if np.any(assign == j) else centroids[j]
                for j in range(k)
            ]
        )
        if np.allclose(new, centroids):
            break
        centroids = new
    return centroids[np.argsort(centroids.prod(axis=1))]


def mean_best_iou(wh: np.ndarray, anchors: np.ndarray) -> float:
    """Mean over boxes of the best shape IoU with an anchor (how well the anchors fit)."""
    return float(wh_iou(np.asarray(wh, float), np.asarray(anchors, float)).max(axis=1).mean())
