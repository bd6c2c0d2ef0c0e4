"""The simulated Kinect v2's view of the controller's world: a pybullet mirror to render.

The controller's simulation owns the physics; the perception only needs to *see* it. A
:class:`SceneView` keeps a render-only pybullet world (the workspace of
:mod:`vlink.data.workspace`: floor, pedestal, table, the iiwa, the balls) and, per frame,
sets the arm's joint angles ``q`` [rad] and the balls' centres [m, world], then renders
colour and depth with :class:`vlink.data.render.KinectCamera` from the nominal mount
(``T_world_cam = look_at(KINECT_EYE, KINECT_TARGET)``) and applies the data stage's
Kinect v2 depth noise. The same class serves in process and inside ``vlink perceive``,
where ``q`` and the balls arrive as :class:`~vlink.runtime.protocol.SceneMsg`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from vlink.data._bullet import p
from vlink.data.render import KinectCamera, Light, connect
from vlink.data.scene import add_ball, build_workspace, set_arm
from vlink.data.workspace import BALL_COLORS, kinect_T_world_cam
from vlink.errors import InputError
from vlink.runtime.protocol import BallMsg

#: Joints of the iiwa.
N_JOINTS = 7


class SceneView:
    """Render-only mirror of the workspace (see the module docstring).

    Args:
        renderer: ``"auto"``, ``"egl"`` or ``"tiny"`` (:func:`vlink.data.render.connect`).
        camera: the Kinect model (default: :meth:`KinectCamera.kinect_v2`).
        T_world_cam: (4, 4) camera pose (default: the nominal mount).
        depth_noise: apply the Kinect v2 noise model to depth.
        shadows: cast shadows (the light's shadow map; about 20 ms of an EGL frame).
    """

    def __init__(
        self,
        renderer: str = "auto",
        camera: KinectCamera | None = None,
        T_world_cam: np.ndarray | None = None,
        depth_noise: bool = True,
        shadows: bool = True,
    ) -> None:
        self.client = connect(renderer)
        self.camera = camera or KinectCamera.kinect_v2()
        self.T_world_cam = (
            kinect_T_world_cam()
            if T_world_cam is None
            else np.asarray(T_world_cam, dtype=np.float64)
        )
        self.depth_noise = depth_noise
        self._noise = _noise_model() if depth_noise else None
        self.workspace = build_workspace(self.client)
        self.light = Light(shadow=shadows)
        self._balls: list[tuple[str, float, int]] = []

    def set_state(self, q: Sequence[float], balls: Sequence[BallMsg]) -> None:
        """Put the arm at ``q`` (7,) [rad] and the balls where they are [m, world]."""
        cid = self.client.id
        if len(q) != N_JOINTS:
            raise InputError(f"q must have {N_JOINTS} joint angles, got {len(q)}")
        self.client.make_current()
        set_arm(self.workspace, np.asarray(q, dtype=np.float64))
        key = [(b.class_name, round(b.radius, 6)) for b in balls]
        if key != [(n, r) for n, r, _ in self._balls]:
            for _, _, body in self._balls:
                p.removeBody(body, physicsClientId=cid)
            self._balls = [(b.class_name, round(b.radius, 6), self._add_ball(b)) for b in balls]
        for (_, _, body), b in zip(self._balls, balls, strict=True):
            p.resetBasePositionAndOrientation(
                body, list(b.center_world), [0, 0, 0, 1], physicsClientId=cid
            )

    def _add_ball(self, b: BallMsg) -> int:
        rgb = BALL_COLORS.get(b.class_name, (0.5, 0.5, 0.5))
        return add_ball(self.client, np.array(b.center_world), b.radius, (*rgb, 1.0), 4)

    def render(self, rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``rgb`` (H, W, 3) uint8 and ``depth_m`` (H, W) float32 [m] (0 = no return).

        With ``rng`` the depth gets the full-frame Kinect noise; without, it is clean (for
        :meth:`add_noise_in_boxes`).
        """
        rgb, depth, _ = self.camera.render(
            self.client, self.T_world_cam, self.light, segmentation=False
        )
        if rng is not None and self._noise is not None:
            depth = self._noise(depth, self.camera.K, rng)
        return rgb, depth

    def add_noise_in_boxes(
        self,
        depth_m: np.ndarray,
        boxes: Sequence[np.ndarray],
        rng: np.random.Generator,
        margin_px: int = 8,
    ) -> np.ndarray:
        """Kinect noise applied only in the windows a localiser reads: each box + margin.

        The noise model is local (lateral jitter of about 1.6 px, flying pixels at edges,
        axial noise from the depth and the normals), so inside a window grown by
        ``margin_px`` its distribution is that of full-frame noise, at a fraction of the
        cost (about 40 ms a frame on 2 cores for the full frame). Windows use the crop's
        intrinsics (``cx - u0``, ``cy - v0``). Returns a copy; clean outside the windows.
        """
        out = depth_m.copy()
        if self._noise is None:
            return out
        H, W = depth_m.shape
        for b in boxes:
            u0, v0 = max(int(b[0]) - margin_px, 0), max(int(b[1]) - margin_px, 0)
            u1, v1 = min(int(np.ceil(b[2])) + margin_px, W), min(int(np.ceil(b[3])) + margin_px, H)
            if u1 - u0 < 3 or v1 - v0 < 3:
                continue
            K = self.camera.K.copy()
            K[0, 2] -= u0
            K[1, 2] -= v0
            out[v0:v1, u0:u1] = self._noise(depth_m[v0:v1, u0:u1], K, rng)
        return out

    @property
    def K(self) -> np.ndarray:
        return self.camera.K

    def close(self) -> None:
        self.client.disconnect()


def _noise_model() -> Callable[[np.ndarray, np.ndarray, np.random.Generator], np.ndarray]:
    """The data stage's Kinect v2 depth noise with its default parameters."""
    from vlink.data.config import NoiseConfig
    from vlink.data.kinect import apply_kinect_noise

    cfg = NoiseConfig()
    return lambda depth, K, rng: apply_kinect_noise(depth, K, cfg, rng)
