"""The screens' cameras: poses and intrinsics of the hand-eye pair and the orbit view.

Frames as everywhere in vlink (docs/design.md): ``T_world_cam`` (4, 4) maps OpenCV camera
points (x right, y down, z forward) into the world (robot base, z up, metres).

- Hand-eye cameras (the paper's two cameras on the gripper, Fig. 8): mounted on the tool
  at ``p_tool + R_tool @ [±HAND_EYE_BASELINE_M / 2, 0, -HAND_EYE_BACK_M]`` (the tool's z
  axis points out of the tool, so −z is behind its tip), both looking at the point
  ``R_tool @ [0, HAND_EYE_AHEAD_M, HAND_EYE_LOOK_M]`` from the tip (beyond it and ahead
  along the tool's y axis: with the paper's tool-down pose, world +y, where the goals lie
  from the start), image "up" along the tool's y axis.
- Experimenter's view: ``look_at`` from a point on a sphere round ``ORBIT_TARGET``:
  ``eye = target + dist (cos(pitch) cos(yaw), cos(pitch) sin(yaw), sin(pitch))``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from vlink.data.render import KinectCamera
from vlink.data.workspace import look_at
from vlink.geometry import intrinsics

F64 = NDArray[np.float64]

HAND_EYE_BASELINE_M = 0.12
HAND_EYE_BACK_M = 0.12
HAND_EYE_LOOK_M = 0.20
HAND_EYE_AHEAD_M = 0.25
#: the point the experimenter's camera orbits [m, world]
ORBIT_TARGET = (0.45, 0.0, 0.25)


def pinhole(size: tuple[int, int], fov_deg: float, near: float = 0.03) -> KinectCamera:
    """A square-pixel camera of ``size`` (width, height) [px] and horizontal field of view
    ``fov_deg``, principal point at the image centre."""
    w, h = size
    f = (w / 2) / np.tan(np.radians(fov_deg) / 2)
    return KinectCamera(intrinsics(f, f, (w - 1) / 2, (h - 1) / 2), w, h, near=near, far=8.0)


def hand_eye_poses(p_tool: F64, R_tool: F64) -> tuple[F64, F64]:
    """``T_world_cam`` (4, 4) of the left and right hand-eye cameras (module docstring)."""
    p = np.asarray(p_tool, dtype=np.float64).reshape(3)
    R = np.asarray(R_tool, dtype=np.float64).reshape(3, 3)
    target = p + R @ np.array([0.0, HAND_EYE_AHEAD_M, HAND_EYE_LOOK_M])
    out = []
    for side in (1.0, -1.0):
        eye = p + R @ np.array([side * HAND_EYE_BASELINE_M / 2, 0.0, -HAND_EYE_BACK_M])
        out.append(look_at(eye, target, R @ np.array([0.0, 1.0, 0.0])))
    return out[0], out[1]


def orbit_pose(yaw_rad: float, pitch_rad: float, dist_m: float) -> F64:
    """``T_world_cam`` (4, 4) of the experimenter's camera (module docstring)."""
    t = np.asarray(ORBIT_TARGET, dtype=np.float64)
    pitch = float(np.clip(pitch_rad, -0.2, 1.45))
    d = float(np.clip(dist_m, 0.5, 5.0))
    c = np.cos(pitch)
    eye = t + d * np.array([c * np.cos(yaw_rad), c * np.sin(yaw_rad), np.sin(pitch)])
    return look_at(eye, t)


def sphere_box(
    center_world: F64, radius: float, K: F64, T_world_cam: F64, size: tuple[int, int]
) -> tuple[float, float, float, float] | None:
    """The ``xyxy`` pixel box [px] of a sphere's outline (its projected bounding square,
    exact for a ball on the optical axis, a close bound elsewhere), clipped to ``size``
    (width, height); None when the ball is behind the camera or outside the image."""
    T_cam_world = np.linalg.inv(T_world_cam)
    c = T_cam_world[:3, :3] @ np.asarray(center_world, dtype=np.float64) + T_cam_world[:3, 3]
    if c[2] <= radius:
        return None
    u = K[0, 0] * c[0] / c[2] + K[0, 2]
    v = K[1, 1] * c[1] / c[2] + K[1, 2]
    r = K[0, 0] * radius / np.sqrt(max(c[2] ** 2 - radius**2, 1e-12))
    w, h = size
    box = (max(u - r, 0.0), max(v - r, 0.0), min(u + r, w - 1.0), min(v + r, h - 1.0))
    return box if box[0] < box[2] and box[1] < box[3] else None
