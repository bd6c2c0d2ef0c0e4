"""The simulated iiwa behind the :class:`~vlink.controller.protocols.Robot` seam, and the
wall clock behind :class:`~vlink.controller.protocols.Clock`.

:class:`KinematicArm` integrates ``q ← clip(q + q̇ dt, q_min, q_max)`` (the study's arm:
kinematic, no dynamics); a real arm's driver implements the same five methods and the
live session drives it unchanged. :class:`WallClock` counts seconds from its start on
``time.monotonic`` and sleeps to deadlines.
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vlink.controller.kinematics import ArmModel
from vlink.controller.protocols import DeviceError, RobotState

F64 = NDArray[np.float64]


class KinematicArm:
    """The simulated arm (module docstring); ``q0`` (7,) [rad] its joints at connect."""

    def __init__(self, arm: ArmModel, q0: ArrayLike) -> None:
        self.arm = arm
        self.q = np.asarray(q0, dtype=np.float64).copy()
        self.qdot = np.zeros_like(self.q)
        self._open = False

    def connect(self) -> None:
        self._open = True

    def close(self) -> None:
        self.stop()
        self._open = False

    @property
    def connected(self) -> bool:
        return self._open

    def read(self) -> RobotState:
        return RobotState(self.q.copy(), self.qdot.copy())

    def command_velocity(self, qdot: F64, dt: float) -> None:
        """Move with ``qdot`` (7,) [rad/s] for ``dt`` [s]; a non-finite command is refused
        (the arm stops, and a DeviceError says so)."""
        v = np.asarray(qdot, dtype=np.float64)
        if v.shape != self.q.shape or not np.all(np.isfinite(v)):
            self.stop()
            raise DeviceError(f"robot: joint command {v.tolist()} is not 7 finite velocities")
        self.qdot = v.copy()
        self.q = np.clip(self.q + v * dt, self.arm.q_min, self.arm.q_max)

    def stop(self) -> None:
        self.qdot = np.zeros_like(self.q)

    def place(self, q: ArrayLike) -> None:
        """Put the simulated arm at ``q`` (a new trial's start; a real arm is driven there)."""
        self.q = np.asarray(q, dtype=np.float64).copy()
        self.stop()


class WallClock:
    """Seconds since construction on the monotonic clock; ``wait_until`` sleeps."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def wait_until(self, t: float) -> None:
        left = t - self.now()
        if left > 0:
            time.sleep(left)
