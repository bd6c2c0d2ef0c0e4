"""Training augmentation: HSV jitter and a cv2 affine, then torchvision.transforms.v2 for the boxes.

HSV jitter (Darknet's hue / saturation / exposure, as look-up tables on uint8 through
cv2's HSV conversion); then a random affine of scale and translation (what leaves the
frame is cropped; grey 114 fills what enters it), warped by cv2 with its boxes mapped by
the same matrix, exactly, as it holds no rotation; then, box-aware with
tv_tensors.BoundingBoxes, a horizontal flip, boxes clamped to the image and boxes under
``min_box`` pixels dropped (v2.SanitizeBoundingBoxes).
Every sample's randomness comes from a seed derived from (run seed, epoch, sample index),
so runs repeat and do not depend on how samples are spread over processes.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch
from torchvision import tv_tensors
from torchvision.transforms import v2

from vlink.detector.preprocess import PAD_VALUE
from vlink.training.augment_config import AugmentConfig


def build_augment(cfg: AugmentConfig) -> v2.Transform:
    """The box-aware torchvision steps that follow the colour jitter and the affine."""
    return v2.Compose(
        [
            v2.RandomHorizontalFlip(cfg.flip_lr),
            v2.ClampBoundingBoxes(),
            v2.SanitizeBoundingBoxes(min_size=cfg.min_box),
        ]
    )


def random_affine(
    rgb: np.ndarray, boxes_xyxy: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Scale by s ~ U(cfg.scale) about the image centre c and shift by t, |t| <= translate x size.

    A point p [px, pixel edges at integers] goes to ``p' = s (p - c) + c + t``; boxes (M, 4)
    xyxy go by the same map (exact: no rotation or shear). cv2 indexes pixel centres, so its
    matrix carries the half-pixel term ``(s - 1) / 2``. Returns the warped (H, W, 3) uint8
    image and the moved boxes, not yet clamped to the frame. The identity draws nothing.
    """
    if cfg.translate == 0 and tuple(cfg.scale) == (1.0, 1.0):
        return rgb, boxes_xyxy
    h, w = rgb.shape[:2]
    s = rng.uniform(*cfg.scale)
    tx, ty = rng.uniform(-1, 1, 2) * cfg.translate * (w, h)
    ox, oy = (1 - s) * w / 2 + tx, (1 - s) * h / 2 + ty  # p' = s p + o
    half = (s - 1) / 2
    M = np.array([[s, 0.0, ox + half], [0.0, s, oy + half]])
    fill = (PAD_VALUE,) * 3
    out = cv2.warpAffine(rgb, M, (w, h), flags=cv2.INTER_LINEAR, borderValue=fill)
    moved = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4) * s + (ox, oy, ox, oy)
    return out, moved


def hsv_jitter(rgb: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """(H, W, 3) uint8 RGB with hue shifted by +-``hue`` and S, V scaled by 1 +- gains."""
    gh, gs, gv = rng.uniform(-1, 1, 3) * (cfg.hue, cfg.saturation, cfg.value)
    h, s, v = cv2.split(cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV))
    x = np.arange(256, dtype=np.float64)
    lut_h = np.mod(x + gh * 180.0, 180).astype(np.uint8)  # OpenCV hue is 0..179
    lut_s = np.clip(x * (1 + gs), 0, 255).astype(np.uint8)
    lut_v = np.clip(x * (1 + gv), 0, 255).astype(np.uint8)
    hsv = cv2.merge((cv2.LUT(h, lut_h), cv2.LUT(s, lut_s), cv2.LUT(v, lut_v)))
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


def augment(
    transform: v2.Transform,
    rgb: np.ndarray,
    boxes_xyxy: np.ndarray,
    extra: np.ndarray,
    seed: int,
    cfg: AugmentConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Augment one (H, W, 3) uint8 image with its (M, 4) boxes and (M, k) per-box values.

    Returns the new image, boxes and the per-box values of the boxes that survive.
    """
    rng = np.random.default_rng(seed)
    rgb = hsv_jitter(rgb, cfg, rng)
    rgb, boxes_xyxy = random_affine(rgb, boxes_xyxy, cfg, rng)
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
