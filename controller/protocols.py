"""The seams the shared controller is hosted through: a master device, a robot, a clock.

The control law (:class:`vlink.controller.shared.SharedController`) is a pure step; what
feeds it and what it drives are parts behind these protocols, so the same loop
(:func:`vlink.study.loop.teleop_loop`) runs a batch study on the simulation clock and a
person at a real device on the wall clock. Obstacles come in through
:class:`vlink.controller.perception.ObstaclePerception`.

Units and frames (docs/design.md): twists are world-frame ``(6,)`` arrays, linear part
[m/s] first, angular [rad/s] second; forces are world-frame ``(3,)`` [N]; joint vectors
are ``(n,)`` [rad], [rad/s]; times are seconds on the loop's clock.

A part that fails raises :class:`DeviceError` (or one of its subclasses); the loop stops
the arm (zero velocity, force off) before anything else.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vlink.errors import VlinkError

F64 = NDArray[np.float64]


class DeviceError(VlinkError):
    """A master device, robot or camera failed: absent, disconnected, or sending garbage.
    The message names the device and what happened."""


class DeviceDisconnected(DeviceError):
    """A device that was connected went away mid-session (unplugged, tab closed)."""


@dataclass(frozen=True)
class MasterReading:
    """One sample of a master device.

    Attributes:
        twist: (6,) commanded tool twist, world frame: linear [m/s], angular [rad/s].
        clutch: True while motion passes to the robot (a device with no clutch holds True).
        start: True on the sample where the operator pressed start (an edge, not a level).
        stop: True on the sample where the operator pressed stop.
    """

    twist: F64
    clutch: bool = True
    start: bool = False
    stop: bool = False

    @staticmethod
    def still() -> MasterReading:
        """Zero twist, clutch released: what a faulted device reads as."""
        return MasterReading(np.zeros(6), clutch=False)


@runtime_checkable
class MasterDevice(Protocol):
    """A master: twist and buttons out, a force in (the paper's Omega.7, or a keyboard)."""

    def connect(self) -> None:
        """Open the device; raises :class:`DeviceError` naming it when it is absent."""

    def close(self) -> None:
        """Release the device (force off first). Safe to call twice."""

    @property
    def connected(self) -> bool:
        """Whether the device is open and answering."""

    def read(self, t: float) -> MasterReading:
        """The sample current at loop time ``t`` [s]; raises :class:`DeviceDisconnected`
        when the device went away."""

    def apply_force(self, force: F64) -> None:
        """Render ``force`` (3,) [N] on the handle (eq. 6); a device without actuators
        shows it as a cue or ignores it."""


@runtime_checkable
class Operator(MasterDevice, Protocol):
    """A simulated person at a master: sees the tool (the paper's camera screens, Fig. 8)
    and moves the handle accordingly."""

    def observe(self, t: float, p_tool: ArrayLike) -> None:
        """See the tool at ``p_tool`` (3,) [m, world] at time ``t`` [s]."""


@dataclass(frozen=True)
class RobotState:
    """The arm's measured joints: ``q`` (n,) [rad] and ``qdot`` (n,) [rad/s]."""

    q: F64
    qdot: F64 = field(default_factory=lambda: np.zeros(0))


@runtime_checkable
class Robot(Protocol):
    """The slave arm: read the joints, command joint velocities at the control rate."""

    def connect(self) -> None:
        """Open the arm's interface; raises :class:`DeviceError` when it is absent."""

    def close(self) -> None:
        """Stop the arm and release it. Safe to call twice."""

    @property
    def connected(self) -> bool:
        """Whether the arm answers."""

    def read(self) -> RobotState:
        """The joints now."""

    def command_velocity(self, qdot: F64, dt: float) -> None:
        """Move with ``qdot`` (n,) [rad/s] for the next control period ``dt`` [s]."""

    def stop(self) -> None:
        """Zero joint velocity now (the safe stop)."""


@runtime_checkable
class Clock(Protocol):
    """The loop's time: simulated (as fast as possible) or the wall's."""

    def now(self) -> float:
        """Seconds since the clock's start."""

    def wait_until(self, t: float) -> None:
        """Return once ``now() >= t`` (the simulation clock jumps there)."""
