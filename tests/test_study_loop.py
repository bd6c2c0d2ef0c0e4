"""teleop_loop: one loop for the simulation and the wall clock, and its safe stop.

Every fault stops the arm first: the robot's last command is zero velocity and the master's
last force is zero, and the report names the fault. Faults are injected at the parts'
boundary (a master that raises, a perception that stalls), never inside the loop.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from vlink.controller.kinematics import ArmModel
from vlink.controller.perception import ObstacleEstimate, WorldState
from vlink.controller.protocols import (
    DeviceDisconnected,
    DeviceError,
    MasterDevice,
    MasterReading,
    Robot,
)
from vlink.controller.shared import SharedController
from vlink.errors import ConfigError
from vlink.study.config import TeleopConfig
from vlink.study.episode import run_episode
from vlink.study.loop import SimClock, WallClock, check_twist, teleop_loop
from vlink.study.perception import OraclePerception
from vlink.study.registry import OPERATORS, PERCEPTIONS, ROBOTS
from vlink.study.robot_kinematic import KinematicRobot
from vlink.study.scene import R_TOOL_DOWN, sample_scene
from vlink.study.sim import SimWorld

CFG = TeleopConfig(plot=False)
RATE = CFG.arm.control_rate_hz


@pytest.fixture(scope="module")
def arm() -> ArmModel:
    return ArmModel(CFG.arm.tool_offset, tool_radius=CFG.arm.tool_radius_m)


class ScriptedMaster:
    """A master at the vendor boundary: replays twists, then faults as told."""

    def __init__(self, twist=(0.05, 0.0, 0.0, 0, 0, 0), fault_at: int | None = None,
                 fault: str = "unplug", fail_connect: bool = False) -> None:  # fmt: skip
        self.twist = np.asarray(twist, dtype=np.float64)
        self.fault_at, self.fault, self.fail_connect = fault_at, fault, fail_connect
        self.forces: list[np.ndarray] = []
        self.reads = 0
        self._open = False

    def connect(self) -> None:
        if self.fail_connect:
            raise DeviceError("scripted master: no device on /dev/hidraw9")
        self._open = True

    def close(self) -> None:
        self._open = False

    @property
    def connected(self) -> bool:
        return self._open

    def read(self, t: float) -> MasterReading:
        self.reads += 1
        if self.fault_at is not None and self.reads > self.fault_at:
            if self.fault == "unplug":
                self._open = False
                raise DeviceDisconnected("scripted master: unplugged")
            if self.fault == "nan":
                return MasterReading(np.full(6, np.nan))
            if self.fault == "huge":
                return MasterReading(np.array([1e6, 0, 0, 0, 0, 0.0]))
            if self.fault == "stop":
                return MasterReading(np.zeros(6), stop=True)
        return MasterReading(self.twist.copy())

    def apply_force(self, force) -> None:
        self.forces.append(np.asarray(force, dtype=np.float64).copy())


class RecordingRobot(KinematicRobot):
    """The kinematic iiwa, remembering its commands and stops."""

    def __init__(self, arm, q0) -> None:
        super().__init__(arm, q0)
        self.commands: list[np.ndarray] = []
        self.stops = 0

    def command_velocity(self, qdot, dt) -> None:
        self.commands.append(np.asarray(qdot).copy())
        super().command_velocity(qdot, dt)

    def stop(self) -> None:
        self.stops += 1
        super().stop()


class StallingPerception:
    """An oracle that stalls (sleeps) or raises at a given call, as a dead camera would."""

    def __init__(self, at: int, stall_s: float = 0.0, error: Exception | None = None) -> None:
        self.at, self.stall_s, self.error, self.calls = at, stall_s, error, 0

    def reset(self) -> None:
        self.calls = 0

    def estimates(self, t: float, world: WorldState) -> list[ObstacleEstimate]:
        self.calls += 1
        if self.calls == self.at:
            if self.error is not None:
                raise self.error
            time.sleep(self.stall_s)
        return []


def _parts(arm, avoidance=True):
    q0 = arm.solve_ik(np.array([0.55, -0.25, 0.45]), R_TOOL_DOWN)
    ctl = SharedController(arm, CFG.controller, CFG.feedback, avoidance)
    ctl.reset(q0, R_TOOL_DOWN)
    return q0, ctl, RecordingRobot(arm, q0)


def _oracle():
    return OraclePerception(0.0, 0.0, 30.0, np.random.default_rng(0))


def test_protocols_hold_for_the_shipped_parts(arm) -> None:
    _, _, robot = _parts(arm)
    assert isinstance(robot, Robot)
    assert isinstance(ScriptedMaster(), MasterDevice)
    op = OPERATORS.make(
        OPERATORS.parse("direct"), CFG.operator, np.zeros(3), np.random.default_rng(0)
    )
    assert isinstance(op, MasterDevice) and callable(op.observe)


def test_sim_clock_loop_moves_the_tool_by_the_commanded_twist(arm) -> None:
    q0, ctl, robot = _parts(arm)
    master = ScriptedMaster()
    ticks = []
    rep = teleop_loop(master, robot, _oracle(), ctl, SimClock(), RATE,
                      on_tick=lambda k: ticks.append(k) or False, max_ticks=250)  # fmt: skip
    assert rep.ticks == 250 and rep.stop_reason == "max_ticks" and not rep.safe_stopped
    p0, _ = arm.tool_pose(q0)
    p1, _ = arm.tool_pose(robot.read().q)
    # 0.5 s at 5 cm/s along x (free space: eq. (1) tracks the twist)
    np.testing.assert_allclose(p1 - p0, [0.025, 0.0, 0.0], atol=2e-3)
    assert [k.k for k in ticks] == list(range(250))
    np.testing.assert_allclose([k.t for k in ticks], np.arange(250) / RATE, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ticks[10].q_next, ticks[11].q)


@pytest.mark.parametrize(
    ("fault", "why"),
    [("unplug", "device: scripted master: unplugged"), ("nan", "bad twist: non-finite"),
     ("huge", "bad twist: |v| = 1e+06"), ("stop", "stop pressed")],
)  # fmt: skip
def test_a_master_fault_stops_the_arm_first(arm, fault, why) -> None:
    _, ctl, robot = _parts(arm)
    master = ScriptedMaster(fault_at=40, fault=fault)
    rep = teleop_loop(master, robot, _oracle(), ctl, SimClock(), RATE, max_ticks=1000)
    assert rep.safe_stopped and rep.stop_reason.startswith(why), rep.stop_reason
    assert rep.ticks == 40 and len(robot.commands) == 40
    assert robot.stops == 1 and not np.any(robot.read().qdot)
    np.testing.assert_array_equal(master.forces[-1], np.zeros(3))


def test_a_master_that_fails_to_connect_never_moves_the_arm(arm) -> None:
    _, ctl, robot = _parts(arm)
    rep = teleop_loop(ScriptedMaster(fail_connect=True), robot, _oracle(), ctl, SimClock(), RATE,
                      max_ticks=10)  # fmt: skip
    assert rep.safe_stopped and rep.ticks == 0 and robot.commands == []
    assert rep.stop_reason == "device: scripted master: no device on /dev/hidraw9"


def test_a_perception_source_that_fails_stops_the_arm(arm) -> None:
    _, ctl, robot = _parts(arm)
    perc = StallingPerception(at=25, error=DeviceError("kinect: frame source ended at frame 24"))
    rep = teleop_loop(ScriptedMaster(), robot, perc, ctl, SimClock(), RATE, max_ticks=100)
    assert rep.safe_stopped and rep.ticks == 24 and robot.stops == 1
    assert "frame source ended" in rep.stop_reason


def test_a_bug_in_a_part_stops_the_arm_and_keeps_its_traceback(arm) -> None:
    _, ctl, robot = _parts(arm)
    master = ScriptedMaster()
    with pytest.raises(ZeroDivisionError):
        teleop_loop(master, robot, StallingPerception(at=5, error=ZeroDivisionError()), ctl,
                    SimClock(), RATE, max_ticks=100)  # fmt: skip
    assert robot.stops == 1 and np.array_equal(master.forces[-1], np.zeros(3))


def test_wall_clock_missed_deadline_stops_the_arm(arm) -> None:
    _, ctl, robot = _parts(arm)
    perc = StallingPerception(at=30, stall_s=0.4)
    rep = teleop_loop(ScriptedMaster(), robot, perc, ctl, WallClock(), RATE, max_ticks=2000,
                      max_lateness_s=0.25, keep_timing=True)  # fmt: skip
    # the 30th tick run stalls in the perception; the next one starts 400 ms late
    assert rep.safe_stopped and rep.stop_reason.startswith("missed deadline: tick ")
    assert rep.ticks == 30 and rep.overruns >= 1 and len(rep.lateness_s) == 31
    assert rep.lateness_s[-1] > 0.25
    assert robot.stops == 1


def test_wall_clock_holds_the_schedule(arm) -> None:
    """Ticks start at or after their scheduled time and the loop ends on schedule (the
    period figures themselves are benchmarks/bench_teleop_loop.py's)."""
    _, ctl, robot = _parts(arm)
    clock = WallClock()
    rep = teleop_loop(ScriptedMaster(), robot, _oracle(), ctl, clock, RATE, max_ticks=100,
                      keep_timing=True)  # fmt: skip
    assert rep.ticks + rep.skipped == 100 and not rep.safe_stopped
    assert min(rep.lateness_s) >= 0.0
    assert clock.now() >= 99 / RATE


def test_check_twist_names_what_is_wrong() -> None:
    assert check_twist(np.zeros(6)) is None
    assert "shape (3,)" in check_twist(np.zeros(3))
    assert "non-finite" in check_twist(np.array([0, 0, np.inf, 0, 0, 0.0]))
    assert "rad/s" in check_twist(np.array([0, 0, 0, 100.0, 0, 0]))


def test_an_episode_whose_master_unplugs_ends_stopped_and_says_why(arm) -> None:
    scene = sample_scene(CFG.scene, np.random.default_rng(3))
    with SimWorld(CFG.arm.tool_offset, CFG.arm.tool_radius_m) as world:
        master = ScriptedMaster(fault_at=200)
        master.observe = lambda t, p: None
        res = run_episode(CFG, scene, "direct", True, _oracle(), "oracle",
                          np.random.default_rng(0), world, arm, master=master)  # fmt: skip
    assert res.outcome == "stopped" and not res.success
    assert res.notes[-1] == "the arm was stopped: device: scripted master: unplugged"
    assert res.completion_time_s is None


def test_registries_refuse_an_unknown_type_in_one_line() -> None:
    for reg, name in ((ROBOTS, "robot"), (OPERATORS, "operator"), (PERCEPTIONS, "perception")):
        with pytest.raises(ConfigError, match=f"unknown {name} type 'nope'; registered: "):
            reg.parse({"type": "nope"})
    with pytest.raises(ValueError, match="unknown operator 'lazy'; registered: direct, careful"):
        TeleopConfig(operators=("lazy",))


class SlowPerception:
    """A perception that takes ``cost_s`` per answer (a camera frame and a detector)."""

    def __init__(self, cost_s: float, fail_at: int | None = None) -> None:
        self.cost_s, self.fail_at, self.calls, self.delivered = cost_s, fail_at, 0, False

    def reset(self) -> None:
        self.calls, self.delivered = 0, False

    def estimates(self, t: float, world: WorldState) -> list[ObstacleEstimate]:
        self.calls += 1
        if self.fail_at is not None and self.calls >= self.fail_at:
            raise RuntimeError("camera unplugged")
        time.sleep(self.cost_s)
        self.delivered = True
        return [ObstacleEstimate(np.array([0.6, 0.3, 0.9]), 0.05, t)]


def test_a_slow_perception_in_its_thread_keeps_the_wall_clock_schedule(arm) -> None:
    from vlink.study.perception_thread import BackgroundPerception

    _, ctl, robot = _parts(arm)
    inner = SlowPerception(0.02)  # 20 ms a frame: ten control periods
    perc = BackgroundPerception(inner)
    seen = []
    clock = WallClock()
    rep = teleop_loop(ScriptedMaster(), robot, perc, ctl, clock, RATE, max_ticks=200,
                      on_tick=lambda k: seen.append(perc.delivered) or False)  # fmt: skip
    perc.close()
    assert not rep.safe_stopped and rep.ticks + rep.skipped == 200, rep.stop_reason
    # answered at its own rate, not the loop's: inline, 200 answers would take 4 s
    assert 3 <= inner.calls < 100 and seen[-1]
    assert clock.now() < 200 * 0.02


@pytest.mark.parametrize(
    ("inner", "why"),
    [(SlowPerception(0.001, fail_at=3), "perception failed: RuntimeError: camera unplugged"),
     (SlowPerception(2.0), "perception stalled: no answer for more than 0.1 s")],
)  # fmt: skip
def test_a_perception_thread_that_fails_or_stalls_stops_the_arm(arm, inner, why) -> None:
    from vlink.study.perception_thread import BackgroundPerception

    _, ctl, robot = _parts(arm)
    perc = BackgroundPerception(inner, stall_s=0.1)
    rep = teleop_loop(ScriptedMaster(), robot, perc, ctl, WallClock(), RATE, max_ticks=1000)
    assert rep.safe_stopped and rep.stop_reason == f"device: {why}" and robot.stops == 1
    perc.close()


class StallingMaster(ScriptedMaster):
    """A master whose driver blocks for ``stall_s`` once, at read ``at``."""

    def __init__(self, at: int, stall_s: float) -> None:
        super().__init__()
        self.at, self.stall_s = at, stall_s

    def read(self, t: float) -> MasterReading:
        if self.reads + 1 == self.at:
            time.sleep(self.stall_s)
        return super().read(t)


def test_a_stall_is_skipped_on_the_wall_clock_not_run_as_a_burst(arm) -> None:
    """After a 0.2 s stall the loop goes on at the schedule's next tick: the missed ticks are
    skipped (counted), so the arm is not handed 0.2 s of motion in a few milliseconds."""
    _, ctl, robot = _parts(arm)
    ticks = []
    rep = teleop_loop(StallingMaster(at=50, stall_s=0.2), robot, _oracle(), ctl, WallClock(),
                      RATE, max_ticks=400, max_lateness_s=0.5,
                      on_tick=lambda k: ticks.append(k) or False)  # fmt: skip
    assert not rep.safe_stopped and rep.overruns >= 1 and rep.skipped >= 95
    assert rep.ticks + rep.skipped == 400 == ticks[-1].k + 1
    gaps = np.diff([k.t for k in ticks])
    assert gaps.max() >= 0.19 and np.sum(gaps > 0.1) == 1  # one jump, over the stall
    # the motion commanded per tick stays that of one period at the operator's speed
    steps = [np.linalg.norm(k.p_next - k.p_tool) for k in ticks]
    assert max(steps) < 0.05 / RATE * 1.5


def test_the_simulation_clock_never_skips(arm) -> None:
    _, ctl, robot = _parts(arm)
    rep = teleop_loop(StallingMaster(at=20, stall_s=0.05), robot, _oracle(), ctl, SimClock(),
                      RATE, max_ticks=100)  # fmt: skip
    assert rep.ticks == 100 and rep.skipped == 0 and rep.overruns == 0
