"""``torchrun --nproc_per_node=2`` (gloo, CPU) trains like one process on the same global batch.

Both runs see the same global batches: DistributedSampler orders the samples in both (one
process = one replica), rank r takes every other sample of each global batch, and
augmentation is off. DDP averages the ranks' gradients of their per-image-normalised losses,
which is the gradient of the one-process loss. What differs is batch norm: each process
normalises with the statistics of its own half batch (2 images instead of 4), which moves
the loss by a few percent; hence the tolerance. Both runs compile their step as the default
config does (``compile: true``: torch.compile of the DistributedDataParallel module), where
torch.compile can run here.

The weights test freezes batch norm instead (eval mode: every image's output is its own),
trains in float32 with SGD, and compares every weight of the two runs after 4 steps; the
two are then one computation up to the order of float32 sums (its docstring derives the
tolerance), and a run without the gradient sync is 50 times past it.
"""

from __future__ import annotations

import csv
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TORCHRUN = Path(sys.executable).with_name("torchrun")
ARGS = [
    "epochs=1",
    "batch_size=4",
    "limit_train=8",
    "limit_val=2",
    "augment.enabled=false",
    "model.input_size=[160,128]",
    "threads=1",
    "ema_decay=0",
]


def _loss(out: Path) -> float:
    """The epoch's loss in results.csv, checked to be the sum of its logged parts (each
    averaged over the ranks as the loss is)."""
    with (out / "results.csv").open() as f:
        row = next(csv.DictReader(f))
    parts = sum(float(row[k]) for k in ("coord", "obj", "noobj", "cls", "prior"))
    assert parts == pytest.approx(float(row["loss"]), rel=1e-6), row
    return float(row["loss"])


@pytest.mark.slow
@pytest.mark.skipif(not TORCHRUN.exists(), reason="torchrun is not installed beside python")
def test_torchrun_two_processes_match_one(tmp_path):
    from vlink.training.toy_data import write_toy_dataset

    data = write_toy_dataset(tmp_path / "toy", {"train": 8, "val": 2}, seed=3)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    common = ["train", "--data", str(data)]
    one = subprocess.run(
        [sys.executable, "-m", "vlink.cli", *common, "--out", str(tmp_path / "one"), *ARGS],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert one.returncode == 0, one.stderr[-2000:]
    two = subprocess.run(
        [
            str(TORCHRUN),
            "--standalone",
            "--nproc_per_node=2",
            "-m",
            "vlink.cli",
            *common,
            "--out",
            str(tmp_path / "two"),
            *ARGS,
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert two.returncode == 0, two.stderr[-2000:]
    import torch

    from vlink.training.step import compile_blocker

    if compile_blocker(torch.device("cpu")) is None:  # compiled, and stayed compiled
        for run in (one, two):
            assert re.search(r"^\s*steps\s+torch\.compile$", run.stdout, re.M), run.stdout[-800:]
    l1, l2 = _loss(tmp_path / "one"), _loss(tmp_path / "two")
    assert (tmp_path / "two" / "best.pt").is_file()
    rel = abs(l2 - l1) / l1
    print(f"\n[torchrun] loss 1 process {l1:.4f}, 2 processes {l2:.4f}, rel {rel:.3%}")
    assert l2 == pytest.approx(l1, rel=0.05), (l1, l2)


#: run by torchrun (2 processes) and by python (1): ``vlink train`` on the toy data with
#: batch norm frozen (eval mode for good: per-image outputs, so the global batch's gradient
#: does not depend on how it is split) and the initial weights saved beside the run
DRIVER = """
import os, sys, types
import torch
from vlink.training import loop
from vlink.training.distributed import shutdown
from vlink.training.toy_data import smoke_config

data, out, *overrides = sys.argv[1:]
real = loop.build_model


def frozen_bn(*args, **kwargs):
    model = real(*args, **kwargs)
    for m in model.modules():
        if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
            m.eval()
            m.train = types.MethodType(lambda self, mode=True: self, m)
    if os.environ.get("RANK", "0") == "0":  # one writer
        torch.save(model.state_dict(), out + ".w0.pt")
    return model


loop.build_model = frozen_bn
cfg = smoke_config(data, out, *overrides)
try:
    loop.train(cfg, progress=False)
finally:
    shutdown(loop.init_distributed("cpu"))
"""
#: four steps of SGD (two epochs of two global batches of 4), no augmentation, no EMA, in
#: float32 (``amp`` would take bfloat16 on a CPU that runs it, 3 significant digits)
SYNC_ARGS = [
    "epochs=2", "batch_size=4", "limit_train=8", "limit_val=1", "augment.enabled=false",
    "model.input_size=[160,128]", "threads=1", "compile=false", "ema_decay=0",
    "optim.name=sgd", "optim.lr=0.02", "time_limit=null", "amp=false",
]  # fmt: skip
#: the bound on a weight's difference, relative to how far it moved in the one-process run
#: (the docstring of the test below derives it)
SYNC_RTOL = 1e-2


@pytest.mark.slow
@pytest.mark.skipif(not TORCHRUN.exists(), reason="torchrun is not installed beside python")
def test_two_processes_with_gradient_sync_end_with_one_process_s_weights(tmp_path):
    """With batch norm frozen, the two ranks' half batches give per-image losses whose
    DDP-averaged gradient is the global batch's: every weight after 4 SGD steps equals the
    one-process run's up to float32 rounding.

    The tolerance: a step moves a weight by lr (g + wd w) plus momentum, linear in the
    gradient; the two runs' gradients differ only in the order of their float32 sums (the
    all-reduce adds two half-batch sums, one process sums the batch at once). A sum of n
    terms in float32 is off by at most about n eps of the sum of their magnitudes; the first
    convolution's weight gradient sums n = 160 x 128 x 4 ~ 8e4 pixel terms, eps = 6e-8, so
    ~5e-3 of the gradient, hence of the distance each weight moved, |w_1 - w_0| per tensor:
    SYNC_RTOL = 1e-2, plus a float32 rounding of the weight itself (the weights' own
    differences feed back into later gradients only at second order over 4 steps).
    Measured: 2.3e-4. Without the sync each rank steps on its own half batch: 0.5."""
    import torch

    from vlink.training.toy_data import write_toy_dataset

    data = write_toy_dataset(tmp_path / "toy", {"train": 8, "val": 2}, seed=3)
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    outs = {"one": tmp_path / "one", "two": tmp_path / "two"}
    launch = {
        "one": [sys.executable, str(driver)],
        "two": [str(TORCHRUN), "--standalone", "--nproc_per_node=2", str(driver)],
    }
    for k in ("one", "two"):
        run = subprocess.run(
            [*launch[k], str(data), str(outs[k]), *SYNC_ARGS],
            cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert run.returncode == 0, run.stderr[-3000:]
    w0 = torch.load(str(outs["one"]) + ".w0.pt", weights_only=True)
    w0_two = torch.load(str(outs["two"]) + ".w0.pt", weights_only=True)
    assert all(torch.equal(w0[k], w0_two[k]) for k in w0)  # the same start
    one = torch.load(outs["one"] / "last.pt", weights_only=True)
    two = torch.load(outs["two"] / "last.pt", weights_only=True)
    assert one["epoch"] == two["epoch"] == 1
    worst = 0.0
    for k, w1 in one["raw_model"].items():
        if not w1.dtype.is_floating_point:
            continue
        moved = float((w1 - w0[k]).abs().max())
        diff = float((two["raw_model"][k] - w1).abs().max())
        bound = SYNC_RTOL * moved + 1e-7 * float(w1.abs().max()) + 1e-12
        assert diff <= bound, (k, diff, moved)
        if moved > 0:
            worst = max(worst, diff / moved)
    print(f"\n[ddp] worst |w_2 - w_1| / |w_1 - w_0| over tensors: {worst:.2e}")
