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
        ("benchmarks/bench_detector.py", "--model", b"not onnx", "is not an ONNX model that"),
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


def test_moving_obstacle_refuses_a_bad_speed_and_a_file_for_its_out(tmp_path):
    """The moving-ball study names a speed out of range (argparse's usage line) and an
    ``--out`` that is a file (vlink run's one line, then the script's), before any episode."""
    r = bench("scripts/moving_obstacle.py", "--out", str(tmp_path / "o"), "--speeds", "0,2")
    assert r.returncode == 2 and "every speed must lie in [0, 1] m/s" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    (tmp_path / "file").write_text("x")
    r = bench("scripts/moving_obstacle.py", "--out", str(tmp_path / "file"), "--speeds", "0")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("moving_obstacle: error: vlink run")


def test_the_runtime_benchmark_runs_the_perception_it_times():
    """``bench_runtime.py`` drives the in-process perception through its public methods: a
    renamed or removed method fails here, not only when someone next times the runtime."""
    run = bench("benchmarks/bench_runtime.py", "--frames", "2", "--no-loop")
    assert run.returncode == 0, run.stderr[-2000:]
    assert "[1] perception per frame" in run.stdout
    for stage in ("render", "detect", "total"):
        assert f"    {stage}" in run.stdout, run.stdout
