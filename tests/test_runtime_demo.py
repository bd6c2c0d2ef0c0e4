"""`vlink demo` end to end on one scene: the shipped ONNX detector in the loop beside the oracle.

What `make demo` runs, cut to one episode per condition (~35 s here): the files it writes,
and that the detector's and the oracle's episodes are the same scenes, so their pairs
compare perceptions and nothing else.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_demo_runs_the_detector_beside_the_oracle_on_the_same_scenes(tmp_path) -> None:
    out = tmp_path / "demo"
    res = subprocess.run(
        [sys.executable, "-m", "vlink.cli", "demo", "episodes=1", "plot=false",
         "--out", str(out)],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    for f in ("report.md", "summary.json", "detector/summary.json", "oracle/summary.json"):
        assert (out / f).is_file(), f
    summary = json.loads((out / "summary.json").read_text())
    det, ora = summary["detector_conditions"], summary["oracle_conditions"]
    assert [(r["operator"], r["avoidance"]) for r in det] == [("direct", True), ("careful", True)]
    assert {(r["operator"], r["avoidance"]) for r in ora} == {
        (o, a) for o in ("direct", "careful") for a in (True, False)
    }
    for r in det:  # the detector saw the ball: frames at 30 Hz, a localised obstacle
        assert r["episodes"] == 1 and r["collisions"] == 0
        assert r["perception_frames_per_episode"] > 30
        assert r["perception_error_mean_mm"] is not None and r["perception_error_mean_mm"] < 20
    assert {(c["with"].split("/")[0], c["perception"]) for c in summary["relative_change"]} == {
        (o, p) for o in ("direct", "careful") for p in ("detector", "oracle")
    }

    def scenes(name: str) -> dict:
        eps = json.loads((out / name / "summary.json").read_text())["episodes"]
        return {
            (e["operator"], e["index"]): (e["start_xyz"], e["goal_xyz"], e["obstacle_center_m"])
            for e in eps
            if e["avoidance"]
        }

    d, o = scenes("detector"), scenes("oracle")
    assert d.keys() == o.keys() == {("direct", 0), ("careful", 0)}
    assert d == o  # the same start, goal and ball in both perceptions
    table = (out / "report.md").read_text()
    assert "detector (ONNX)" in table and "not consulted" in table
