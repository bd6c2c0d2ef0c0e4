"""What a training run says about itself: its first line, the metadata every checkpoint
starts with, the error of a diverged loss, and the decoding still ahead of the first epoch."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from vlink.data.scenes import SceneRecord
from vlink.errors import TrainingError
from vlink.training.config import TrainConfig
from vlink.training.data import BallDataset
from vlink.training.distributed import DistInfo


def run_line(
    cfg: TrainConfig,
    ds: BallDataset,
    n_val_split: int,
    planned: int,
    fixed_epochs: int | None,
    device: torch.device,
    dinfo: DistInfo,
    amp_dtype: torch.dtype | None,
) -> str:
    """The run's first line: model, data, epochs (and why that many), device, precision."""
    limit = f" (time_limit {cfg.time_limit:g} min)" if cfg.time_limit is not None else ""
    if fixed_epochs is not None and fixed_epochs != cfg.epochs:
        limit += f" (fixed by the run's time limit; the config asks {cfg.epochs})"
    joined = f" from {ds.n_splits_used} splits" if ds.n_splits_used > 1 else ""
    precision = {torch.float16: "float16", torch.bfloat16: "bfloat16"}.get(amp_dtype, "float32")
    precision += ", channels-last" if cfg.channels_last else ""
    return (
        f"training {cfg.model.arch} YOLOv2 on {len(ds)} images{joined} "
        f"({cfg.val_images(n_val_split)} val) for {planned} epochs{limit}: {device}, "
        f"{torch.get_num_threads()} threads x {dinfo.world_size} process(es), {precision}"
    )


def diverged(loss: float, epoch: int, step: int, lr: float, last_path: Path) -> TrainingError:
    """The error of a loss that is not finite at (0-based) ``epoch`` and ``step``.

    float16's scaler skips steps whose gradients overflow; a forward that is not finite has
    already put itself into the batch-norm statistics, so the run cannot go on.
    """
    kept = (
        f"{last_path.name} holds epoch {epoch} as it ended"
        if epoch > 0
        else "no epoch ended, so nothing was written"
    )
    return TrainingError(
        f"training diverged: loss {loss} at epoch {epoch + 1}, step {step + 1} "
        f"(lr {lr:.2e}); {kept}: check the data, or train with a lower optim.lr (a new --out)"
    )


def run_meta(
    cfg: TrainConfig,
    fingerprint: dict[str, object],
    scenes: SceneRecord,
    names: list[str],
    anchors: np.ndarray,
) -> dict:
    """What every checkpoint of the run holds first: the configs, the data's fingerprint
    (training/resume.py), the scenes it trains on (vlink.data.scenes), the class names and
    the anchors [input px], all loadable with ``torch.load(..., weights_only=True)``."""
    return {
        "model_config": cfg.model.model_dump(mode="json"),
        "post_config": cfg.post.model_dump(mode="json"),
        "train_config": cfg.model_dump(mode="json"),
        "data": fingerprint,
        "train_scenes": scenes,
        "class_names": names,
        "anchors": torch.tensor(anchors, dtype=torch.float32),
    }


def pending_decode_seconds(ds: BallDataset, share: int) -> float:
    """Seconds this process will still spend decoding images into the cache in the first
    epoch: the mean decode so far times the images of its ``share`` not cached yet. Zero
    without a cache, or when loader workers decode (their time is in the steps)."""
    n = ds.n_cached
    return ds.decode_seconds / n * max(0, share - n) if n else 0.0
