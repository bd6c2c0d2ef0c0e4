"""The benchmark and experiment scripts answer a user's wrong path with one line and status
2, before any timing starts, as ``vlink`` does (``vlink.errors.run_script``): never a
traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def bench(script: str, *args: str) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, str(ROOT / script), *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT)


@pytest.mark.parametrize(
    ("script", "flag", "make", "says"),
    [
        ("benchmarks/bench_detector.py", "--data", None, "val' is not a dataset split"),
        ("benchmarks/bench_detector.py", "--model", b"not onnx", "cannot be loaded"),
        ("benchmarks/bench_localizer.py", "--data", None, "is not a dataset split"),
        ("benchmarks/bench_train_step.py", "--data", None, "train' is not a dataset split"),
        ("benchmarks/bench_train_step.py", "--config", None, "not found"),
        ("scripts/input_sizes.py", "--data", None, "is not a dataset split"),
        ("scripts/flip_tta.py", "--data", None, "is not a dataset split"),
        ("scripts/nms_sweep.py", "--data", None, "is not a dataset split"),
    ],
)
def test_wrong_path_is_one_line(tmp_path, script, flag, make, says):
    path = tmp_path / ("model.onnx" if flag == "--model" else "missing.yaml")
    if make is not None:
        path.write_bytes(make)
    elif flag == "--data":
        path = tmp_path / "not-a-dataset"
        path.mkdir()
    r = bench(script, flag, str(path))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    name = Path(script).stem
    assert lines[0].startswith(f"{name}: error: ") and says in lines[0], lines[0]
    assert str(path) in lines[0] and r.stdout == ""  # named, and failed before any timing
