"""A training run's inputs, checked before any work: the data, the output folder (taken
under its lock), the checkpoint it resumes and the anchors."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from vlink.data.dataset import DatasetSplit
from vlink.errors import ConfigError, DataError
from vlink.io import check_not_over_inputs, ensure_writable_dir, hold_folder
from vlink.jobs import check_job_output
from vlink.training.anchors import kmeans_anchors, mean_best_iou
from vlink.training.config import TrainConfig
from vlink.training.data import BallDataset, check_images_read, training_splits
from vlink.training.distributed import DistInfo, broadcast_float
from vlink.training.resume import checkpoint_to_resume, data_fingerprint


def hold_out(out: Path, held: contextlib.ExitStack, dinfo: DistInfo, take: bool) -> None:
    """Where ``take`` (rank 0 only), take ``out``'s lock into ``held``
    (:func:`vlink.io.hold_folder`); every rank then raises rank 0's refusal alike (under
    torchrun the others would otherwise go on into the first collective and fail there)."""
    refused = ""
    if take:
        try:
            held.enter_context(hold_folder(out, "vlink train"))
        except DataError as e:
            refused = str(e)
    if broadcast_float(1.0 if refused else 0.0, dinfo):
        raise DataError(refused or f"{str(out)!r} is in use by another vlink train (rank 0)")


@dataclass
class RunInputs:
    """The run's data, output paths, the checkpoint it resumes (or None) and its anchors."""

    dinfo: DistInfo
    device: torch.device
    local_bs: int
    train_splits: list[DatasetSplit]
    val_split: DatasetSplit
    names: list[str]
    ds: BallDataset
    out: Path
    fingerprint: dict[str, object]
    ckpt: dict | None
    anchors: np.ndarray
    anchor_fit: float

    @property
    def last_path(self) -> Path:
        return self.out / "last.pt"

    @property
    def best_path(self) -> Path:
        return self.out / "best.pt"

    @property
    def csv_path(self) -> Path:
        return self.out / "results.csv"

    @property
    def png_path(self) -> Path:
        return self.out / "curves.png"


def run_inputs(
    cfg: TrainConfig, resume: bool, held: contextlib.ExitStack, dinfo: DistInfo, device
) -> RunInputs:
    """Check the config, data and output folder, take the folder, fit or restore anchors.

    The folder's lock first where it exists (a running job's folder is refused as in use,
    before its files are judged); the checks that may refuse the run before the folder is
    made (a refused run leaves none behind); then the folder and its lock.
    """
    if cfg.batch_size % dinfo.world_size:
        raise ConfigError(
            f"batch_size={cfg.batch_size} must divide over {dinfo.world_size} processes"
        )
    local_bs = cfg.batch_size // dinfo.world_size
    train_splits, val_split, names = training_splits(Path(cfg.data), cfg.extra_train)
    ds = BallDataset(train_splits, cfg.augment, cfg.seed, cfg.cache_images, cfg.limit_train)
    if len(ds) == 0:
        raise DataError(f"training split {str(train_splits[0].root)!r} has no images")
    out = Path(cfg.out)
    # on every rank (they only read), so that all of them stop alike
    splits = [("training split", s.root) for s in train_splits]
    check_not_over_inputs(out, [*splits, ("validation split", val_split.root)], folder=True)
    check_job_output(out, TrainConfig)
    locked = dinfo.is_main and out.is_dir()
    hold_out(out, held, dinfo, take=locked)
    fingerprint = data_fingerprint(train_splits, val_split)
    ckpt = checkpoint_to_resume(cfg, out / "last.pt", resume, fingerprint, train_splits, val_split)
    wh = ds.box_sizes(cfg.model.input_size) if ckpt is None else None
    if wh is not None and len(wh) == 0:
        raise DataError("the training split has no (non-crowd) boxes to learn from")
    check_images_read(val_split, cfg.val_images(len(val_split)), "validation split")
    if dinfo.is_main and not locked:
        ensure_writable_dir(out)
    hold_out(out, held, dinfo, take=dinfo.is_main and not locked)
    if ckpt is not None:
        anchors = np.asarray(ckpt["anchors"].tolist())
    else:
        anchors = kmeans_anchors(wh, cfg.model.num_anchors, np.random.default_rng(cfg.anchor_seed))
    anchor_fit = mean_best_iou(wh, anchors) if not resume else 0.0  # not resume: wh is set
    return RunInputs(
        dinfo, device, local_bs, train_splits, val_split, names, ds, out, fingerprint, ckpt,
        anchors, anchor_fit,
    )  # fmt: skip
