"""Training samples from a :class:`vlink.data.dataset.DatasetSplit`.

A sample is the (augmented) uint8 image and its targets in *image* pixels; the loop then
letterboxes each batch onto the (possibly multi-scale) input size with THE
:func:`~vlink.detector.preprocess.preprocess`, so training sees what the runtime sees.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from torch.utils.data import Dataset

from vlink.data.dataset import DatasetSplit
from vlink.detector.preprocess import letterbox_info, preprocess
from vlink.training.augment import AugmentConfig, augment, build_augment


class BallDataset(Dataset):
    """``ds[i] -> (rgb (H, W, 3) uint8, targets (M, 6) float64 [class, x1, y1, x2, y2, crowd])``."""

    def __init__(
        self,
        split: DatasetSplit,
        augment_cfg: AugmentConfig | None = None,
        seed: int = 0,
        cache: bool = True,
        limit: int | None = None,
    ) -> None:
        self.split = split
        self.n = len(split) if limit is None else min(limit, len(split))
        self.aug_cfg = augment_cfg
        self.transform = build_augment(augment_cfg) if augment_cfg and augment_cfg.enabled else None
        self.seed = seed
        self.epoch = 0
        self._cache: dict[int, np.ndarray] | None = {} if cache else None
        self.decode_seconds = 0.0  #: spent decoding images into the cache (in this process)

    def __len__(self) -> int:
        return self.n

    @property
    def n_cached(self) -> int:
        """Images decoded into this process's cache so far."""
        return len(self._cache) if self._cache is not None else 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def targets(self, i: int) -> np.ndarray:
        labels = self.split.labels(i)
        if not labels:
            return np.zeros((0, 6))
        return np.array(
            [[lb.class_id, *lb.box_xyxy, float(lb.iscrowd)] for lb in labels], dtype=np.float64
        )

    def image(self, i: int) -> np.ndarray:
        if self._cache is None:
            return self.split.read_rgb(i)
        if i not in self._cache:
            t0 = time.perf_counter()
            self._cache[i] = self.split.read_rgb(i)
            self.decode_seconds += time.perf_counter() - t0
        return self._cache[i]

    def __getitem__(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        rgb, t = self.image(i), self.targets(i)
        if self.transform is not None:
            seed = (self.seed * 1_000_003 + self.epoch * 100_003 + i) % (2**63)
            rgb, boxes, extra = augment(
                self.transform, rgb, t[:, 1:5], t[:, [0, 5]], seed, self.aug_cfg
            )
            t = np.concatenate([extra[:, :1], boxes, extra[:, 1:]], axis=1).reshape(-1, 6)
        return rgb, t

    def box_sizes(self, input_size: tuple[int, int]) -> np.ndarray:
        """(M, 2) sizes of the non-crowd training boxes in network-input pixels (for anchors)."""
        out = []
        for i in range(self.n):
            im = self.split.images[i]
            info = letterbox_info(int(im["height"]), int(im["width"]), input_size)
            for lb in self.split.labels(i):
                if not lb.iscrowd:
                    b = info.to_input(lb.box_xyxy[None])[0]
                    out.append([b[2] - b[0], b[3] - b[1]])
        return np.array(out, dtype=np.float64).reshape(-1, 2)


def collate(batch: list[tuple[np.ndarray, np.ndarray]]):
    """Keep images as a list (sizes may differ) and targets as a list."""
    return [b[0] for b in batch], [b[1] for b in batch]


def to_network(
    images: list[np.ndarray], targets: list[np.ndarray], input_size: tuple[int, int]
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Letterbox a batch with :func:`preprocess`; targets to input pixels (M, 6) tensors."""
    xs, ts = [], []
    for rgb, t in zip(images, targets, strict=True):
        x, info = preprocess(rgb, input_size)
        xs.append(x)
        tt = t.copy()
        if len(tt):
            tt[:, 1:5] = info.to_input(tt[:, 1:5])
        ts.append(torch.from_numpy(tt).float())
    return torch.from_numpy(np.concatenate(xs, axis=0)), ts
