"""The paper's workspace (its Fig. 7), as fixed geometry every stage agrees on.

World frame = robot base frame, z up, metres. The iiwa stands on a pedestal whose top
is the world's z = 0 plane; the table top is level with it, in front of the robot
along +x; the floor is below. A Kinect v2 on a tripod opposite the robot looks back
at the table and the arm. Synthesis randomises *around* these values; the controller's
simulation uses them as they are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vlink.errors import InputError

#: Robot base pose in the world: identity (the world *is* the base frame).
ROBOT_BASE_XYZ = (0.0, 0.0, 0.0)

#: Floor height [m]; the pedestal fills the space between it and z = 0.
FLOOR_Z = -0.75

#: Pedestal under the robot: a box centred below the base, (half extents) [m].
PEDESTAL_HALF_EXTENTS = (0.2, 0.2, 0.375)


@dataclass(frozen=True)
class Table:
    """Axis-aligned table: top surface at ``top_z``, covering ``x_range`` x ``y_range`` [m]."""

    x_range: tuple[float, float] = (0.30, 1.10)
    y_range: tuple[float, float] = (-0.60, 0.60)
    top_z: float = 0.0
    thickness: float = 0.04

    @property
    def center_top(self) -> np.ndarray:
        """(3,) the centre of the table's top surface."""
        return np.array([sum(self.x_range) / 2, sum(self.y_range) / 2, self.top_z])


TABLE = Table()

#: Nominal Kinect v2 mount: optical centre and the point it looks at, world frame [m].
KINECT_EYE = (1.85, 0.0, 0.85)
KINECT_TARGET = (0.55, 0.0, 0.15)

#: Default ball classes, their RGB colours (0..1) and the obstacle class (blue, as the paper).
BALL_COLORS: dict[str, tuple[float, float, float]] = {
    "blue_ball": (0.05, 0.20, 0.85),
    "red_ball": (0.85, 0.08, 0.08),
    "yellow_ball": (0.95, 0.85, 0.10),
    "white_ball": (0.92, 0.92, 0.90),
}
OBSTACLE_CLASS = "blue_ball"


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """``T_world_cam`` (4, 4) of an OpenCV camera at ``eye`` looking at ``target``.

    The camera's z axis points from ``eye`` to ``target``, its x axis to the image's
    right and its y axis down (so ``-y`` leans towards the world's ``up``, default +z).
    """
    eye = np.asarray(eye, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise InputError("look_at: viewing direction is parallel to 'up'")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def kinect_T_world_cam() -> np.ndarray:
    """``T_world_cam`` (4, 4) of the Kinect on its nominal mount (``KINECT_EYE`` looking at
    ``KINECT_TARGET``): the runtime's view, in process and in ``vlink perceive``."""
    return look_at(np.array(KINECT_EYE), np.array(KINECT_TARGET))
