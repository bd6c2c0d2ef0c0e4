"""``torchrun --nproc_per_node=2`` (gloo, CPU) trains like one process on the same global batch.

Both runs see the same global batches: DistributedSampler orders the samples in both (one
process = one replica), rank r takes every other sample of each global batch, and
augmentation is off. DDP averages the ranks' gradients of their per-image-normalised losses,
which is the gradient of the one-process loss. What differs is batch norm: each process
normalises with the statistics of its own half batch (2 images instead of 4), which moves
the loss by a few percent; hence the tolerance. Both runs compile their step as the default
config does (``compile: true``: torch.compile of the DistributedDataParallel module), where
torch.compile can run here.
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
