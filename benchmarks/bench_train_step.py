"""One training step of the default detector: float32 in NCHW and in channels-last memory,
bfloat16 autocast, and compiled.

A step is what ``vlink train`` does per batch (``vlink.training.step.optimise_step``):
forward (under autocast where the variant says; through torch.compile in the compiled
variant, as ``compile: true``), region loss, backward, gradient clip, AdamW step. The
variants not named NCHW keep the network and the batch in channels-last (NHWC) memory, as
``channels_last: true`` does. The batch is BATCH random images at the config's input size
with three random boxes each (the loss then does its full work); timings are per batch,
median over STEPS (rounded up to a multiple of 4) taken in 4 turns with the other variants
after two warm-up steps. With --data, the data side of a step (augmentation of cached
images, letterbox to the input) is timed too.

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
from _args import positive_int

from vlink.config import load_config
from vlink.data.dataset import DatasetSplit
from vlink.detector import build_model
from vlink.errors import run_script
from vlink.jobs import default_path
from vlink.training.config import TrainConfig
from vlink.training.loss import RegionLoss
from vlink.training.step import compile_net, cpu_runs_bfloat16, make_optimizer, optimise_step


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


class Variant:
    """One way of running the step: a model of its own, float32 or bfloat16, NCHW or
    channels-last, eager or compiled."""

    def __init__(self, name: str, cfg: TrainConfig, dtype, compiled: bool, nhwc: bool = True):
        anchors = torch.tensor([[22, 7], [14, 14], [19, 19], [27, 27], [36, 37]]).float()
        torch.manual_seed(0)
        self.name, self.dtype = name, dtype
        self.fmt = torch.channels_last if nhwc else torch.contiguous_format
        self.model = build_model(cfg.model, 4, anchors[: cfg.model.num_anchors]).train()
        self.model.to(memory_format=self.fmt)
        self.net = self.model
        if compiled:  # as vlink train does with compile: true
            on = cfg.model_copy(update={"compile": True})
            self.net, mode = compile_net(self.model, on, torch.device("cpu"))
            if self.net is self.model:
                raise SystemExit(f"cannot time the compiled step: {mode}; use --no-compile")
        self.opt = make_optimizer(self.model, cfg)
        self.loss_fn = RegionLoss(cfg.loss, self.model.coder)
        self.scaler = torch.amp.GradScaler("cuda", enabled=False)  # as vlink train on a CPU
        self.clip = cfg.optim.grad_clip
        self.times: list[float] = []

    def step(self, batch) -> float:
        x, targets = batch
        t = time.perf_counter()
        x = x.contiguous(memory_format=self.fmt)  # as vlink train converts each batch
        optimise_step(
            self.net, self.loss_fn, self.opt, self.scaler, self.dtype, self.clip, x, targets, 10**6
        )
        return (time.perf_counter() - t) * 1e3


def interleaved_times(variants: list[Variant], batch, steps: int, rounds: int = 4) -> None:
    """Steps of each variant in turns (``rounds`` turns of ``steps / rounds`` each), so a
    drift of the machine's speed moves every variant alike; two warm-up steps (the compile)
    are not timed."""
    for v in variants:
        t = sum(v.step(batch) for _ in range(2))
        if v.net is not v.model:
            print(f"{v.name}: compiled in the first steps, {t / 1e3:.0f} s")
    per = -(-steps // rounds)  # steps rounded up to a multiple of the rounds
    for _ in range(rounds):
        for v in variants:
            v.times += [v.step(batch) for _ in range(per)]


def data_times(cfg: TrainConfig, train: DatasetSplit, batch: int, steps: int) -> np.ndarray:
    from vlink.training.data import BallDataset, to_network

    ds = BallDataset(train, cfg.augment, 0, True, batch * steps)
    for i in range(len(ds)):
        ds.image(i)  # decode once, as the first epoch's cache does
    out = []
    for s in range(steps):
        t = time.perf_counter()
        items = [ds[i % len(ds)] for i in range(s * batch, (s + 1) * batch)]  # a small split cycles
        to_network([a for a, _ in items], [b for _, b in items], cfg.model.input_size)
        out.append(time.perf_counter() - t)
    return np.asarray(out) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", type=Path, default=default_path("configs/train/yolov2_tiny.yaml"))
    ap.add_argument("--steps", type=positive_int, default=12)
    ap.add_argument("--threads", type=positive_int, default=None)
    ap.add_argument("--data", type=Path, default=None, help="dataset root (times the data side)")
    ap.add_argument("--input-size", default=None, help="W,H instead of the config's input size")
    ap.add_argument("--no-compile", action="store_true", help="skip the torch.compile variant")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    overrides = [f"model.input_size=[{args.input_size}]"] if args.input_size else []
    cfg = load_config(TrainConfig, args.config, overrides)
    train = None  # a --data that is not a dataset fails now, not after the timings
    if args.data is not None:
        train = DatasetSplit(args.data / "train").require_images("training split")
    bf16 = torch.bfloat16 if cpu_runs_bfloat16() else None
    batch = random_batch(cfg, cfg.batch_size, 4, np.random.default_rng(0))
    w, h = cfg.model.input_size
    threads = torch.get_num_threads()
    print(f"batch {cfg.batch_size} at {w}x{h}, {threads} threads, torch {torch.__version__}")
    low = "bfloat16 autocast" if bf16 is not None else "float32"
    variants = [
        Variant("float32 NCHW", cfg, None, False, nhwc=False),
        Variant("float32", cfg, None, False),
    ]
    if bf16 is not None:
        variants.append(Variant(low, cfg, bf16, False))
    if not args.no_compile:
        variants.append(Variant(f"{low} NCHW + compile", cfg, bf16, True, nhwc=False))
        variants.append(Variant(f"{low} + compile", cfg, bf16, True))
    interleaved_times(variants, batch, args.steps)
    med = {v.name: float(np.median(v.times)) for v in variants}
    for v in variants:
        t = np.asarray(v.times)
        print(f"{v.name:28s} median {np.median(t):7.1f} ms  p90 {np.percentile(t, 90):7.1f} ms")
    print(f"channels-last over NCHW (float32): {med['float32 NCHW'] / med['float32']:.2f}x")
    if bf16 is not None:
        print(f"bfloat16 over float32: {med['float32'] / med[low]:.2f}x")
    if not args.no_compile:
        c = med[low + " + compile"]
        print(f"compiled over eager ({low}): {med[low] / c:.2f}x")
        print(f"channels-last over NCHW (compiled): {med[low + ' NCHW + compile'] / c:.2f}x")
    if train is not None:
        t = data_times(cfg, train, cfg.batch_size, args.steps)
        print(f"data (augment + letterbox) median {np.median(t):.1f} ms per batch")


if __name__ == "__main__":
    run_script(main)
