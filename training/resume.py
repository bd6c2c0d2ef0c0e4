"""What ``vlink train --resume`` continues, and what it refuses.

A resumed run goes on from ``OUT/last.pt`` only where it is the same run: the keys of
:data:`RESUME_KEYS` as the run had them (its samples, its network, its optimiser), the same
data (each split known by the SHA-256 of its ``annotations.json``, so a moved copy resumes),
and then every state the checkpoint holds (:func:`restore`). A fresh run never writes into
an ``--out`` that holds a run (:func:`checkpoint_to_resume`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vlink.data.dataset import DatasetSplit
from vlink.detector.checkpoint import load_checkpoint
from vlink.errors import ConfigError, DataError
from vlink.training.config import TrainConfig
from vlink.training.curves import append_row, read_rows

#: what --resume must be given as the run had it: the keys that decide the samples of each
#: step, the network the weights belong to, the optimiser the state belongs to and the
#: validation best_map was measured by (the data itself is compared by fingerprint,
#: :func:`check_same_data`; extra_train by count)
RESUME_KEYS = (
    "seed", "batch_size", "limit_train", "multiscale", "augment",  # the samples of each step
    "model", "optim",  # the weights' network; the optimiser and schedule the state carries
    "limit_val", "eval_conf", "eval_every_class",  # the validation that best_map compares
)  # fmt: skip


def _lookup(config: dict, key: str):
    """``config``'s value at the dotted ``key``, or KeyError."""
    for part in key.split("."):
        config = config[part]
    return config


def _first_difference(key: str, now, saved) -> tuple[str, object, object] | None:
    """(dotted key, now, saved) of the first leaf where two config values differ; keys the
    saved config lacks (written by an older vlink) are not compared."""
    if isinstance(now, dict) and isinstance(saved, dict):
        for k in saved:
            if k in now:
                found = _first_difference(f"{key}.{k}", now[k], saved[k])
                if found:
                    return found
        return None
    return None if now == saved else (key, now, saved)


def _typed(value) -> str:
    """``value`` as one would type it in a ``key=value`` override."""
    return value if isinstance(value, str) else json.dumps(value)


def check_resumable(cfg: TrainConfig, saved: dict, where: Path) -> None:
    """Raise :class:`ConfigError` where ``cfg`` differs from the checkpoint's run
    (``saved``: its ``train_config``) in a key of :data:`RESUME_KEYS`: a resumed run
    would see other samples, load weights or an optimiser state into a network or an
    optimiser they do not fit (the optimiser's state also carries its learning rate,
    weight decay and momentum, and the schedule its base rate, so another ``optim.*``
    would be recorded but not used), or compare its validations with a ``best_map`` that
    another validation made. Other keys (``epochs``, ``loss.*``, ``ema_decay``,
    ``workers``, ``threads``, ``device``, ...) may change."""
    now = cfg.model_dump(mode="json")
    n_now, n_saved = len(now["extra_train"]), len(saved.get("extra_train", now["extra_train"]))
    if n_now != n_saved:
        raise ConfigError(
            f"--resume: extra_train has {n_now} split(s) but the run in {str(where)!r} was "
            f"made with {n_saved}: give its extra_train"
        )
    for key in RESUME_KEYS:
        try:
            found = _first_difference(key, _lookup(now, key), _lookup(saved, key))
        except KeyError:  # a checkpoint from before the key
            continue
        if found:
            leaf, mine, theirs = (found[0], *(_typed(v) for v in found[1:]))
            raise ConfigError(
                f"--resume: {leaf}={mine} but the run in {str(where)!r} was made with "
                f"{leaf}={theirs}: give its value (a resumed run goes on with the run's "
                "samples, network, optimiser and validation)"
            )


def split_fingerprint(split: DatasetSplit) -> str:
    """SHA-256 of the split's ``annotations.json``, as hex.

    The file lists every image (its file name, frame index, camera, light and renderer)
    and every label, and ``vlink synth`` writes it byte for byte the same for the same seed
    and config; so a moved or copied dataset keeps its fingerprint, and one made with
    another seed, frame count or config does not. Pixels are not read: a split whose images
    were rewritten under unchanged annotations keeps it.
    """
    return hashlib.sha256(split.annotation_file.read_bytes()).hexdigest()


def data_fingerprint(train: Sequence[DatasetSplit], val: DatasetSplit) -> dict[str, object]:
    """``{"train": [sha256 per training split, in order], "val": sha256}``: what a
    checkpoint records of the data that trained and selected it."""
    return {"train": [split_fingerprint(s) for s in train], "val": split_fingerprint(val)}


def check_same_data(
    now: dict[str, object],
    saved: dict[str, object] | None,
    train: Sequence[DatasetSplit],
    val: DatasetSplit,
    where: Path,
) -> None:
    """Raise :class:`ConfigError` where ``--resume`` was given other training or validation
    data than the run in ``where`` (``saved``: its :func:`data_fingerprint`; None for a
    checkpoint written before fingerprints, which is not checked).

    A resumed run on other frames would go on from weights, an optimiser state and a
    ``best_map`` that belong to the first data, and its ``best.pt`` would be chosen on two
    validation sets: a model that no single dataset made.
    """
    if not saved:
        return
    # the number of training splits is extra_train's, which check_resumable compares
    pairs = [
        (s, "training", a, b) for s, a, b in zip(train, now["train"], saved["train"], strict=True)
    ]
    pairs.append((val, "validation", now["val"], saved["val"]))
    for split, role, mine, theirs in pairs:
        if mine != theirs:
            raise ConfigError(
                f"--resume: the {role} split {str(split.root)!r} is not the one the run in "
                f"{str(where)!r} was made with (its annotations.json differs, sha256 "
                f"{mine[:12]} vs {theirs[:12]}): give the run's --data"
            )


def checkpoint_to_resume(
    cfg: TrainConfig,
    last_path: Path,
    resume: bool,
    fingerprint: dict[str, object],
    train: Sequence[DatasetSplit],
    val: DatasetSplit,
) -> dict[str, Any] | None:
    """The checkpoint a ``--resume`` continues, checked against ``cfg`` and the data
    (:func:`check_resumable`, :func:`check_same_data`); None for a fresh run, which is
    refused where the folder holds a run: ``last_path`` (it would overwrite that run's
    checkpoints and append to its log), or, with last.pt gone, its log (results.csv, written
    after both checkpoints of an epoch), which a fresh run would overwrite with its best.pt
    and nothing can resume. A best.pt alone is a run stopped inside its first epoch, before
    its last.pt: the fresh run redoes it."""
    if not resume:
        out = last_path.parent
        if last_path.is_file():
            raise ConfigError(
                f"{str(out)!r} holds a run ({last_path.name}): give --resume to "
                "continue it, or another --out for a new one"
            )
        if (out / "results.csv").is_file():
            raise ConfigError(
                f"{str(out)!r} holds a run's results.csv (without the last.pt a --resume "
                "needs): give another --out, or move its files away"
            )
        return None
    if not last_path.is_file():
        raise DataError(f"nothing to resume: {str(last_path)!r} does not exist")
    ckpt = load_checkpoint(last_path)
    check_resumable(cfg, ckpt.get("train_config", {}), last_path)
    check_same_data(fingerprint, ckpt.get("data"), train, val, last_path)
    return ckpt


@dataclass(frozen=True)
class Restored:
    """Where a resumed run stands: the next epoch (0-based), the best validation mAP50-95 so
    far, the epochs a time limit fixed (None: the config's), and the seconds spent so far
    and on the last validation."""

    start_epoch: int
    best: float
    fixed_epochs: int | None
    earlier_s: float
    val_s: float


def restore(ckpt: dict[str, Any], model, optimizer, scheduler, ema, scaler) -> Restored:
    """Load the checkpoint's states into the run's objects: weights, optimiser, schedule,
    EMA (where both have one) and float16's loss scale (where the run had one)."""
    model.load_state_dict(ckpt["raw_model"])
    optimizer.load_state_dict(ckpt["optimizer"])
    scheduler.load_state_dict(ckpt["scheduler"])
    if ema is not None and ckpt.get("ema") is not None:
        ema.load_state_dict(ckpt["ema"])
    if ckpt.get("scaler"):
        scaler.load_state_dict(ckpt["scaler"])
    return Restored(
        start_epoch=int(ckpt["epoch"]) + 1,
        best=float(ckpt["best_map"]),
        fixed_epochs=ckpt.get("planned_epochs"),
        earlier_s=float(ckpt.get("train_seconds", 0.0)),
        val_s=float(ckpt.get("val_seconds", 0.0)),
    )


def log_last_epoch(csv_path: Path, ckpt: dict[str, Any]) -> bool:
    """Append the checkpoint's epoch to ``results.csv`` where the run stopped between
    writing ``last.pt`` and its log row (the row is the checkpoint's ``metrics``); True
    where it did (the curves are then to be drawn again)."""
    logged = read_rows(csv_path)
    epoch = int(ckpt["epoch"]) + 1
    if ckpt.get("metrics") and (not logged or int(float(logged[-1]["epoch"])) < epoch):
        append_row(csv_path, ckpt["metrics"])
        return True
    return False
