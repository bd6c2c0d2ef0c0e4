"""YOLOv2 assembled from its parts: backbone, head, box coder (post-processing is separate).

``YoloV2.forward`` returns the raw grid (N, A*(5+C), H/s, W/s) for the output stride s
(32 unless the config says 16 or 8) in every mode; the loss
(vlink.training.loss) and the decode (:class:`~vlink.detector.box_coder.BoxCoder`,
:meth:`YoloV2.decode`) work from it.
"""

from __future__ import annotations

import torch
from torch import nn

from vlink.detector.backbone import build_backbone
from vlink.detector.box_coder import STRIDE, BoxCoder
from vlink.detector.head import YoloHead
from vlink.detector.model_config import ModelConfig, PostConfig  # noqa: F401 (re-exported)
from vlink.errors import InputError


class YoloV2(nn.Module):
    """Backbone -> head; ``forward(x)`` (N, 3, H, W) in [0, 1] -> raw grid."""

    def __init__(self, backbone: nn.Module, head: YoloHead, coder: BoxCoder) -> None:
        super().__init__()
        self.backbone = backbone
        self.head = head
        self.coder = coder
        self.register_buffer("anchors", coder.anchors.clone())

    @property
    def num_classes(self) -> int:
        return self.head.num_classes

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 4 or x.shape[1] != 3 or x.shape[2] % STRIDE or x.shape[3] % STRIDE:
            raise InputError(f"input must be (N, 3, H, W) with H, W multiples of 32, got {x.shape}")
        return self.head(self.backbone(x))

    def decode(self, raw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Raw grid -> (boxes (N, P, 4) xyxy input pixels, scores (N, P, C))."""
        self.coder.anchors = self.anchors
        return self.coder.decode(raw)


class DecodedYolo(nn.Module):
    """Wrapper for export: x -> (raw grid, boxes, scores)."""

    def __init__(self, model: YoloV2) -> None:
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        raw = self.model(x)
        boxes, scores = self.model.decode(raw)
        return raw, boxes, scores


def build_model(cfg: ModelConfig, num_classes: int, anchors: torch.Tensor | list) -> YoloV2:
    """A fresh :class:`YoloV2` of ``cfg`` for ``num_classes`` with ``anchors`` (A, 2) pixels."""
    coder = BoxCoder(anchors, num_classes, cfg.stride)
    if coder.num_anchors != cfg.num_anchors:
        raise InputError(f"{coder.num_anchors} anchors given, config says {cfg.num_anchors}")
    backbone = build_backbone(cfg.arch, cfg.width, cfg.stride, cfg.channels)
    head = YoloHead(backbone.out_channels, cfg.num_anchors, num_classes)
    return YoloV2(backbone, head, coder)
