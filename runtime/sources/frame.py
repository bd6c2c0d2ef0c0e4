"""One RGB-D frame as every frame source delivers it, checked once where it is made.

A :class:`Frame` is what the perception reads, whatever the camera:

- ``stamp_s``: the time the frame was taken [s] on the source's clock (the episode's
  simulation clock for ``kinect_sim`` and the replays of a recording, the device's clock for
  a camera); finite.
- ``rgb``: (H, W, 3) uint8 RGB, registered to the depth image (pixel (v, u) of ``rgb`` sees
  what pixel (v, u) of ``depth_m`` measures).
- ``depth_m``: (H, W) float32 depth along the optical axis [m]; 0 or NaN = no return.
- ``K``: (3, 3) float64 pinhole intrinsics of the depth image, pixel-index coordinates
  (docs/design.md, "Frames, units, conventions").
- ``T_world_cam``: (4, 4) float64 rigid pose of the camera (OpenCV optical frame) in the
  world (robot base) frame.

A wrong shape or dtype raises :class:`FrameError` naming the field, so no source can hand
the detector an image it would misread.

>>> import numpy as np
>>> f = Frame(0.0, np.zeros((4, 6, 3), np.uint8), np.zeros((4, 6), np.float32),
...           np.array([[5.0, 0, 2.5], [0, 5.0, 1.5], [0, 0, 1]]), np.eye(4))
>>> f.size
(6, 4)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vlink.errors import InputError
from vlink.geometry import check_K, check_rigid


class FrameError(InputError):
    """A frame's field has the wrong shape, dtype or value; names the field."""


@dataclass(frozen=True, eq=False)
class Frame:
    """One RGB-D frame (module docstring); validated at construction, read-only arrays."""

    stamp_s: float
    rgb: np.ndarray
    depth_m: np.ndarray
    K: np.ndarray
    T_world_cam: np.ndarray

    def __post_init__(self) -> None:
        try:
            stamp = float(self.stamp_s)
        except (TypeError, ValueError):
            raise FrameError(
                f"Frame.stamp_s must be a time in seconds, got {self.stamp_s!r}"
            ) from None
        if not math.isfinite(stamp):
            raise FrameError(f"Frame.stamp_s must be finite, got {stamp}")
        rgb, depth = self.rgb, self.depth_m
        if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise FrameError(f"Frame.rgb must have shape (H, W, 3), got {_shape(rgb)}")
        if rgb.dtype != np.uint8:
            raise FrameError(f"Frame.rgb must be uint8, got {rgb.dtype}")
        if not isinstance(depth, np.ndarray) or depth.ndim != 2:
            raise FrameError(f"Frame.depth_m must have shape (H, W), got {_shape(depth)}")
        if depth.dtype != np.float32:
            raise FrameError(f"Frame.depth_m must be float32 metres, got {depth.dtype}")
        if depth.shape != rgb.shape[:2]:
            raise FrameError(
                f"Frame.depth_m {depth.shape} and Frame.rgb {rgb.shape[:2]} differ in size: "
                "colour must be registered to depth"
            )
        try:
            K = check_K(self.K)
            T = check_rigid(self.T_world_cam, "Frame.T_world_cam")
        except InputError as e:
            msg = str(e)
            raise FrameError(msg if msg.startswith("Frame.") else f"Frame.{msg}") from None
        object.__setattr__(self, "stamp_s", stamp)
        object.__setattr__(self, "K", _read_only(K))
        object.__setattr__(self, "T_world_cam", _read_only(T))

    @property
    def size(self) -> tuple[int, int]:
        """(W, H) [px]."""
        H, W = self.depth_m.shape
        return W, H

    def with_depth(self, depth_m: np.ndarray) -> Frame:
        """This frame with another depth image of the same size (float32 [m])."""
        return Frame(self.stamp_s, self.rgb, depth_m, self.K, self.T_world_cam)


def _shape(a: object) -> str:
    return str(a.shape) if isinstance(a, np.ndarray) else type(a).__name__


def _read_only(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a
