"""The pybullet world of the teleoperation experiment: the arm, its tool, the balls.

DIRECT mode, no GUI, no dynamics: the arm is driven kinematically (``resetJointState``)
and only distances are asked of pybullet. The robot is the pybullet_data iiwa URDF (the
same file Pinocchio reads) plus the tool as a fixed link: a capsule of radius
``tool_radius`` from the flange face to the tool point. Obstacles are exact sphere
collision shapes. :meth:`SimWorld.link_distance` is the minimum distance [m] between
the full collision geometry of every link (tool included) and the balls' surfaces
(negative when penetrating), exact below the query radius.
"""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vlink.controller.kinematics import FLANGE_Z, iiwa_urdf_path
from vlink.controller.perception import BallState
from vlink.controller.virtual_chain import rotation_between
from vlink.data._bullet import p as pb

F64 = NDArray[np.float64]


def _rpy(R: F64) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw (R = Rz(y) Ry(p) Rx(r)) of a rotation matrix."""
    pitch = float(np.arcsin(-np.clip(R[2, 0], -1.0, 1.0)))
    roll = float(np.arctan2(R[2, 1], R[2, 2]))
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    return roll, pitch, yaw


def robot_with_tool_urdf(tool_offset: ArrayLike, tool_radius: float) -> str:
    """URDF text: the iiwa with absolute mesh paths and a capsule tool on link 7."""
    src = iiwa_urdf_path()
    text = src.read_text(encoding="utf-8")
    text = re.sub(r'filename="(?!/)', f'filename="{src.parent}/', text)
    a = np.array([0.0, 0.0, FLANGE_Z])
    b = np.asarray(tool_offset, dtype=np.float64)
    axis = b - a
    length = float(np.linalg.norm(axis))
    seg = max(length - 2 * tool_radius, 1e-4)
    mid = a + axis / 2 if length > 1e-9 else a
    R = rotation_between([0.0, 0.0, 1.0], axis) if length > 1e-9 else np.eye(3)
    rpy = " ".join(f"{x:.9f}" for x in _rpy(R))
    xyz = " ".join(f"{x:.9f}" for x in mid)
    tool = f"""
  <link name="vlink_tool">
    <inertial><mass value="0.01"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <collision><origin xyz="{xyz}" rpy="{rpy}"/>
      <geometry><capsule radius="{tool_radius}" length="{seg}"/></geometry></collision>
  </link>
  <joint name="vlink_tool_joint" type="fixed">
    <parent link="lbr_iiwa_link_7"/><child link="vlink_tool"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
</robot>"""
    return text.replace("</robot>", tool, 1)


class SimWorld:
    """One pybullet client with the arm, its tool and the ball obstacles.

    Args:
        tool_offset: (3,) tool point in link 7's frame [m] (as :class:`ArmModel`).
        tool_radius: the tool capsule's radius [m].
    """

    def __init__(self, tool_offset: ArrayLike = (0.0, 0.0, 0.145), tool_radius: float = 0.025):
        self.client = pb.connect(pb.DIRECT)
        fd, path = tempfile.mkstemp(prefix="vlink-iiwa-", suffix=".urdf")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(robot_with_tool_urdf(tool_offset, tool_radius))
            self.robot = pb.loadURDF(
                path, useFixedBase=True,
                physicsClientId=self.client,
            )  # fmt: skip
        finally:
            Path(path).unlink(missing_ok=True)
        self.joints = [
            j for j in range(pb.getNumJoints(self.robot, physicsClientId=self.client))
            if pb.getJointInfo(self.robot, j, physicsClientId=self.client)[2] == pb.JOINT_REVOLUTE
        ]  # fmt: skip
        self.balls: list[int] = []
        self._radii: list[float] = []

    def close(self) -> None:
        """Disconnect the pybullet client."""
        if self.client is not None and pb.isConnected(self.client):
            pb.disconnect(self.client)
        self.client = None

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def set_q(self, q: ArrayLike) -> None:
        """Place the arm at joint angles ``q`` (m,) [rad]."""
        for j, qi in zip(self.joints, np.asarray(q, dtype=float), strict=True):
            pb.resetJointState(self.robot, j, float(qi), physicsClientId=self.client)

    def set_obstacles(self, balls: tuple[BallState, ...]) -> None:
        """Replace the obstacle spheres (exact sphere collision shapes)."""
        for b in self.balls:
            pb.removeBody(b, physicsClientId=self.client)
        self.balls, self._radii = [], []
        for ball in balls:
            shape = pb.createCollisionShape(
                pb.GEOM_SPHERE, radius=float(ball.radius), physicsClientId=self.client
            )
            body = pb.createMultiBody(
                0.0, shape, basePosition=[float(x) for x in ball.center_world],
                physicsClientId=self.client,
            )  # fmt: skip
            self.balls.append(body)
            self._radii.append(float(ball.radius))

    def move_obstacles(self, balls: tuple[BallState, ...]) -> None:
        """Move the existing spheres to the balls' centres."""
        for body, ball in zip(self.balls, balls, strict=True):
            pb.resetBasePositionAndOrientation(
                body, [float(x) for x in ball.center_world], [0, 0, 0, 1],
                physicsClientId=self.client,
            )  # fmt: skip

    def link_distance(self, query_m: float = 0.3) -> tuple[float, int]:
        """Minimum link-to-ball-surface distance [m] and the link index that attains it.

        Exact when below ``query_m``; otherwise ``(query_m, -2)`` (farther than that).
        Negative distances are penetrations (a collision).
        """
        best, link, _ = self.closest(query_m)
        return best, link

    def closest(self, query_m: float = 0.3) -> tuple[float, int, F64 | None]:
        """:meth:`link_distance` with the closest point on the arm (3,) [m] (None: none
        within ``query_m``)."""
        best, link, point = float(query_m), -2, None
        for body in self.balls:
            pts = pb.getClosestPoints(self.robot, body, float(query_m), physicsClientId=self.client)
            for pt in pts:
                if pt[8] < best:
                    best, link, point = float(pt[8]), int(pt[3]), pt[5]
        return best, link, None if point is None else np.asarray(point, dtype=np.float64)

    def link_name(self, link: int) -> str | None:
        """The name of pybullet link index ``link`` (−1 the base; None for −2, no link)."""
        if link == -2:
            return None
        if link == -1:
            return pb.getBodyInfo(self.robot, physicsClientId=self.client)[0].decode()
        return pb.getJointInfo(self.robot, link, physicsClientId=self.client)[12].decode()

    def link_position(self, link: int) -> F64:
        """World position of a link's frame (for tests against Pinocchio)."""
        st = pb.getLinkState(
            self.robot, link, computeForwardKinematics=True, physicsClientId=self.client
        )
        return np.asarray(st[4], dtype=np.float64)
