"""Training augmentation with torchvision.transforms.v2 (boxes move with the pixels).

Colour jitter (brightness, contrast, saturation, hue: the HSV jitter), a horizontal flip,
a random affine of scale and translation (what leaves the frame is cropped; grey 114 fills
what enters it), then boxes are clamped to the image and boxes under ``min_box`` pixels
dropped (v2.SanitizeBoundingBoxes). Every sample's randomness comes from a seed derived from
(run seed, epoch, sample index), so runs repeat and do not depend on how samples are
spread over processes.
"""

from __future__ import annotations

import numpy as np
import torch
from pydantic import Field
from torchvision import tv_tensors
from torchvision.transforms import v2

from vlink.config import Config
from vlink.detector.preprocess import PAD_VALUE


class AugmentConfig(Config):
    """Augmentation of training images (all off with ``enabled=false``)."""

    enabled: bool = True
    brightness: float = Field(0.3, ge=0)  #: colour jitter factors (v2.ColorJitter)
    contrast: float = Field(0.3, ge=0)
    saturation: float = Field(0.4, ge=0)
    hue: float = Field(0.015, ge=0, le=0.5)  #: small: the classes differ by colour
    flip_lr: float = Field(0.5, ge=0, le=1)  #: probability of a left-right flip
    scale: tuple[float, float] = (0.8, 1.25)  #: affine scale range
    translate: float = Field(0.1, ge=0, le=0.5)  #: affine shift, fraction of the size
    min_box: float = Field(3.0, ge=0)  #: boxes smaller than this [px] after the crop go


def build_augment(cfg: AugmentConfig) -> v2.Transform:
    return v2.Compose(
        [
            v2.ColorJitter(cfg.brightness, cfg.contrast, cfg.saturation, cfg.hue),
            v2.RandomHorizontalFlip(cfg.flip_lr),
            v2.RandomAffine(
                degrees=0.0, translate=(cfg.translate, cfg.translate), scale=cfg.scale,
                fill=PAD_VALUE,
            ),
            v2.ClampBoundingBoxes(),
            v2.SanitizeBoundingBoxes(min_size=cfg.min_box),
        ]
    )


def augment(
    transform: v2.Transform,
    rgb: np.ndarray,
    boxes_xyxy: np.ndarray,
    extra: np.ndarray,
    seed: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Augment one (H, W, 3) uint8 image with its (M, 4) boxes and (M, k) per-box values.

    Returns the new image, boxes and the per-box values of the boxes that survive.
    """
    h, w = rgb.shape[:2]
    img = tv_tensors.Image(torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1))
    boxes = tv_tensors.BoundingBoxes(
        torch.as_tensor(boxes_xyxy, dtype=torch.float32).reshape(-1, 4),
        format="XYXY",
        canvas_size=(h, w),
    )
    idx = torch.arange(len(boxes))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        out = transform({"image": img, "boxes": boxes, "labels": idx})
    keep = out["labels"].numpy()
    return (
        out["image"].permute(1, 2, 0).numpy().copy(),
        out["boxes"].numpy().astype(np.float64).reshape(-1, 4),
        np.asarray(extra)[keep],
    )
