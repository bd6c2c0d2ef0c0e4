"""``--viewer rerun[:FILE.rrd]``: episodes and Kinect frames to rerun, read back with rerun's
own API (``rerun.dataframe``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from vlink.errors import ConfigError
from vlink.runtime.viewer import RerunView, ViewerSpec, parse_viewer

TOOL = "/episodes/direct_with_avoidance/0/tool:Points3D:positions"


def _read(path: Path, index: str, contents: str):
    import rerun.dataframe as rdf

    return rdf.load_recording(str(path)).view(index=index, contents=contents).select().read_all()


def test_the_flag_takes_rerun_or_an_rrd_file_and_nothing_else(tmp_path):
    assert parse_viewer(None) is None
    assert parse_viewer("rerun") == ViewerSpec(None)
    assert parse_viewer(f"rerun:{tmp_path / 'a.rrd'}") == ViewerSpec(tmp_path / "a.rrd")
    for bad in ("viser", "rerun:", f"rerun:{tmp_path / 'a.png'}", f"rerun:{tmp_path}/"):
        with pytest.raises(ConfigError, match="--viewer"):
            parse_viewer(bad)


def test_an_episode_and_a_frame_read_back_from_the_rrd(tmp_path):
    path = tmp_path / "v.rrd"
    view = RerunView(ViewerSpec(path), "vlink test")
    traj = [[0.0, 0.5, 0.0, 0.3, 0.0], [0.1, 0.52, 0.01, 0.3, 1.0], [0.2, 0.54, 0.03, 0.3, 1.0]]
    view.episode(SimpleNamespace(
        trajectory=traj, operator="direct", avoidance=True, index=0, start_xyz=[0.5, 0, 0.3],
        goal_xyz=[0.7, 0.2, 0.3],
        obstacles=[{"center": [0.6, 0.1, 0.3], "radius": 0.05, "velocity": [0.0, 0.1, 0.0]}],
    ))  # fmt: skip
    est = SimpleNamespace(center_world=(0.6, 0.1, 0.3), radius=0.05)
    view.frame(0.5, np.zeros((4, 6, 3), np.uint8), np.ones((4, 6), np.float32), [est])
    view.close()
    t = _read(path, "episode_time", "/episodes/**")
    tool = np.array([row[0] for row in t.column(TOOL).to_pylist()])
    np.testing.assert_allclose(tool, np.array(traj)[:, 1:4], atol=1e-6)
    active = t.column("/episodes/direct_with_avoidance/0/active:Scalars:scalars").to_pylist()
    assert [a[0] for a in active] == [0.0, 1.0, 1.0]
    balls = t.column("/episodes/direct_with_avoidance/0/obstacles:Points3D:positions").to_pylist()
    np.testing.assert_allclose(balls[-1][0], [0.6, 0.12, 0.3], atol=1e-6)  # moved 0.2 s
    f = _read(path, "frame_time", "/world/**")
    np.testing.assert_allclose(f.column("/world/estimates:Points3D:positions")[0].as_py()[0],
                               est.center_world, atol=1e-6)  # fmt: skip


def test_vlink_run_writes_its_episodes_to_an_rrd(tmp_path):
    rrd = tmp_path / "run.rrd"
    args = ["run", "--out", str(tmp_path / "r"), "--episodes", "1", "--operator", "direct",
            "--workers", "1", "--viewer", f"rerun:{rrd}", "plot=false"]  # fmt: skip
    r = subprocess.run([sys.executable, "-m", "vlink.cli", *args], capture_output=True,
                       text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    assert "rerun recording" in r.stdout
    tool = _read(rrd, "episode_time", "/episodes/**").column(TOOL).to_pylist()
    assert len(tool) > 10  # the recorded trajectory, not one point


def test_a_bad_viewer_is_refused_before_the_study(tmp_path, capsys):
    from vlink.cli import main

    assert main(["run", "--out", str(tmp_path / "r"), "--viewer", "rerun:x.png"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--viewer" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "r").exists()


def test_vlink_perceive_streams_each_served_frame_and_its_estimates(tmp_path):
    """The serving loop with stand-ins for the socket and the renderer: every analysed
    frame reaches the view with its estimates."""
    from vlink.runtime.perceive_job import PerceiveConfig, serve
    from vlink.runtime.protocol import ObstacleMsg, SceneMsg

    est = ObstacleMsg((0.6, 0.1, 0.3), 0.05, 0.004, "blue_ball", 0.9)
    scenes = [SceneMsg(seq=k, episode=0, stamp_s=k / 30, q=(0.0,) * 7, balls=())
              for k in range(3)]  # fmt: skip

    class Server:
        def next_scene(self, timeout):
            return scenes.pop(0) if scenes else None

        def publish(self, msg):
            pass

    class Perception:
        stats = SimpleNamespace(frames=0)

        def reset(self):
            pass

        def read_frame(self, stamp, q, balls):
            from vlink.runtime.sources import Frame

            K = np.array([[5.0, 0, 2.5], [0, 5.0, 1.5], [0, 0, 1]])
            rgb, depth = np.full((4, 6, 3), 7, np.uint8), np.full((4, 6), 1.5, np.float32)
            return Frame(stamp, rgb, depth, K, np.eye(4)), 0.0

        def analyse_frame(self, frame, t_read):
            return [est]

    cfg = PerceiveConfig.model_validate({"max_frames": 3, "perception": {"pipelined": False}})
    path = tmp_path / "p.rrd"
    view = RerunView(ViewerSpec(path), "vlink perceive")
    counts = serve(cfg, Server(), Perception(), np.random.default_rng(0), view=view)
    view.close()
    assert counts["frames"] == 3
    t = _read(path, "frame_time", "/**")
    centres = [row[0] for row in t.column("/world/estimates:Points3D:positions").to_pylist()]
    np.testing.assert_allclose(centres, [est.center_world] * 3, atol=1e-6)
    assert t.num_rows == 3 and "/kinect/depth:DepthImage:buffer" in t.column_names
