"""Training samples from one or more :class:`vlink.data.dataset.DatasetSplit` folders.

A sample is the (augmented) uint8 image and its targets in *image* pixels; the loop then
letterboxes each batch onto the (possibly multi-scale) input size with THE
:func:`~vlink.detector.preprocess.preprocess`, so training sees what the runtime sees.

Several splits are joined end to end (``extra_train`` in the training config): sample ``i``
of the join is sample ``i - start_k`` of split ``k``. A single split gives the same samples,
augmentation seeds included, as before the join existed.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
import yaml
from torch.utils.data import Dataset

from vlink.data.dataset import DatasetSplit
from vlink.detector.preprocess import letterbox_info, preprocess
from vlink.errors import DataError
from vlink.training.augment import AugmentConfig, augment, build_augment


class BallDataset(Dataset):
    """``ds[i] -> (rgb (H, W, 3) uint8, targets (M, 6) float64 [class, x1, y1, x2, y2, crowd])``."""

    def __init__(
        self,
        split: DatasetSplit | Sequence[DatasetSplit],
        augment_cfg: AugmentConfig | None = None,
        seed: int = 0,
        cache: bool = True,
        limit: int | None = None,
    ) -> None:
        self.splits = [split] if isinstance(split, DatasetSplit) else list(split)
        #: index of each split's first sample in the join, then the total
        self.starts = np.cumsum([0, *(len(s) for s in self.splits)])
        total = int(self.starts[-1])
        self.n = total if limit is None else min(limit, total)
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

    def locate(self, i: int) -> tuple[DatasetSplit, int]:
        """The split that holds sample ``i`` of the join, and its index there."""
        if not 0 <= i < self.n:
            raise IndexError(f"sample {i} out of range for {self.n} samples")
        k = int(np.searchsorted(self.starts, i, side="right")) - 1
        return self.splits[k], i - int(self.starts[k])

    def targets(self, i: int) -> np.ndarray:
        split, j = self.locate(i)
        labels = split.labels(j)
        if not labels:
            return np.zeros((0, 6))
        return np.array(
            [[lb.class_id, *lb.box_xyxy, float(lb.iscrowd)] for lb in labels], dtype=np.float64
        )

    def image(self, i: int) -> np.ndarray:
        if self._cache is None:
            split, j = self.locate(i)
            return split.read_rgb(j)
        if i not in self._cache:
            t0 = time.perf_counter()
            split, j = self.locate(i)
            self._cache[i] = split.read_rgb(j)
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
            split, j = self.locate(i)
            im = split.images[j]
            info = letterbox_info(int(im["height"]), int(im["width"]), input_size)
            for lb in split.labels(j):
                if not lb.iscrowd:
                    b = info.to_input(lb.box_xyxy[None])[0]
                    out.append([b[2] - b[0], b[3] - b[1]])
        return np.array(out, dtype=np.float64).reshape(-1, 2)


def dataset_seed(split: DatasetSplit) -> int | None:
    """The ``seed`` in the ``dataset.yaml`` beside ``split`` (None where there is none)."""
    meta = split.root.parent / "dataset.yaml"
    try:
        seed = yaml.safe_load(meta.read_text(encoding="utf-8")).get("seed")
    except (OSError, yaml.YAMLError, AttributeError):
        return None
    return seed if isinstance(seed, int) else None


def check_disjoint(train: Sequence[DatasetSplit], held_out: Sequence[DatasetSplit]) -> None:
    """Raise :class:`DataError` where two training splits, or a training and a held-out split,
    share a scene.

    ``vlink synth`` makes frame ``i`` from the dataset's seed and ``i`` alone, so a scene is
    identified by ``(seed, frame_index)``: two splits of one seed share scenes wherever their
    frame indices meet, even in folders made by separate runs. Images whose seed or frame
    index is unknown (no ``dataset.yaml`` beside the split, no ``frame_index``) are identified
    by resolved folder and image id: only the same folder given twice is caught for them.
    """

    def scenes(split: DatasetSplit) -> set[tuple[object, int]]:
        seed, folder = dataset_seed(split), str(split.root.resolve())
        return {
            (seed, int(im["frame_index"]))
            if seed is not None and "frame_index" in im
            else (folder, int(im["id"]))
            for im in split.images
        }

    seen: list[tuple[DatasetSplit, set[tuple[object, int]]]] = []
    for role, splits in (("training", train), ("held-out", held_out)):
        for split in splits:
            mine = scenes(split)
            for other, theirs in seen:
                shared = mine & theirs
                if split.root.resolve() == other.root.resolve():
                    twice = (
                        "both a training and a held-out"
                        if role == "held-out"
                        else "twice a training"
                    )
                    raise DataError(f"split {str(split.root)!r} is {twice} split")
                if shared:
                    first = min(f for _, f in shared)
                    raise DataError(
                        f"{role} split {str(split.root)!r} shares {len(shared)} scenes with "
                        f"training split {str(other.root)!r} (the same seed and frame index, "
                        f"e.g. frame {first}): extra training data needs its own --seed"
                    )
            if role == "training":
                seen.append((split, mine))


def held_out_splits(root: Path) -> list[DatasetSplit]:
    """The ``val`` and ``test`` splits under ``root`` that exist."""
    found = [root / s for s in ("val", "test") if (root / s / "annotations.json").is_file()]
    return [DatasetSplit(p) for p in found]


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
