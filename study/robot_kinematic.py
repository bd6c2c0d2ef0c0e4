"""The kinematic iiwa: a :class:`vlink.controller.protocols.Robot` that is exactly its command.

Each control period the joints move by the commanded velocity, clipped to the joint range:
q_{k+1} = clip(q_k + q̇_k Δt, q_min, q_max) (shapes (7,), [rad], [rad/s], [s]). The arm has
no dynamics and no tracking error, as in the paper's simulated comparison; collisions are
judged on pybullet's model of the same arm (:class:`vlink.study.sim.SimWorld`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vlink.config import Config
from vlink.controller.protocols import DeviceError, RobotState

if TYPE_CHECKING:
    from vlink.controller.kinematics import ArmModel

F64 = NDArray[np.float64]


class KinematicRobotConfig(Config):
    """``robot.type: kinematic_iiwa``: the simulated arm integrates its command exactly."""

    type: Literal["kinematic_iiwa"] = "kinematic_iiwa"


class KinematicRobot:
    """The iiwa's joints integrated from the commanded velocity (see the module docstring).

    Args:
        arm: the arm model (joint range).
        q0: (7,) start joints [rad], inside the range.
    """

    def __init__(self, arm: ArmModel, q0: ArrayLike) -> None:
        self.arm = arm
        self.reset(q0)
        self._open = True

    @classmethod
    def from_config(cls, cfg: KinematicRobotConfig, arm: ArmModel, q0: ArrayLike) -> KinematicRobot:
        return cls(arm, q0)

    def reset(self, q0: ArrayLike) -> None:
        """Put the arm at ``q0`` (7,) [rad], at rest."""
        q = np.asarray(q0, dtype=np.float64)
        if q.shape != self.arm.q_min.shape or not np.all(np.isfinite(q)):
            raise DeviceError(f"kinematic_iiwa: start joints must be finite, shape "
                              f"{self.arm.q_min.shape}; got {q.tolist()}")  # fmt: skip
        self._q, self._qdot = q, np.zeros_like(q)

    def connect(self) -> None:
        self._open = True

    def close(self) -> None:
        self.stop()
        self._open = False

    @property
    def connected(self) -> bool:
        return self._open

    def read(self) -> RobotState:
        return RobotState(self._q, self._qdot)

    def command_velocity(self, qdot: F64, dt: float) -> None:
        if not self._open:
            raise DeviceError("kinematic_iiwa: commanded after close()")
        self._qdot = np.asarray(qdot, dtype=np.float64)
        self._q = np.clip(self._q + self._qdot * dt, self.arm.q_min, self.arm.q_max)

    def stop(self) -> None:
        self._qdot = np.zeros_like(self._q)
