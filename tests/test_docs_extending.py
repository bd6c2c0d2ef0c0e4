"""docs/extending.md: every example is code that runs.

Each section's first ```python block is a complete module; it is written to a temporary
folder, imported, and exercised as its section says.
"""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "extending.md"


def section_blocks(title: str) -> list[str]:
    """The ```python blocks of the ``## title`` section, in order."""
    text = DOC.read_text(encoding="utf-8")
    m = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert m, f"docs/extending.md has no section {title!r}"
    return re.findall(r"```python\n(.*?)```", m.group(1), re.S)


def import_file(tmp_path: Path, name: str, source: str):
    path = tmp_path / f"{name}.py"
    path.write_text(source, encoding="utf-8")
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    finally:
        del sys.modules[name]
    return module


def test_add_a_localisation_method(tmp_path):
    from vlink.errors import InputError
    from vlink.geometry import intrinsics
    from vlink.localizer import localize, make_options
    from vlink.localizer.analytic import add_noise, render_depth, sphere_box
    from vlink.localizer.method import problems

    module_src, registration, *_ = section_blocks("Add a localisation method")
    mod = import_file(tmp_path, "known_radius", module_src)
    method = mod.KNOWN_RADIUS
    assert problems(method) == []
    # the registration line is the shape of the registry's one list
    registry = (ROOT / "localizer" / "registry.py").read_text(encoding="utf-8")
    assert registration.split("(")[0] in registry and "KNOWN_RADIUS" in registration

    K = intrinsics(365.0, 365.0, 255.5, 211.5)
    c, r = np.array([0.1, -0.05, 1.4]), 0.04
    rng = np.random.default_rng(0)
    depth = add_noise(
        render_depth(K, (424, 512), [(c, r)], (np.array([0, 0, 1.0]), 2.0)), rng, 0.001, 0.0
    )
    box = sphere_box(K, (424, 512), c, r)
    est = localize(depth, box, K, method, radius=r)
    assert est is not None and est.method == "known_radius"
    assert np.linalg.norm(est.center - c) < 0.01
    opts = make_options(method, {"radius": r})
    assert np.array_equal(localize(depth, box, K, method, options=opts).center, est.center)
    with pytest.raises(
        InputError, match=r"known_radius option radius=0: expected a finite number > 0"
    ):
        make_options(method, {"radius": 0})


def _drive(robot, master, n_ticks, twist=None):
    """Run teleop_loop for ``n_ticks`` on the simulation clock, free space, from the paper's
    start; returns (report, tool displacement (3,) [m])."""
    from vlink.controller.kinematics import ArmModel
    from vlink.controller.shared import SharedController
    from vlink.study.config import TeleopConfig
    from vlink.study.loop import SimClock, teleop_loop
    from vlink.study.perception import OraclePerception
    from vlink.study.scene import R_TOOL_DOWN

    cfg = TeleopConfig(plot=False)
    arm = robot.arm
    assert isinstance(arm, ArmModel)
    q0 = robot.read().q
    ctl = SharedController(arm, cfg.controller, cfg.feedback, True)
    ctl.reset(q0, R_TOOL_DOWN)
    perc = OraclePerception(0.0, 0.0, 30.0, np.random.default_rng(0))
    rep = teleop_loop(master, robot, perc, ctl, SimClock(), 500.0, max_ticks=n_ticks)
    return rep, arm.tool_pose(robot.read().q)[0] - arm.tool_pose(q0)[0]


class _ConstantMaster:
    def __init__(self, v) -> None:
        self.v = np.asarray(v, dtype=np.float64)

    def connect(self) -> None: ...

    def close(self) -> None: ...

    @property
    def connected(self) -> bool:
        return True

    def read(self, t):
        from vlink.controller.protocols import MasterReading

        return MasterReading(np.concatenate([self.v, np.zeros(3)]))

    def apply_force(self, force) -> None: ...


def test_add_a_robot(tmp_path):
    from vlink.controller.kinematics import ArmModel
    from vlink.controller.protocols import Robot
    from vlink.errors import ConfigError
    from vlink.registry import Registry
    from vlink.study.registry import ROBOTS
    from vlink.study.robot_kinematic import KinematicRobot, KinematicRobotConfig
    from vlink.study.scene import R_TOOL_DOWN

    module_src, registration = section_blocks("Add a robot")[:2]
    mod = import_file(tmp_path, "robot_lagged", module_src)
    # the registration line, run against a registry shaped like study/registry.py's ROBOTS
    robots = Registry("robot")
    robots.register(KinematicRobotConfig, KinematicRobot.from_config)
    exec(registration, {"ROBOTS": robots, **vars(mod)})
    assert (
        robots.names() == ["kinematic_iiwa", "lagged_iiwa"]
        and ROBOTS.names()[0] == "kinematic_iiwa"
    )
    with pytest.raises(
        ConfigError, match="unknown robot type 'lagged'; registered: kinematic_iiwa, lagged_iiwa"
    ):
        robots.parse({"type": "lagged"})

    arm = ArmModel()
    q0 = arm.solve_ik(np.array([0.55, -0.25, 0.45]), R_TOOL_DOWN)
    tau, v, T = 0.05, 0.05, 0.5
    robot = robots.make(robots.parse({"type": "lagged_iiwa", "tau_s": tau}), arm, q0)
    assert isinstance(robot, Robot)
    rep, dp = _drive(robot, _ConstantMaster([v, 0, 0]), round(T * 500))
    assert rep.ticks == 250 and not rep.safe_stopped
    # a first-order lag behind a constant command: x(T) = v (T - τ (1 - e^{-T/τ}))
    expected = v * (T - tau * (1 - np.exp(-T / tau)))
    np.testing.assert_allclose(dp, [expected, 0, 0], atol=1.5e-3)
    assert abs(dp[0] - v * T) > 0.5 * v * tau  # it lags the kinematic arm by about v·τ


def test_add_a_master_device(tmp_path):
    from vlink.controller.kinematics import ArmModel
    from vlink.controller.protocols import DeviceError, MasterDevice
    from vlink.registry import Registry
    from vlink.study.robot_kinematic import KinematicRobot
    from vlink.study.scene import R_TOOL_DOWN
    from vlink.teleop.devices import DEVICES

    module_src, registration = section_blocks("Add a master device")[:2]
    mod = import_file(tmp_path, "replay", module_src)
    # the registration line, run against a registry holding teleop/devices' entries
    devices = Registry("master device")
    for name in DEVICES.names():
        devices.register(DEVICES.config_class(name), DEVICES.make)
    exec(registration, {"DEVICES": devices, **vars(mod)})
    assert devices.names()[-1] == "replay" and "replay" not in DEVICES.names()

    csv = tmp_path / "trial.csv"
    csv.write_text("t,vx,vy,vz\n0.0,0.04,0,0\n0.2,0,0.04,0\n0.4,0,0,0\n", encoding="utf-8")
    cfg_cls = devices.config_class("replay")
    master = devices.make(cfg_cls(path=str(csv)), None, 0.002)
    assert isinstance(master, MasterDevice) and not master.connected
    arm = ArmModel()
    robot = KinematicRobot(arm, arm.solve_ik(np.array([0.55, -0.25, 0.45]), R_TOOL_DOWN))
    rep, dp = _drive(robot, master, 1000)
    # 0.2 s at 4 cm/s along x, then 0.2 s along y; after the file's end the arm is stopped
    assert (
        rep.safe_stopped
        and rep.stop_reason.startswith("device: replay: ")
        and "ended" in rep.stop_reason
    )
    assert rep.ticks == 201
    np.testing.assert_allclose(dp, [0.008, 0.008, 0.0], atol=1e-3)
    np.testing.assert_array_equal(master.forces[-1], np.zeros(3))
    bad = devices.make(cfg_cls(path=str(tmp_path / "missing.csv")), None, 0.002)
    with pytest.raises(DeviceError, match=r"replay: cannot read .*missing\.csv"):
        bad.connect()
