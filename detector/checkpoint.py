"""The checkpoint format (written by training, read by export and the torch detector).

A checkpoint is a dict of tensors, plain containers, strings and numbers only, so it loads
with ``torch.load(path, weights_only=True)``:

    format        "vlink-yolov2-checkpoint/1"
    model_config  dict (ModelConfig)         post_config   dict (PostConfig)
    class_names   list[str]                  anchors       tensor (A, 2), input pixels
    model         state_dict (the weights to deploy: the EMA weights when EMA is on)
    raw_model     state_dict (the optimised weights, for resuming)
    optimizer, scheduler, ema, scaler (state dicts or None; an older checkpoint also holds
                  an unused ``rng``, the unseeded global torch state, ignored)
    epoch         int (last finished)        best_map      float
    train_config  dict                       metrics       dict
    train_scenes  dict (vlink.data.scenes: {str(seed): [[start, stop], ...]} of the frames
                  trained on; absent in checkpoints written before it)
    planned_epochs  int or None (epochs fixed by time_limit's plan or early stop)
    train_seconds   float (wall time so far, across resumes)   val_seconds  float (the last)
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from vlink.data.scenes import SceneRecord, check_record
from vlink.detector.model import ModelConfig, PostConfig, YoloV2, build_model
from vlink.errors import InputError, ModelError
from vlink.io import atomic_write, not_a_file

FORMAT = "vlink-yolov2-checkpoint/1"


def save_checkpoint(path: str | os.PathLike[str], ckpt: dict[str, Any]) -> None:
    """Atomically write ``ckpt`` (its ``format`` key is set here)."""
    ckpt = {"format": FORMAT, **ckpt}
    with atomic_write(path) as f:
        torch.save(ckpt, f)


def load_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a checkpoint with ``weights_only=True``; ModelError when missing or not one."""
    p = Path(path)
    if not p.is_file():
        raise ModelError(f"checkpoint {str(p)!r} {not_a_file(p)}")
    try:
        ckpt = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many types for a corrupt file
        raise ModelError(
            f"{str(p)!r} cannot be read as a checkpoint (a .pt file of vlink train; an exported "
            f"model ends in .onnx): {type(e).__name__}"
        ) from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise ModelError(f"{str(p)!r} is not a vlink checkpoint (expected format {FORMAT})")
    return ckpt


def checkpoint_scenes(ckpt: dict[str, Any]) -> SceneRecord | None:
    """The checkpoint's ``train_scenes`` record (None where it has none); ModelError if bad."""
    if "train_scenes" not in ckpt:
        return None
    try:
        return check_record(ckpt["train_scenes"])
    except ValueError as e:
        raise ModelError(f"checkpoint is inconsistent: train_scenes: {e}") from None


def model_from_checkpoint(
    ckpt: dict[str, Any], key: str = "model"
) -> tuple[YoloV2, ModelConfig, PostConfig, list[str]]:
    """Rebuild the network of a loaded checkpoint (eval mode) and its configs."""
    try:
        mcfg = ModelConfig.model_validate(ckpt["model_config"])
        pcfg = PostConfig.model_validate(ckpt.get("post_config", {}))
        names = ckpt["class_names"]
        if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
            raise InputError(f"class_names must be a list of strings, got {names!r}")
        model = build_model(mcfg, len(names), ckpt["anchors"])
        model.load_state_dict(ckpt[key])
    except (KeyError, ValueError, TypeError, RuntimeError) as e:
        raise ModelError(f"checkpoint is inconsistent: {e}") from None
    return model.eval(), mcfg, pcfg, names
