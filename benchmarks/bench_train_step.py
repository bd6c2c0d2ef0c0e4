"""One training step of the default detector: float32 vs bfloat16 autocast.

A step is what ``vlink train`` does per batch (``vlink.training.loop.optimise_step``):
forward (under autocast where the variant says), region loss, backward, gradient clip, AdamW
step. The batch is BATCH random images at
the config's input size with three random boxes each (the loss then does its full work);
timings are per batch, median over STEPS after two warm-up steps. With --data, the data
side of a step (augmentation of cached images, letterbox to the input) is timed too.

    .venv/bin/python benchmarks/bench_train_step.py
    .venv/bin/python benchmarks/bench_train_step.py --data /tmp/balls4k --steps 20
    .venv/bin/python benchmarks/bench_train_step.py --input-size 416,352

bfloat16 is fast only where oneDNN runs it natively (AMX or AVX512-BF16); elsewhere that
variant is skipped, as ``vlink train`` then trains in float32.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from vlink.config import load_config
from vlink.detector import build_model
from vlink.training.config import TrainConfig
from vlink.training.loop import cpu_runs_bfloat16, make_optimizer, optimise_step
from vlink.training.loss import RegionLoss


def random_batch(cfg: TrainConfig, batch: int, num_classes: int, rng: np.random.Generator):
    w, h = cfg.model.input_size
    x = torch.from_numpy(rng.random((batch, 3, h, w), dtype=np.float32))
    targets = []
    for _ in range(batch):
        c = rng.uniform([20, 20], [w - 20, h - 20], (3, 2))
        s = rng.uniform(12, 40, (3, 1))
        cls = rng.integers(0, num_classes, (3, 1))
        t = np.hstack([cls, c - s / 2, c + s / 2, np.zeros((3, 1))])
        targets.append(torch.from_numpy(t).float())
    return x, targets


def step_times(cfg: TrainConfig, dtype, batch, steps: int) -> np.ndarray:
    anchors = torch.tensor([[22, 7], [14, 14], [19, 19], [27, 27], [36, 37]], dtype=torch.float32)
    torch.manual_seed(0)
    model = build_model(cfg.model, 4, anchors[: cfg.model.num_anchors]).train()
    opt = make_optimizer(model, cfg)
    loss_fn = RegionLoss(cfg.loss, model.coder)
    scaler = torch.amp.GradScaler("cuda", enabled=False)  # as vlink train on a CPU
    x, targets = batch
    out = []
    for k in range(steps + 2):
        t = time.perf_counter()
        optimise_step(model, loss_fn, opt, scaler, dtype, cfg.optim.grad_clip, x, targets, 10**6)
        if k >= 2:
            out.append(time.perf_counter() - t)
    return np.asarray(out) * 1e3


def data_times(cfg: TrainConfig, data: Path, batch: int, steps: int) -> np.ndarray:
    from vlink.data.dataset import DatasetSplit
    from vlink.training.data import BallDataset, to_network

    ds = BallDataset(DatasetSplit(data / "train"), cfg.augment, 0, True, batch * steps)
    for i in range(len(ds)):
        ds.image(i)  # decode once, as the first epoch's cache does
    out = []
    for s in range(steps):
        t = time.perf_counter()
        items = [ds[i] for i in range(s * batch, (s + 1) * batch)]
        to_network([a for a, _ in items], [b for _, b in items], cfg.model.input_size)
        out.append(time.perf_counter() - t)
    return np.asarray(out) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", type=Path, default=Path("configs/train/yolov2_tiny.yaml"))
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--data", type=Path, default=None, help="dataset root (times the data side)")
    ap.add_argument("--input-size", default=None, help="W,H instead of the config's input size")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    overrides = [f"model.input_size=[{args.input_size}]"] if args.input_size else []
    cfg = load_config(TrainConfig, args.config, overrides)
    bf16 = torch.bfloat16 if cpu_runs_bfloat16() else None
    batch = random_batch(cfg, cfg.batch_size, 4, np.random.default_rng(0))
    w, h = cfg.model.input_size
    threads = torch.get_num_threads()
    print(f"batch {cfg.batch_size} at {w}x{h}, {threads} threads, torch {torch.__version__}")
    rows = {}
    for dtype in (None, bf16) if bf16 is not None else (None,):
        name = "bfloat16 autocast" if dtype else "float32"
        t = step_times(cfg, dtype, batch, args.steps)
        rows[name] = float(np.median(t))
        print(f"{name:18s} median {np.median(t):7.1f} ms  p90 {np.percentile(t, 90):7.1f} ms")
    if "bfloat16 autocast" in rows:
        print(f"bfloat16 over float32: {rows['float32'] / rows['bfloat16 autocast']:.2f}x")
    if args.data is not None:
        t = data_times(cfg, args.data, cfg.batch_size, args.steps)
        print(f"data (augment + letterbox) median {np.median(t):.1f} ms per batch")


if __name__ == "__main__":
    main()
