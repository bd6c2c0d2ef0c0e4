"""vlink.runtime.sources: where the perception's RGB-D frames come from.

A :class:`FrameSource` (open, ``read() -> Frame | None``, close) yields
:class:`Frame` (``stamp_s, rgb, depth_m, K, T_world_cam``). Each source has a typed config
chosen by ``type:`` and is built by :func:`make_frame_source`; :data:`SOURCES` is the one
registry. Shipped: ``kinect_sim`` (the simulated Kinect v2), ``replay_dataset`` (a
``vlink synth`` split), ``replay_lerobot`` (a ``vlink run --record`` recording) and
``realsense`` (an Intel RealSense, live or a ``.bag``). docs/extending.md, "Add a camera".

Importing this package loads neither pybullet, lerobot nor pyrealsense2: each source loads
its library when it is opened.
"""

from __future__ import annotations

from vlink.runtime.sources.frame import Frame, FrameError
from vlink.runtime.sources.protocol import (
    DefersNoise,
    FrameSource,
    FrameSourceError,
    ShowsWorld,
    SourceEnded,
    SourceStalled,
    SourceUnavailable,
    frames,
)
from vlink.runtime.sources.registry import (
    SOURCES,
    FrameSourceConfig,
    make_frame_source,
)

__all__ = [
    "SOURCES",
    "DefersNoise",
    "Frame",
    "FrameError",
    "FrameSource",
    "FrameSourceConfig",
    "FrameSourceError",
    "ShowsWorld",
    "SourceEnded",
    "SourceStalled",
    "SourceUnavailable",
    "frames",
    "make_frame_source",
]
