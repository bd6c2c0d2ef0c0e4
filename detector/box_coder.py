"""YOLOv2 box coder: the raw grid <-> boxes against the anchors (YOLO9000 paper, eq. 2-3).

For grid cell (row i, column j), anchor a with prior size (p_w, p_h) in input pixels and
the backbone's output stride s (32 in the paper's YOLOv2; 8 or 16 for small objects):

    b_x = (j + sigmoid(t_x)) * s        b_w = p_w * exp(t_w)
    b_y = (i + sigmoid(t_y)) * s        b_h = p_h * exp(t_h)
    objectness = sigmoid(t_o),          class probabilities = softmax(class logits)

Boxes are edge-coordinate pixels of the network input (cell j spans [j s, (j+1) s)).
Flattened order of predictions: (i, j, a), i.e. index ``(i * w + j) * A + a``.
"""

from __future__ import annotations

import torch

from vlink.detector.strides import STRIDE, STRIDES
from vlink.errors import InputError

__all__ = ["MAX_LOG_SCALE", "STRIDE", "STRIDES", "BoxCoder"]

#: t_w, t_h are clamped before exp so a wild logit cannot overflow to inf.
MAX_LOG_SCALE = 8.0


class BoxCoder:
    """Decode the raw grid (N, A*(5+C), h, w) with ``anchors`` (A, 2) in input pixels.

    ``stride``: input pixels per grid cell (one of :data:`STRIDES`).
    """

    def __init__(
        self, anchors: torch.Tensor | list[list[float]], num_classes: int, stride: int = STRIDE
    ) -> None:
        a = torch.as_tensor(anchors, dtype=torch.float32)
        if a.ndim != 2 or a.shape[1] != 2 or not bool((a > 0).all()):
            raise InputError(f"anchors must be (A, 2) positive pixel sizes, got {tuple(a.shape)}")
        if stride not in STRIDES:
            raise InputError(f"stride must be one of {list(STRIDES)}, got {stride}")
        self.anchors = a
        self.num_classes = num_classes
        self.stride = int(stride)

    @property
    def num_anchors(self) -> int:
        return int(self.anchors.shape[0])

    def split(self, raw: torch.Tensor) -> torch.Tensor:
        """(N, A*(5+C), h, w) -> (N, h, w, A, 5+C)."""
        n, ch, h, w = raw.shape
        k = 5 + self.num_classes
        if ch != self.num_anchors * k:
            raise InputError(f"raw grid has {ch} channels, expected {self.num_anchors}*{k}")
        return raw.view(n, self.num_anchors, k, h, w).permute(0, 3, 4, 1, 2)

    def grid_xy(self, h: int, w: int, device: torch.device) -> torch.Tensor:
        """(h, w, 1, 2) cell offsets (j, i)."""
        ii, jj = torch.meshgrid(
            torch.arange(h, device=device, dtype=torch.float32),
            torch.arange(w, device=device, dtype=torch.float32),
            indexing="ij",
        )
        return torch.stack([jj, ii], dim=-1).unsqueeze(2)

    def decode_cxcywh(self, p: torch.Tensor) -> torch.Tensor:
        """Split grid (N, h, w, A, 5+C) -> boxes (N, h, w, A, 4) as (cx, cy, w, h) pixels."""
        h, w = p.shape[1], p.shape[2]
        xy = (self.grid_xy(h, w, p.device) + torch.sigmoid(p[..., 0:2])) * self.stride
        anchors = self.anchors.to(p.device)
        wh = torch.exp(p[..., 2:4].clamp(max=MAX_LOG_SCALE)) * anchors
        return torch.cat([xy, wh], dim=-1)

    def decode(self, raw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Raw grid -> ``boxes`` (N, h*w*A, 4) xyxy input pixels, ``scores`` (N, h*w*A, C).

        score = sigmoid(t_o) * softmax(class logits)[c].
        """
        p = self.split(raw)
        n = p.shape[0]
        b = self.decode_cxcywh(p)
        half = b[..., 2:4] / 2
        boxes = torch.cat([b[..., 0:2] - half, b[..., 0:2] + half], dim=-1)
        obj = torch.sigmoid(p[..., 4:5])
        cls = torch.softmax(p[..., 5:], dim=-1)
        return boxes.reshape(n, -1, 4), (obj * cls).reshape(n, -1, self.num_classes)

    def encode(self, box_cxcywh: torch.Tensor, cell_ij: torch.Tensor, anchor: torch.Tensor):
        """Targets (t_x*, t_y*, t_w*, t_h*) of boxes (M, 4) in cells (M, 2: i, j), anchors (M,).

        t_x* is the target of sigmoid(t_x) (the offset in the cell, in [0, 1)), t_w* of t_w.
        """
        xy = box_cxcywh[:, 0:2] / self.stride - cell_ij.flip(-1).to(box_cxcywh.dtype)
        wh = torch.log(box_cxcywh[:, 2:4] / self.anchors.to(box_cxcywh.device)[anchor])
        return torch.cat([xy, wh], dim=-1)
