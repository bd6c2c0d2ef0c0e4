"""``type: kinect_sim``: the simulated Kinect v2 looking at the controller's world.

The simulator drives it (:class:`~vlink.runtime.sources.protocol.ShowsWorld`): before each
``read()`` it is shown the arm's joints and the balls, and it renders them with
:class:`~vlink.runtime.scene_view.SceneView` (the data stage's renderer, the nominal mount
``T_world_cam = look_at(KINECT_EYE, KINECT_TARGET)``, 512x424, K of
:meth:`vlink.data.render.KinectCamera.kinect_v2`) and the data stage's Kinect v2 depth
noise (:func:`vlink.data.kinect.apply_kinect_noise`).

Noise, with ``depth_noise`` on:

- ``full_noise`` True: every frame carries full-frame noise (a recording keeps what the
  camera would have seen);
- ``full_noise`` False (the study's default): ``read()`` gives the clean depth, and
  :meth:`KinectSimSource.finish` adds the noise in each box the detector found, grown by a
  margin (:class:`~vlink.runtime.sources.protocol.DefersNoise`). The noise model is local,
  so inside the windows its distribution is that of full-frame noise, at a fraction of the
  cost; outside them the depth stays clean. No other source has this step: the analysis of
  a real or replayed frame reads its depth as delivered.

The noise's randomness is the generator the source is given (one per episode).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Literal

import numpy as np

from vlink.config import Config
from vlink.runtime.protocol import BallMsg
from vlink.runtime.sources.frame import Frame
from vlink.runtime.sources.protocol import FrameSourceError

if TYPE_CHECKING:
    from vlink.runtime.scene_view import SceneView


class KinectSimConfig(Config):
    """The simulated Kinect v2: ``renderer`` auto (EGL, else TinyRenderer) | egl | tiny;
    ``depth_noise``: the Kinect v2 noise model on depth; ``shadows``: cast shadows in the
    colour image (the EGL shadow pass is more than half of a frame, and the detector is
    trained with and without them)."""

    type: Literal["kinect_sim"] = "kinect_sim"
    renderer: Literal["auto", "egl", "tiny"] = "auto"
    depth_noise: bool = True
    shadows: bool = False


class KinectSimSource:
    """The simulated Kinect v2 (module docstring).

    Args:
        view: the renderer (a shared one: :func:`vlink.runtime.caches.shared_view`).
        rng: the depth noise's generator.
        full_noise: full-frame noise in every frame, else noise in :meth:`finish`'s windows.
    """

    def __init__(self, view: SceneView, rng: np.random.Generator, full_noise: bool = False) -> None:
        self.view, self.rng, self.full_noise = view, rng, full_noise
        self._shown: tuple[float, Sequence[float], Sequence[BallMsg]] | None = None

    @classmethod
    def from_config(cls, cfg: KinectSimConfig, rng: np.random.Generator) -> KinectSimSource:
        from vlink.runtime.caches import shared_view

        return cls(shared_view(cfg.renderer, cfg.depth_noise, cfg.shadows), rng)

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsics of the rendered images."""
        return self.view.K

    @property
    def T_world_cam(self) -> np.ndarray:
        """(4, 4) the camera's pose in the world."""
        return self.view.T_world_cam

    def open(self) -> None:
        """Nothing to open: the view is built."""

    def show(self, stamp_s: float, q: Sequence[float], balls: Sequence[BallMsg]) -> None:
        """The next frame is the world (``q`` (7,) [rad], ``balls``) taken at ``stamp_s``."""
        self._shown = (stamp_s, q, balls)

    def read(self) -> Frame:
        """Render the world last shown: rgb, depth (clean or full noise), K, pose."""
        if self._shown is None:
            raise FrameSourceError("kinect_sim: read() before show(): no world to render")
        stamp, q, balls = self._shown
        self._shown = None
        self.view.set_state(q, balls)
        rgb, depth = self.view.render(self.rng if self.full_noise else None)
        return Frame(stamp, rgb, depth, self.view.K, self.view.T_world_cam)

    def finish(self, frame: Frame, boxes: Sequence[np.ndarray]) -> Frame:
        """``frame`` with Kinect noise in each box + 8 px (none where ``full_noise``: the
        frame has it already)."""
        if self.full_noise:
            return frame
        return frame.with_depth(self.view.add_noise_in_boxes(frame.depth_m, boxes, self.rng))

    def close(self) -> None:
        """The view is shared: it stays open for the next episode."""
