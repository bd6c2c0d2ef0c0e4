"""iiwa R820 kinematics with Pinocchio: tool point, frame Jacobian, real limits.

The model is the URDF that pybullet_data ships (``kuka_iiwa/model.urdf``), loaded with
``pin.buildModelFromUrdf`` (kinematics only; its meshes are not read). Its joint-speed
limits say 10 rad/s for every joint, which is not the robot: the ranges and speeds used
here are KUKA's data sheet for the LBR iiwa 14 R820, the paper's robot (docs/design.md,
"Limits").

The tool point is a fixed offset from the flange link's frame (``lbr_iiwa_link_7``), in
that frame [m]. The flange face sits 0.045 m along the link frame's z, so the default
offset (0, 0, 0.145) is a 10 cm tool (a gripper with hand-eye cameras) beyond the flange.

Jacobians are LOCAL_WORLD_ALIGNED: rows 0..2 are the tool point's linear velocity in the
world frame [m/s per rad/s], rows 3..5 the tool's angular velocity in the world frame.

>>> arm = ArmModel()
>>> p, R, J = arm.kinematics(arm.q_home)
>>> J.shape
(6, 7)
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from vlink.errors import InputError

F64 = NDArray[np.float64]

#: KUKA LBR iiwa R820 joint ranges [deg] and speed limits [deg/s] (data sheet, docs/design.md).
IIWA_Q_LIMIT_DEG = (170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0)
IIWA_QD_LIMIT_DEG = (85.0, 85.0, 100.0, 75.0, 130.0, 135.0, 135.0)

#: Flange face along z of the last link's frame [m] (measured on the shipped collision mesh).
FLANGE_Z = 0.045

#: A configuration over the table with the tool pointing down (used as the IK seed).
Q_HOME = (0.0, 0.6, 0.0, -1.3, 0.0, 1.25, 0.0)


def iiwa_urdf_path() -> Path:
    """Path of the iiwa URDF in pybullet_data (the same file the simulation loads)."""
    import pybullet_data

    return Path(pybullet_data.getDataPath()) / "kuka_iiwa" / "model.urdf"


class ArmModel:
    """Pinocchio model of the arm with a tool frame and the real joint limits.

    Args:
        tool_offset: (3,) tool point in the flange link's frame [m].
        urdf_path: URDF to load (default :func:`iiwa_urdf_path`).
        flange_link: the link the tool is fixed to.
        q_limit_deg, qd_limit_deg: symmetric joint ranges [deg] and speed limits [deg/s].
        tool_radius: the tool capsule's radius [m] (whole-arm protection's geometry).
    """

    def __init__(
        self,
        tool_offset: ArrayLike = (0.0, 0.0, 0.145),
        urdf_path: str | os.PathLike[str] | None = None,
        flange_link: str = "lbr_iiwa_link_7",
        q_limit_deg: ArrayLike = IIWA_Q_LIMIT_DEG,
        qd_limit_deg: ArrayLike = IIWA_QD_LIMIT_DEG,
        tool_radius: float = 0.025,
    ) -> None:
        path = Path(urdf_path) if urdf_path is not None else iiwa_urdf_path()
        if not path.is_file():
            raise FileNotFoundError(f"robot URDF {str(path)!r} not found")
        self.model = pin.buildModelFromUrdf(str(path))
        self.nq = int(self.model.nq)
        offset = np.asarray(tool_offset, dtype=np.float64)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise InputError(f"tool_offset must be 3 finite numbers, got {tool_offset!r}")
        if not self.model.existFrame(flange_link):
            names = [f.name for f in self.model.frames]
            raise InputError(f"link {flange_link!r} not in the URDF; frames: {names}")
        parent = self.model.getFrameId(flange_link)
        joint = self.model.frames[parent].parentJoint
        placement = self.model.frames[parent].placement * pin.SE3(np.eye(3), offset)
        frame = pin.Frame("tool", joint, parent, placement, pin.FrameType.OP_FRAME)
        self.tool_frame = self.model.addFrame(frame)
        self.flange_frame = parent
        self.data = self.model.createData()
        self.tool_offset = offset
        self.tool_radius = float(tool_radius)
        q_lim = np.deg2rad(np.asarray(q_limit_deg, dtype=np.float64))
        qd_lim = np.deg2rad(np.asarray(qd_limit_deg, dtype=np.float64))
        if q_lim.shape != (self.nq,) or qd_lim.shape != (self.nq,):
            raise InputError(f"limits need {self.nq} entries each")
        self.q_min, self.q_max, self.qd_max = -q_lim, q_lim, qd_lim
        self.q_home = np.array(Q_HOME)
        self.urdf_path = path
        self._capsules: tuple | None = None

    @property
    def capsules(self) -> tuple:
        """The :class:`~vlink.controller.capsules.LinkCapsule` of every link and of the tool
        (built on first use; the tool's radius is :attr:`tool_radius`)."""
        if self._capsules is None:
            from vlink.controller.capsules import arm_capsules

            fr = self.model.frames[self.flange_frame]
            face = fr.placement.act(np.array([0.0, 0.0, FLANGE_Z]))
            tip = fr.placement.act(self.tool_offset)
            self._capsules = arm_capsules(self.urdf_path, int(fr.parentJoint), face, tip,
                                          self.tool_radius)  # fmt: skip
        return self._capsules

    def joint_kinematics(self, q: ArrayLike) -> tuple[F64, F64, F64, list, list]:
        """Tool pose and Jacobian with every joint's placement and Jacobian, in one pass.

        Returns ``(p_tool (3,), R_tool (3, 3), J (6, m), oMi, J_joints)``: ``oMi[j]`` the
        placement of joint j in the world, ``J_joints[j]`` (6, m) its LOCAL_WORLD_ALIGNED
        Jacobian (the velocity of joint j's origin and its body's angular velocity).
        """
        q = np.asarray(q, dtype=np.float64)
        pin.computeJointJacobians(self.model, self.data, q)
        oMf = pin.updateFramePlacement(self.model, self.data, self.tool_frame)
        J = pin.getFrameJacobian(self.model, self.data, self.tool_frame, pin.LOCAL_WORLD_ALIGNED)
        Jj = [pin.getJointJacobian(self.model, self.data, j, pin.LOCAL_WORLD_ALIGNED)
              for j in range(self.model.njoints)]  # fmt: skip
        return oMf.translation.copy(), oMf.rotation.copy(), J, [M.copy() for M in self.data.oMi], Jj

    def kinematics(self, q: ArrayLike) -> tuple[F64, F64, F64]:
        """Tool pose and Jacobian in one pass.

        Args:
            q: (m,) joint angles [rad].

        Returns:
            ``(p_tool_world (3,) [m], R_world_tool (3, 3), J (6, m))``, J LOCAL_WORLD_ALIGNED.
        """
        q = np.asarray(q, dtype=np.float64)
        J = pin.computeFrameJacobian(
            self.model, self.data, q, self.tool_frame, pin.LOCAL_WORLD_ALIGNED
        )
        oMf = pin.updateFramePlacement(self.model, self.data, self.tool_frame)
        return oMf.translation.copy(), oMf.rotation.copy(), J

    def tool_pose(self, q: ArrayLike) -> tuple[F64, F64]:
        """``(p_tool_world (3,), R_world_tool (3, 3))`` at ``q``."""
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=np.float64))
        oMf = pin.updateFramePlacement(self.model, self.data, self.tool_frame)
        return oMf.translation.copy(), oMf.rotation.copy()

    def flange_pose(self, q: ArrayLike) -> tuple[F64, F64]:
        """``(p, R)`` of the flange link's frame in the world at ``q``."""
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=np.float64))
        oMf = pin.updateFramePlacement(self.model, self.data, self.flange_frame)
        return oMf.translation.copy(), oMf.rotation.copy()

    def within_limits(self, q: ArrayLike, tol: float = 1e-9) -> bool:
        """True when every joint of ``q`` lies inside its range (``tol`` [rad] of slack)."""
        q = np.asarray(q, dtype=np.float64)
        return bool(np.all(q >= self.q_min - tol) and np.all(q <= self.q_max + tol))

    def solve_ik(
        self,
        p_target: ArrayLike,
        R_target: ArrayLike,
        q0: ArrayLike | None = None,
        iters: int = 200,
        tol: float = 1e-6,
    ) -> F64:
        """Damped Newton IK for a tool pose (used to place the arm at a scene's start).

        Returns joint angles within the limits; raises ValueError when the pose is not
        reached to ``tol`` (position [m] and orientation [rad]) within ``iters`` steps.
        """
        p_t = np.asarray(p_target, dtype=np.float64)
        R_t = np.asarray(R_target, dtype=np.float64)
        q = self.q_home.copy() if q0 is None else np.asarray(q0, dtype=np.float64).copy()
        for _ in range(iters):
            p, R, J = self.kinematics(q)
            err = np.concatenate([p_t - p, pin.log3(R_t @ R.T)])
            if np.linalg.norm(err) < tol:
                return q
            dq = J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), err)
            q = np.clip(q + dq, self.q_min, self.q_max)
        raise InputError(f"IK did not reach the tool pose at {np.round(p_t, 3).tolist()}")
