"""``vlink demo`` on Ray (2 CPUs): each Ray worker renders its own Kinect frames and runs its
own onnxruntime session, and the demo's files are the local pool's, byte for byte.

Small: 2 scenes, 0.5 s episodes (15 frames each), no plots.
"""

from __future__ import annotations

import pytest

from vlink.cli import main as cli

pytest.importorskip("ray")

ARGS = ["episodes=2", "episode.time_limit_s=0.5", "plot=false", "seed=3"]
FILES = ("summary.json", "report.md", "detector/summary.json", "oracle/summary.json")


@pytest.mark.slow
def test_the_detector_demo_on_ray_gives_the_local_pools_bytes(tmp_path) -> None:
    local, on_ray = tmp_path / "local", tmp_path / "ray"
    assert cli(["demo", "--out", str(local), "workers=1", *ARGS]) == 0
    assert cli(["demo", "--out", str(on_ray), "workers=2", *ARGS, "--backend", "ray"]) == 0
    for f in FILES:
        assert (local / f).read_bytes() == (on_ray / f).read_bytes(), f
