"""docs/extending.md, "Add a camera": the example source is a complete module that runs.

It is written to a temporary folder, imported, registered, and driven: frames a "driver"
writes are read back exactly, a followed folder that stays silent stalls, a bad file is
refused naming the field, and behind the detector perception in ``teleop_loop`` the stall
stops the arm with the reason."""

from __future__ import annotations

import time

import numpy as np
import pytest
from test_docs_extending import ROOT, import_file, section_blocks

from vlink.registry import Registry
from vlink.runtime.protocol import BallMsg
from vlink.runtime.sources import FrameError, SourceStalled, make_frame_source

Q0 = (0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0)
BALL = BallMsg("blue_ball", (0.55, -0.1, 0.45), 0.06)


@pytest.fixture(scope="module")
def camera(tmp_path_factory):
    module_src, registration, *_ = section_blocks("Add a camera")
    mod = import_file(tmp_path_factory.mktemp("cam"), "npz_folder", module_src)
    registry = (ROOT / "runtime" / "sources" / "registry.py").read_text(encoding="utf-8")
    assert registration.split("(")[0] in registry and "NpzFolderConfig" in registration
    reg: Registry = Registry("frame source")
    reg.register(mod.NpzFolderConfig, mod.NpzFolderSource.from_config)
    return mod, reg


@pytest.fixture(scope="module")
def rendered():
    src = make_frame_source({"type": "kinect_sim"}, np.random.default_rng(0))
    out = []
    for i in range(3):
        src.show(i / 30, Q0, [BALL])
        out.append(src.read())
    return out


def _drop(folder, frames) -> None:
    for i, f in enumerate(frames):
        np.savez(folder / f"{i:04d}.npz", rgb=f.rgb, depth_m=f.depth_m, K=f.K,
                 T_world_cam=f.T_world_cam, stamp_s=f.stamp_s)  # fmt: skip


def test_the_example_camera_reads_a_driver_folder_and_stalls_when_it_stays_silent(
    camera, rendered, tmp_path
):
    _, reg = camera
    _drop(tmp_path, rendered)
    cfg = reg.parse({"type": "npz_folder", "folder": str(tmp_path), "follow": True,
                     "timeout_s": 0.3})  # fmt: skip
    src = reg.make(cfg, np.random.default_rng(0))
    src.open()
    for want in rendered:
        got = src.read()
        assert got.stamp_s == want.stamp_s
        np.testing.assert_array_equal(got.rgb, want.rgb)
        np.testing.assert_array_equal(got.depth_m, want.depth_m)
    t0 = time.monotonic()
    with pytest.raises(SourceStalled, match=r"no new frame .* within timeout_s=0\.3 s"):
        src.read()
    assert time.monotonic() - t0 >= 0.3
    src = reg.make(reg.parse({"type": "npz_folder", "folder": str(tmp_path)}), None)
    assert [src.read() is None for _ in range(4)] == [False, False, False, True]  # ends
    with pytest.raises(Exception, match="unknown frame source type 'npz'"):
        reg.parse({"type": "npz"})


def test_a_bad_file_is_refused_naming_the_field(camera, rendered, tmp_path):
    _, reg = camera
    f = rendered[0]
    np.savez(tmp_path / "0000.npz", rgb=f.rgb.astype(np.float32), depth_m=f.depth_m, K=f.K,
             T_world_cam=f.T_world_cam, stamp_s=0.0)  # fmt: skip
    src = reg.make(reg.parse({"type": "npz_folder", "folder": str(tmp_path)}), None)
    with pytest.raises(FrameError, match=r"Frame\.rgb must be uint8, got float32"):
        src.read()


def test_behind_the_perception_a_stall_stops_the_arm_and_says_why(camera, rendered, tmp_path):
    """Three frames, then silence: the detector perception sees the ball in them, and at the
    fourth camera tick the stall stops the loop's arm (zero velocity), the reason named."""
    from vlink.controller.kinematics import ArmModel
    from vlink.controller.shared import SharedController
    from vlink.runtime.config import RuntimePerceptionConfig
    from vlink.runtime.detector_perception import DetectorPerception
    from vlink.study.config import TeleopConfig
    from vlink.study.loop import SimClock, teleop_loop
    from vlink.study.registry import OPERATORS
    from vlink.study.robot_kinematic import KinematicRobot
    from vlink.study.scene import R_TOOL_DOWN

    mod, _ = camera
    _drop(tmp_path, rendered)
    src = mod.NpzFolderSource(mod.NpzFolderConfig(folder=str(tmp_path), follow=True,
                                                  timeout_s=0.2))  # fmt: skip
    rc = RuntimePerceptionConfig(detector_kind="color", pipelined=False, latency_s=0.0)
    perception = DetectorPerception(rc, np.random.default_rng(0), source=src)
    cfg = TeleopConfig(plot=False)
    arm = ArmModel(cfg.arm.tool_offset, tool_radius=cfg.arm.tool_radius_m)
    q0 = arm.solve_ik(np.array([0.55, -0.25, 0.45]), R_TOOL_DOWN)
    ctl = SharedController(arm, cfg.controller, cfg.feedback, True)
    ctl.reset(q0, R_TOOL_DOWN)
    robot = KinematicRobot(arm, q0)
    master = OPERATORS.make(
        OPERATORS.parse("direct"), cfg.operator, np.array([0.55, 0.25, 0.45]),
        np.random.default_rng(0),
    )  # fmt: skip
    rate = cfg.arm.control_rate_hz
    rep = teleop_loop(master, robot, perception, ctl, SimClock(), rate, max_ticks=int(rate))
    assert rep.safe_stopped and rep.stop_reason.startswith("SourceStalled: npz_folder: no new")
    assert perception.stats.frames == 3 and not np.any(robot.read().qdot)
    est = perception.ticks.current  # what the three frames gave: the ball
    assert est and np.linalg.norm(est[0].center_world - BALL.center_world) < 0.02
