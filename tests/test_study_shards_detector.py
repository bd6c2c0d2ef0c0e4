"""``vlink demo`` (the shipped ONNX detector in the loop, beside the oracle) cut into 3 shards
and merged: the same bytes as the demo run in one piece, in both studies and the comparison.

Small on purpose: 3 scenes, 0.5 s episodes (15 Kinect frames each), no plots.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vlink.cli import main as cli

ARGS = ["episodes=3", "workers=1", "episode.time_limit_s=0.5", "plot=false", "seed=2"]
FILES = ("summary.json", "report.md", "detector/summary.json", "detector/report.md",
         "oracle/summary.json", "oracle/report.md")  # fmt: skip


@pytest.mark.slow
def test_three_detector_shards_merged_equal_the_unsharded_demo(tmp_path: Path) -> None:
    whole = tmp_path / "whole"
    assert cli(["demo", "--out", str(whole), *ARGS]) == 0
    det = json.loads((whole / "detector" / "summary.json").read_text())
    assert det["perception"] == "detector"
    assert all(e["perception_frames"] >= 14 for e in det["episodes"])  # the detector ran
    parts = [tmp_path / f"part{i}" for i in range(3)]
    for i, p in enumerate(parts):
        assert cli(["demo", "--out", str(p), "--shard", f"{i}/3", *ARGS]) == 0
        assert not (p / "summary.json").exists() and (p / "timing.json").is_file()
    merged = tmp_path / "merged"
    assert cli(["merge", str(merged), *map(str, parts)]) == 0
    for f in FILES:
        assert (whole / f).read_bytes() == (merged / f).read_bytes(), f
    timing = json.loads((merged / "timing.json").read_text())
    assert len(timing["shards"]) == 3 and timing["wall_s"]["detector"] > 0
    # a demo's shards and a run's are not one study
    run = tmp_path / "run"
    assert cli(["run", "--out", str(run), "--shard", "2/3", "--episodes", "3", "workers=1",
                "episode.time_limit_s=0.2", "plot=false"]) == 0  # fmt: skip
    assert cli(["merge", str(tmp_path / "m"), str(parts[0]), str(parts[1]), str(run)]) == 2
