"""One optimisation step of ``vlink train`` and what it runs on: the device, the
mixed-precision dtype, torch.compile (and its eager fallback at the first step), the
optimiser and its warm-up + cosine learning-rate factor.

``training/loop.py`` strings these into epochs; ``benchmarks/bench_train_step.py`` times
:func:`optimise_step` as the loop calls it.
"""

from __future__ import annotations

import logging
import math
import shutil
from collections.abc import Callable

import numpy as np
import torch

from vlink.errors import ConfigError
from vlink.training.config import TrainConfig
from vlink.training.distributed import DistInfo
from vlink.training.loss import RegionLoss


def select_device(cfg: TrainConfig, dinfo: DistInfo) -> torch.device:
    if cfg.device == "cuda" or (cfg.device == "auto" and torch.cuda.is_available()):
        if not torch.cuda.is_available():
            raise ConfigError("device=cuda but no CUDA device is available")
        return torch.device("cuda", dinfo.local_rank)
    return torch.device("cpu")


def autocast_dtype(cfg: TrainConfig, device: torch.device) -> torch.dtype | None:
    """The mixed-precision dtype of the forward pass, or None for float32.

    ``amp``: float16 on CUDA (with a gradient scaler); bfloat16 on a CPU whose oneDNN runs
    it natively (AMX or AVX512-BF16; benchmarks/bench_train_step.py times both), with no
    scaler (bfloat16 has float32's exponent range). Elsewhere float32. Weights, optimiser
    state, loss and validation stay float32 either way. The choice is made per run, so a
    run resumed on another machine continues in that machine's precision.
    """
    if not cfg.amp:
        return None
    if device.type == "cuda":
        return torch.float16
    return torch.bfloat16 if cpu_runs_bfloat16() else None


def compile_blocker(device: torch.device) -> str | None:
    """Why torch.compile cannot run here, or None where it may.

    Checks only that inductor's toolchain is present: a C++ compiler for the CPU (``g++``,
    or what torch's inductor config names) and Triton for CUDA. A broken toolchain (no
    Python headers, say) shows at the first compiled step, which ``train`` redoes eagerly.
    """
    if device.type == "cuda":
        import importlib.util

        return None if importlib.util.find_spec("triton") else "triton is not installed"
    try:
        from torch._inductor import config as inductor_config
        from torch._inductor.cpp_builder import get_cpp_compiler
    except ImportError:
        return None if shutil.which("g++") else "no C++ compiler (g++) on PATH"
    try:
        get_cpp_compiler()
    except Exception as e:
        names = [c for c in np.atleast_1d(inductor_config.cpp.cxx).tolist() if c]
        return f"no C++ compiler found (looked for {', '.join(names)}: {type(e).__name__})"
    return None


class _DropNoCudaNote(logging.Filter):
    """Inductor's C++ build logs that it found no CUDA runtime: true, and of no use here."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "No CUDA runtime is found" not in record.getMessage()


def compile_net(
    net: torch.nn.Module, cfg: TrainConfig, device: torch.device
) -> tuple[torch.nn.Module, str]:
    """``net`` under torch.compile where ``cfg.compile`` asks and it can run, else ``net``.

    Returns (module to step with, note for the log). The network's forward and backward
    are compiled (the loss, gradient clip and optimiser step stay eager): that fuses the
    memory-bound batch-norm / leaky-ReLU / max-pool chain at full resolution that
    dominates the tiny model's step on a CPU (benchmarks/bench_train_step.py). Shapes are
    static: each new input shape (a multi-scale size, a smaller last batch) compiles once
    more, up to torch._dynamo's cache limit (8), past which that shape runs eagerly.
    Parameters stay shared with ``net``, so checkpoints, the EMA and validation see the
    plain module.
    """
    if not cfg.compile:
        return net, "eager"
    why = compile_blocker(device)
    if why is not None:
        return net, f"eager ({why}, so compile=true is skipped)"
    log = logging.getLogger("torch.utils.cpp_extension")
    if not any(isinstance(f, _DropNoCudaNote) for f in log.filters):
        log.addFilter(_DropNoCudaNote())
    return torch.compile(net, dynamic=False), "torch.compile"


def first_step(
    net: torch.nn.Module,
    eager_net: torch.nn.Module,
    distributed: bool,
    step_args: tuple,
    step: Callable[..., tuple[torch.Tensor, dict[str, float]]] | None = None,
) -> tuple[torch.nn.Module, torch.Tensor, dict[str, float], str | None]:
    """The run's first ``step`` (default :func:`optimise_step`) through the compiled ``net``;
    if it fails, redo it eagerly through ``eager_net``.

    Returns (module for the following steps, loss, parts, why compiling failed or None).
    A compiler or backend failure raises before the optimiser steps, so the eager redo is
    the whole step (where the forward ran compiled and the backward's compile failed,
    batch-norm statistics have seen this batch twice); a fault of the data or the model
    fails again eagerly and is raised as it is. Under DDP the failure is raised: one rank
    redoing a step alone would leave the ranks' collectives out of step.
    """
    step = step or optimise_step
    try:
        return net, *step(net, *step_args), None
    except Exception as e:
        if distributed:
            raise
        cause = getattr(e, "inner_exception", None) or e  # what the backend raised
        msg = str(cause).strip().splitlines()
        why = f"{type(cause).__name__}: {msg[0][:160]}" if msg else type(cause).__name__
    return eager_net, *step(eager_net, *step_args), why


def cpu_runs_bfloat16() -> bool:
    """Whether oneDNN has native bfloat16 here (torch's private probes; False if they go)."""
    probes = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
    return any(getattr(torch.cpu, name, lambda: False)() for name in probes)


def optimise_step(
    net: torch.nn.Module,
    loss_fn: RegionLoss,
    optimizer: torch.optim.Optimizer,
    scaler: torch.amp.GradScaler,
    amp_dtype: torch.dtype | None,
    grad_clip: float,
    x: torch.Tensor,
    targets: list[torch.Tensor],
    seen: int,
) -> tuple[torch.Tensor, dict[str, float]]:
    """One batch: forward under autocast (``amp_dtype``), region loss in float32, backward,
    gradient clip, optimiser step. Returns the loss and its parts (``RegionLoss``)."""
    device_type = x.device.type
    with torch.autocast(device_type, dtype=amp_dtype, enabled=amp_dtype is not None):
        raw = net(x)
    loss, parts = loss_fn(raw.float(), targets, seen)
    optimizer.zero_grad(set_to_none=True)
    scaler.scale(loss).backward()
    scaler.unscale_(optimizer)
    torch.nn.utils.clip_grad_norm_(net.parameters(), grad_clip)
    scaler.step(optimizer)
    scaler.update()
    return loss, parts


def lr_factor(it: int, warmup_iters: int, total_iters: int, final: float) -> float:
    """Linear warm-up over ``warmup_iters``, then cosine from 1 to ``final``."""
    if it < warmup_iters:
        return (it + 1) / warmup_iters
    t = (it - warmup_iters) / max(1, total_iters - warmup_iters)
    return final + (1 - final) * 0.5 * (1 + math.cos(math.pi * min(t, 1.0)))


def make_optimizer(model: torch.nn.Module, cfg: TrainConfig) -> torch.optim.Optimizer:
    decay, no_decay = [], []
    for p in model.parameters():
        (decay if p.ndim > 1 else no_decay).append(p)
    groups = [
        {"params": decay, "weight_decay": cfg.optim.weight_decay},
        {"params": no_decay, "weight_decay": 0.0},
    ]
    o = cfg.optim
    if o.name == "sgd":
        return torch.optim.SGD(groups, lr=o.lr, momentum=o.momentum, nesterov=True)
    return torch.optim.AdamW(groups, lr=o.lr, betas=(o.momentum, 0.999))
