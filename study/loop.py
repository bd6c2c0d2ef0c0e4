"""One teleoperation loop for batch studies and live sessions: :func:`teleop_loop`.

Each tick k, scheduled at t_k = k / rate_hz on the loop's :class:`Clock`:

1. the operator, if simulated, sees the tool (:meth:`Operator.observe`);
2. the master is read (:meth:`MasterDevice.read`): twist, clutch, buttons;
3. the perception gives its current estimates (:meth:`ObstaclePerception.estimates`);
4. the shared controller steps (eq. 1 or eq. 5, whole-arm protection, eq. 6's force);
5. the force goes to the master, the joint velocity to the robot;
6. ``on_tick`` sees the tick and may end the loop (a goal reached, a time limit).

With :class:`SimClock` the loop runs as fast as the parts allow and every tick is exactly
1 / rate_hz long. With :class:`WallClock` it holds the schedule t_k: a tick that starts
later than t_k + 1 / rate_hz is an *overrun* (counted); the whole periods it missed are
skipped (the loop goes on at the next t_k on the schedule, with the clock's time, so a
stall never turns into a burst of commands); a tick that starts later than
``max_lateness_s`` after t_k stops the arm.

**Safe stop.** A fault anywhere stops the arm before anything else: the robot gets
:meth:`Robot.stop` (zero velocity) and the master a zero force. The faults are a
:class:`DeviceError` from any part (absent, disconnected), a non-finite or out-of-range
master twist, a non-finite controller command, a missed deadline, and the stop button.
The loop then returns a :class:`LoopReport` that names the fault in ``stop_reason``; an
exception that is not a :class:`vlink.errors.VlinkError` (a bug) is re-raised after the
stop.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from vlink.controller.perception import ObstaclePerception, WorldState, has_reported
from vlink.controller.protocols import Clock, DeviceError, MasterDevice, MasterReading, Robot
from vlink.controller.shared import SharedController, StepResult
from vlink.errors import VlinkError

F64 = NDArray[np.float64]

#: the largest master twist the loop passes on: |v| [m/s], |ω| [rad/s]
MAX_LINEAR_MPS = 2.0
MAX_ANGULAR_RADPS = 6.0


class SimClock:
    """Simulation time: :meth:`wait_until` jumps there at once."""

    def __init__(self) -> None:
        self._t = 0.0

    def now(self) -> float:
        return self._t

    def wait_until(self, t: float) -> None:
        self._t = max(self._t, t)


class WallClock:
    """``time.perf_counter`` from the clock's creation; waits sleep, then spin the last
    ``spin_s`` [s] (the OS wakes a sleeper up to a scheduler tick late)."""

    def __init__(self, spin_s: float = 0.0003) -> None:
        self.spin_s = spin_s
        self._t0 = time.perf_counter()

    def now(self) -> float:
        return time.perf_counter() - self._t0

    def wait_until(self, t: float) -> None:
        left = t - self.now()
        if left > self.spin_s:
            time.sleep(left - self.spin_s)
        while self.now() < t:
            pass


@dataclass(frozen=True)
class Tick:
    """What :func:`teleop_loop`'s ``on_tick`` sees after tick ``k``.

    Attributes:
        k: tick index; ``t = k / rate_hz`` [s] is its scheduled time.
        q: (n,) joints the step started from [rad].
        p_tool: (3,) tool position at ``q`` [m, world].
        reading: the master's sample.
        twist: (6,) the twist passed to the controller (zero while the clutch is open).
        result: the controller's step.
        q_next: (n,) joints after the command [rad].
        p_next: (3,) tool position at ``q_next`` [m, world].
    """

    k: int
    t: float
    q: F64
    p_tool: F64
    reading: MasterReading
    twist: F64
    result: StepResult
    q_next: F64
    p_next: F64


@dataclass
class LoopReport:
    """How a :func:`teleop_loop` run ended.

    Attributes:
        ticks: ticks run.
        stop_reason: ``"done"`` (``on_tick`` ended it), ``"max_ticks"``, or the fault that
            stopped the arm (``"device: ..."``, ``"bad twist: ..."``, ``"bad command: ..."``,
            ``"missed deadline: ..."``, ``"stop pressed"``).
        safe_stopped: whether the loop stopped the arm for a fault.
        overruns: ticks that started more than one period late (wall clock).
        skipped: scheduled ticks skipped after an overrun, whole periods that were missed:
            the loop resumes on the schedule instead of running them in a burst.
        lateness_s: each tick's start minus its scheduled time [s] (wall clock only,
            when ``keep_timing``).
    """

    ticks: int = 0
    stop_reason: str = "max_ticks"
    safe_stopped: bool = False
    overruns: int = 0
    skipped: int = 0
    lateness_s: list[float] = field(default_factory=list)


def check_twist(twist: F64) -> str | None:
    """Why a master twist (6,) must not pass (non-finite, out of range), or None."""
    tw = np.asarray(twist, dtype=np.float64)
    if tw.shape != (6,):
        return f"shape {tw.shape}, expected (6,)"
    if not np.all(np.isfinite(tw)):
        return f"non-finite value {tw.tolist()}"
    v, w = float(np.linalg.norm(tw[:3])), float(np.linalg.norm(tw[3:]))
    if v > MAX_LINEAR_MPS or w > MAX_ANGULAR_RADPS:
        return (
            f"|v| = {v:.3g} m/s, |w| = {w:.3g} rad/s beyond {MAX_LINEAR_MPS} m/s, "
            f"{MAX_ANGULAR_RADPS} rad/s"
        )
    return None


def safe_stop(robot: Robot, master: MasterDevice) -> None:
    """Zero joint velocity, then force off; a part that fails to stop is not retried."""
    for act in (robot.stop, lambda: master.apply_force(np.zeros(3))):
        try:
            act()
        except Exception:
            pass


def teleop_loop(
    master: MasterDevice,
    robot: Robot,
    perception: ObstaclePerception,
    controller: SharedController,
    clock: Clock,
    rate_hz: float,
    *,
    world: Callable[[float, F64], WorldState] | None = None,
    on_tick: Callable[[Tick], bool] | None = None,
    max_ticks: int | None = None,
    max_lateness_s: float | None = None,
    keep_timing: bool = False,
) -> LoopReport:
    """Run the shared controller between ``master`` and ``robot`` (see the module docstring).

    Parts not yet connected are connected first (a :class:`DeviceError` there ends the
    loop before any motion, with ``stop_reason`` naming the device).

    Args:
        master: the operator's device (an :class:`Operator` is also shown the tool).
        robot: the arm; its joints are read every tick.
        perception: obstacle estimates; ``estimates(t, world(t, q))``.
        controller: a reset :class:`SharedController` (its ``arm`` gives the tool pose).
        clock: :class:`SimClock` or :class:`WallClock`.
        rate_hz: control rate [Hz] (> 0).
        world: the truth a perception may look at, ``(t, q) -> WorldState`` (a simulated
            world); None gives ``WorldState(t, q, ())``.
        on_tick: called after each tick; returning True ends the loop (``"done"``).
        max_ticks: ticks at most (None: until ``on_tick`` or a fault ends it).
        max_lateness_s: a tick starting later than this after its schedule stops the arm
            (None: never; batch studies on the simulation clock).
        keep_timing: record each tick's lateness in the report.
    """
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise VlinkError(f"teleop_loop: rate_hz must be a positive number, got {rate_hz}")
    dt = 1.0 / rate_hz
    observe = getattr(master, "observe", None)
    arm = controller.arm
    report = LoopReport()
    try:
        for part in (robot, master):
            if not part.connected:
                part.connect()
        q = robot.read().q
        p, _ = arm.tool_pose(q)
        k = 0
        while max_ticks is None or k < max_ticks:
            t = k * dt
            clock.wait_until(t)
            late = clock.now() - t
            if keep_timing:
                report.lateness_s.append(late)
            if late > dt:
                report.overruns += 1
            if max_lateness_s is not None and late > max_lateness_s:
                return _stopped(
                    report, robot, master, f"missed deadline: tick {k} {late * 1e3:.1f} ms late"
                )
            if late > dt:
                # whole periods were missed: they are skipped, not run in a burst (a burst
                # would hand a real arm's driver the missed motion all at once)
                missed = int(late // dt)
                report.skipped += missed
                k += missed
                t = k * dt
                if max_ticks is not None and k >= max_ticks:
                    break
            if observe is not None:
                observe(t, p)
            reading = master.read(t)
            if reading.stop:
                return _stopped(report, robot, master, "stop pressed")
            bad = check_twist(reading.twist)
            if bad is not None:
                return _stopped(report, robot, master, f"bad twist: {bad}")
            twist = reading.twist if reading.clutch else np.zeros(6)
            state = world(t, q) if world is not None else WorldState(t, q, ())
            ests = perception.estimates(t, state)
            res = controller.step(q, twist, t, ests, dt, perceiving=has_reported(perception))
            if not np.all(np.isfinite(res.qdot)):
                return _stopped(report, robot, master, "bad command: non-finite joint velocity")
            master.apply_force(res.force)
            robot.command_velocity(res.qdot, dt)
            q_next = robot.read().q
            p_next, _ = arm.tool_pose(q_next)
            tick = Tick(k, t, q, p, reading, twist, res, q_next, p_next)
            k += 1
            report.ticks += 1
            if on_tick is not None and on_tick(tick):
                report.stop_reason = "done"
                return report
            q, p = q_next, p_next
        return report
    except DeviceError as e:
        return _stopped(report, robot, master, f"device: {e}")
    except VlinkError as e:
        return _stopped(report, robot, master, f"{type(e).__name__}: {e}")
    except BaseException:
        safe_stop(robot, master)
        raise


def _stopped(report: LoopReport, robot: Robot, master: MasterDevice, why: str) -> LoopReport:
    safe_stop(robot, master)
    report.stop_reason, report.safe_stopped = why, True
    return report
