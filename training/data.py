"""Training samples from one or more :class:`vlink.data.dataset.DatasetSplit` folders.

A sample is the (augmented) uint8 image and its targets in *image* pixels; the loop then
letterboxes each batch onto the (possibly multi-scale) input size with THE
:func:`~vlink.detector.preprocess.preprocess`, so training sees what the runtime sees.

Several splits are joined end to end (``extra_train`` in the training config): sample ``i``
of the join is sample ``i - start_k`` of split ``k``. A single split gives the same samples,
augmentation seeds included, as before the join existed.

Also the checks on what a run may train on: no frame shared between training splits or with
a held-out split (:func:`check_disjoint`). What a ``--resume`` must be given is in
:mod:`vlink.training.resume`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from vlink.data.dataset import DatasetSplit
from vlink.data.scenes import dataset_seed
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

    @property
    def n_splits_used(self) -> int:
        """How many splits hold samples of the (``limit``-cut) join."""
        return sum(1 for k, s in enumerate(self.splits) if len(s) and self.starts[k] < self.n)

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


def _scenes(split: DatasetSplit) -> set[tuple[object, int]]:
    """``{(seed, frame_index)}`` of a ``vlink synth`` split, else ``{(folder, image id)}``."""
    seed = dataset_seed(split)
    if not any("frame_index" in im for im in split.images):
        folder = str(split.root.resolve())
        return {(folder, int(im["id"])) for im in split.images}
    if seed is None:
        raise DataError(
            f"split {str(split.root)!r} has frame indices but no dataset.yaml or config.yaml "
            "beside it to say their seed: keep the split in its vlink synth folder"
        )
    return {(seed, int(im.get("frame_index", -1 - im["id"]))) for im in split.images}


def check_disjoint(train: Sequence[DatasetSplit], held_out: Sequence[DatasetSplit]) -> None:
    """Raise :class:`DataError` where two training splits, or a training and a held-out split,
    share a scene.

    ``vlink synth`` draws frame ``i`` from ``default_rng([seed, i])``, so two splits of one
    seed hold the same random draws (the same scene where their configs agree, a correlated
    one where they differ) wherever their frame indices meet, even in folders made by
    separate runs: an image is identified by ``(seed, frame_index)``. Splits without frame
    indices (not made by ``vlink synth``) are identified by folder and image id, so for them
    only the same folder given twice is caught.
    """
    seen: list[tuple[DatasetSplit, set[tuple[object, int]]]] = []
    for role, splits in (("training", train), ("held-out", held_out)):
        for split in splits:
            mine = _scenes(split)
            for other, theirs in seen:
                if split.root.resolve() == other.root.resolve():
                    twice = (
                        "both a training and a held-out"
                        if role == "held-out"
                        else "twice a training"
                    )
                    raise DataError(f"split {str(split.root)!r} is {twice} split")
                shared = mine & theirs
                if shared:
                    first = min(f for _, f in shared)
                    raise DataError(
                        f"{role} split {str(split.root)!r} shares {len(shared)} frame(s) with "
                        f"training split {str(other.root)!r} (the same seed and frame index, "
                        f"e.g. frame {first}): extra training data needs its own --seed"
                    )
            if role == "training":
                seen.append((split, mine))


def check_images_read(split: DatasetSplit, n: int, what: str) -> None:
    """DataError naming the first of ``split``'s first ``n`` colour images that cannot be
    decoded (or is not its annotated size), before training starts: the validation images
    are otherwise first read at the first validation, minutes or an hour into a run."""
    for i in range(n):
        try:
            split.read_rgb(i)
        except DataError as e:
            raise DataError(f"{what}: {e} (checked before training)") from None


def held_out_splits(root: Path, val: DatasetSplit | None = None) -> list[DatasetSplit]:
    """The ``val`` (``val`` where given, already read) and ``test`` splits under ``root`` that
    exist; ``test`` only where readable: training never reads it otherwise, so a damaged test
    split is left to ``vlink val`` to report."""
    out, names = ([val], ("test",)) if val is not None else ([], ("val", "test"))
    for name in names:
        if (root / name / "annotations.json").is_file():
            try:
                out.append(DatasetSplit(root / name))
            except DataError:
                if name == "val":
                    raise
    return out


def training_splits(
    data: Path, extra_train: Sequence[Path] = ()
) -> tuple[list[DatasetSplit], DatasetSplit, list[str]]:
    """Read ``data/train`` and the ``extra_train`` splits, ``data/val`` and the class names;
    check that the classes agree and that no frame is shared (:func:`check_disjoint`)."""
    train = [DatasetSplit(data / "train")]
    for path in extra_train:
        try:
            train.append(DatasetSplit(path))
        except DataError as e:
            raise DataError(f"extra_train: {e}") from None
        if not len(train[-1]):
            raise DataError(f"extra_train: split {str(path)!r} has no images")
    val = DatasetSplit(data / "val").require_images("validation split")
    names = list(train[0].class_names)
    for split in (*train[1:], val):
        if list(split.class_names) != names:
            raise DataError(
                f"{str(split.root)!r} has classes {split.class_names}, "
                f"{str(train[0].root)!r} has {names}"
            )
    check_disjoint(train, held_out_splits(data, val))
    return train, val, names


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
