"""Replay equals live: a ``vlink run --record`` recording, perceived again through the
``replay_lerobot`` source (in Python and with ``vlink perceive``), gives the live run's
estimates to 1e-9 m; and a source that ends mid-episode stops the arm, the loop saying why."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vlink.runtime.config import RuntimePerceptionConfig
from vlink.runtime.detector_perception import DetectorPerception
from vlink.runtime.replay import perceive_source
from vlink.runtime.sources import SourceEnded, SourceUnavailable

TOL_M = 1e-9


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """Two short detector episodes (the shipped ONNX model) recorded by ``vlink run
    --record``, and what the live perception made of every recorded frame."""
    from vlink.cli import main

    seen: list[tuple[float, list]] = []
    real = DetectorPerception.analyse_frame

    def spy(self, frame, t_read=0.0):  # the live analysis itself, its output kept
        out = real(self, frame, t_read)
        if self.record_full_noise:  # the recorded episodes, not the study's own
            seen.append((frame.stamp_s, out))
        return out

    tmp = tmp_path_factory.mktemp("replay")
    mp = pytest.MonkeyPatch()
    mp.setattr(DetectorPerception, "analyse_frame", spy)
    try:
        argv = ["run", "--perception", "detector", "--episodes", "2", "--workers", "1",
                "--record", str(tmp / "rec"), "--out", str(tmp / "out"),
                "episode.time_limit_s=0.3", "plot=false"]  # fmt: skip
        assert main(argv) == 0
    finally:
        mp.undo()
    return tmp / "rec", seen


def _compare(live_frames: list, replayed: list[tuple[float, list]]) -> int:
    """Assert frame by frame; the number of obstacle estimates compared."""
    assert len(replayed) == len(live_frames) >= 16
    n = 0
    for (stamp, obs), (r_stamp, r_obs) in zip(live_frames, replayed, strict=True):
        assert r_stamp == stamp
        assert len(r_obs) == len(obs), stamp
        for a, b in zip(obs, r_obs, strict=True):
            assert np.abs(np.subtract(a.center, b.center)).max() <= TOL_M
            assert abs(a.radius - b.radius) <= TOL_M and abs(a.sigma - b.sigma) <= TOL_M
            assert a.track_id == b.track_id and a.last_seen_s == b.last_seen_s
            n += 1
    return n


def test_a_recording_perceived_again_gives_the_live_estimates(live):
    root, seen = live
    rc = RuntimePerceptionConfig(source={"type": "replay_lerobot", "root": str(root)})
    perception = DetectorPerception(rc, np.random.default_rng(123))  # no randomness used
    res = perceive_source(perception)
    perception.close()
    n = _compare(seen, [(f.stamp_s, list(f.obstacles)) for f in res.frames])
    assert n >= 12  # the ball is tracked in most frames
    s = res.summary()
    assert s["episodes"] == 2 and s["scored"] >= 12 and s["error_mm_mean"] < 10.0


def test_vlink_perceive_reads_the_recording_and_writes_the_same_estimates(live, tmp_path):
    from vlink.cli import main

    root, seen = live
    argv = ["perceive", "perception.source.type=replay_lerobot",
            f"perception.source.root={root}", f"out={tmp_path}", "progress=false",
            "score_methods=[sphere,bbox_center]"]  # fmt: skip
    assert main(argv) == 0
    rows = [json.loads(line) for line in (tmp_path / "estimates.jsonl").read_text().splitlines()]

    class Obs:
        def __init__(self, d):
            self.center, self.radius, self.sigma = d["center"], d["radius"], d["sigma"]
            self.track_id, self.last_seen_s = d["track_id"], d["last_seen_s"]

    _compare(seen, [(r["stamp_s"], [Obs(o) for o in r["obstacles"]]) for r in rows])
    assert [r["episode"] for r in rows].count(1) > 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["source"] == "replay_lerobot" and summary["frames"] == len(seen)
    assert summary["episodes"] == 2 and summary["error_mm_mean"] < 10.0  # against the truth
    sphere, centre = summary["methods"]["sphere"], summary["methods"]["bbox_center"]
    assert sphere["frames"] == len(seen) and sphere["boxes"] >= 12 and sphere["failures"] == 0
    assert sphere["error_mm_mean"] < 10.0 < centre["error_mm_mean"]  # the front, not the centre


def test_a_source_that_ends_mid_episode_stops_the_arm_and_says_why(live):
    """Episode 0 of the recording (9 frames, 0.3 s) behind a 2 s teleoperation loop: at the
    first camera tick after its last frame the perception raises SourceEnded, and the loop
    stops the arm (zero velocity) with that as its reason."""
    from vlink.controller.kinematics import ArmModel
    from vlink.controller.shared import SharedController
    from vlink.study.config import TeleopConfig
    from vlink.study.loop import SimClock, teleop_loop
    from vlink.study.registry import OPERATORS
    from vlink.study.robot_kinematic import KinematicRobot
    from vlink.study.scene import R_TOOL_DOWN

    root, _ = live
    cfg = TeleopConfig(plot=False)
    arm = ArmModel(cfg.arm.tool_offset, tool_radius=cfg.arm.tool_radius_m)
    q0 = arm.solve_ik(np.array([0.55, -0.25, 0.45]), R_TOOL_DOWN)
    ctl = SharedController(arm, cfg.controller, cfg.feedback, True)
    ctl.reset(q0, R_TOOL_DOWN)
    robot = KinematicRobot(arm, q0)
    goal = np.array([0.55, 0.25, 0.45])
    master = OPERATORS.make(OPERATORS.parse("direct"), cfg.operator, goal, np.random.default_rng(0))
    rc = RuntimePerceptionConfig(
        source={"type": "replay_lerobot", "root": str(root), "episodes": [0]}, pipelined=False
    )
    perception = DetectorPerception(rc, np.random.default_rng(0))
    rate = cfg.arm.control_rate_hz
    rep = teleop_loop(master, robot, perception, ctl, SimClock(), rate, max_ticks=int(2 * rate))
    assert rep.safe_stopped, rep.stop_reason
    assert rep.stop_reason.startswith("SourceEnded: the frame source"), rep.stop_reason
    assert isinstance(perception.fault, SourceEnded)
    assert perception.stats.frames == 9 and rep.ticks == int(np.ceil(9 / 30 * rate))
    assert not np.any(robot.read().qdot)  # stopped
    with pytest.raises(SourceEnded):  # and it stays failed until reset
        perception.estimates(1.0, None)


def test_a_recording_without_the_replay_keys_is_refused(tmp_path):
    from vlink.study.recorder import EpisodeRecorder

    with EpisodeRecorder(tmp_path / "r", image_hw=(8, 8), max_obstacles=1) as rec:
        rec.add(
            rgb=np.zeros((8, 8, 3), np.uint8),
            depth_m=np.ones((8, 8), np.float32),
            q=np.zeros(7),
            master_twist=np.zeros(6),
            qdot_cmd=np.zeros(7),
            obstacles=np.zeros((1, 6)),
            force=np.zeros(3),
            active=False,
            task="t",
            stamp_s=0.0,
        )  # fmt: skip  (no camera given: written as NaN)
    from vlink.runtime.sources import FrameError, make_frame_source

    src = make_frame_source({"type": "replay_lerobot", "root": str(tmp_path / "r")})
    with pytest.raises(FrameError, match=r"Frame\.K has non-finite entries"):
        src.read()
    with pytest.raises(SourceUnavailable, match="not a recording"):
        make_frame_source({"type": "replay_lerobot", "root": str(tmp_path)}).open()


def test_an_episode_whose_source_ends_is_stopped_and_its_result_says_why(live):
    """The recorded episode 0 (0.3 s of frames) replayed behind its own scene with a 5 s
    limit: the episode ends ``stopped`` when the frames run out, the source's end in its notes."""
    from vlink.controller.kinematics import ArmModel
    from vlink.study.config import TeleopConfig
    from vlink.study.episode import run_episode
    from vlink.study.experiment import episode_rng
    from vlink.study.scene import draw_scene
    from vlink.study.sim import SimWorld

    root, _ = live
    cfg = TeleopConfig(plot=False, perception_kind="detector", episode={"time_limit_s": 5.0})
    arm = ArmModel(cfg.arm.tool_offset, tool_radius=cfg.arm.tool_radius_m)
    world = SimWorld(cfg.arm.tool_offset, cfg.arm.tool_radius_m)
    rc = RuntimePerceptionConfig(
        source={"type": "replay_lerobot", "root": str(root), "episodes": [0]}, pipelined=False
    )
    perception = DetectorPerception(rc, episode_rng(0, 0, 2))
    try:
        scene = draw_scene(cfg, episode_rng(0, 0, 0), 0, arm)
        res = run_episode(cfg, scene, "direct", True, perception, "detector",
                          episode_rng(0, 0, 1), world, arm)  # fmt: skip
    finally:
        world.close()
    assert res.outcome == "stopped", res
    assert any("SourceEnded: the frame source" in n for n in res.notes), res.notes
    assert not res.success and res.perception_frames == 9  # stopped when the frames ran out
