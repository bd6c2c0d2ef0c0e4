"""A learning-free reference detector: colour distance + connected components.

It has the :class:`~vlink.detector.Detector` interface (``det(rgb) -> list[Detection]``,
``class_names``), so it can stand in for the deployed ONNX model where no model file exists
yet (tests of the runtime's plumbing, baselines in benchmarks). It knows the ball colours
of :data:`vlink.data.workspace.BALL_COLORS` and nothing else: it is not what vlink deploys.

A pixel belongs to class c when its chromaticity ``rgb / (r + g + b)`` is within
``chroma_tol`` of c's and its brightness within ``[0.25, 1.6]`` x c's; a connected blob of
at least ``min_pixels`` whose box covers at most ``max_area_frac`` of the image (grey
table and floor share the white ball's chromaticity) is a detection: its tight box in edge
coordinates (``x1 = u0, x2 = u1 + 1``), score = the fraction of the box the blob fills /
(pi/4), clipped to 1.
"""

from __future__ import annotations

import cv2
import numpy as np

from vlink.data.workspace import BALL_COLORS
from vlink.detector import Detection
from vlink.errors import InputError


class ColorDetector:
    """Detect balls of known colours (see the module docstring)."""

    def __init__(
        self,
        colors: dict[str, tuple[float, float, float]] | None = None,
        chroma_tol: float = 0.06,
        min_pixels: int = 30,
        max_area_frac: float = 0.05,
    ) -> None:
        self.colors = dict(colors or BALL_COLORS)
        self.class_names = list(self.colors)
        self.chroma_tol, self.min_pixels = chroma_tol, min_pixels
        self.max_area_frac = max_area_frac

    def __call__(self, rgb: np.ndarray) -> list[Detection]:
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise InputError(f"rgb must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
        x = rgb.astype(np.float32)
        s = cv2.add(cv2.add(x[..., 0], x[..., 1]), x[..., 2]) + 1e-3  # (H, W), 0..765
        rg = np.dstack([x[..., 0] / s, x[..., 1] / s])  # chromaticity (r, g); b = 1 - r - g
        out = []
        for cid, (name, col) in enumerate(self.colors.items()):
            c = np.asarray(col, dtype=np.float32)
            cs = float(c.sum())
            # |chroma - c/|c|_1| over (r, g, b) < tol, b's error being -(dr + dg)
            d = rg - c[:2] / cs
            d2 = d[..., 0] ** 2 + d[..., 1] ** 2 + (d[..., 0] + d[..., 1]) ** 2
            mask = (d2 < self.chroma_tol**2) & (s > 0.25 * cs * 255) & (s < 1.6 * cs * 255)
            n, _, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), 8)
            for k in range(1, n):
                x0, y0, w, h, area = stats[k]
                if area < self.min_pixels or w * h > self.max_area_frac * mask.size:
                    continue
                score = float(min(1.0, area / (w * h) / (np.pi / 4)))
                box = np.array([x0, y0, x0 + w, y0 + h], dtype=np.float64)
                out.append(Detection(box, score, cid, name))
        return out
