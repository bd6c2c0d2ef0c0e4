"""YOLOv2 detection head: one 1x1 convolution to ``A * (5 + C)`` channels per grid cell.

Channel layout (Darknet's region layer), for anchor ``a`` in ``0..A-1``: channels
``a*(5+C) + [0..4]`` are ``(tx, ty, tw, th, to)`` and ``a*(5+C) + 5 + c`` the class logits.
"""

from __future__ import annotations

import torch
from torch import nn


class YoloHead(nn.Module):
    """(N, C_in, h, w) -> raw grid (N, A*(5+C), h, w)."""

    def __init__(self, c_in: int, num_anchors: int, num_classes: int) -> None:
        super().__init__()
        self.num_anchors = num_anchors
        self.num_classes = num_classes
        self.conv = nn.Conv2d(c_in, num_anchors * (5 + num_classes), 1)
        nn.init.normal_(self.conv.weight, std=0.01)
        nn.init.zeros_(self.conv.bias)
        with torch.no_grad():  # objectness starts near 0.01, as detection heads usually do
            b = self.conv.bias.view(num_anchors, 5 + num_classes)
            b[:, 4] = -4.6

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(x)
