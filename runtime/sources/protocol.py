"""The frame-source seam: what a camera, a simulator or a recording offers the perception.

A :class:`FrameSource` is opened, read frame by frame, and closed::

    source.open()
    while (frame := source.read()) is not None:   # None: the source has ended
        ...                                       # (a recording's last frame was read)
    source.close()

``read()`` returns the next :class:`~vlink.runtime.sources.frame.Frame` in the order taken,
or None once the source has no more (a replay at its end; a live camera never ends), and
raises :class:`SourceStalled` when no frame came within the source's ``timeout_s`` (a
camera unplugged, a stream that stopped). A perception that meets either mid-episode
raises :class:`SourceEnded` or :class:`SourceStalled` (both :class:`FrameSourceError`),
which the episode reads as the reason it stopped the arm.

Two optional abilities, which only simulated sources have:

- :class:`ShowsWorld`: ``show(stamp_s, q, balls)`` sets the world the next ``read()``
  renders (the simulator drives the camera).
- :class:`DefersNoise`: the source's sensor noise is costly on the whole image and local,
  so the source may deliver a clean frame and ``finish(frame, boxes)`` adds the noise in
  the windows the localiser reads (:mod:`vlink.runtime.sources.kinect_sim`).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from vlink.errors import VlinkError
from vlink.runtime.protocol import BallMsg
from vlink.runtime.sources.frame import Frame


class FrameSourceError(VlinkError):
    """A frame source failed: it cannot open, it ended or it stalled; names the source."""


class SourceUnavailable(FrameSourceError):
    """The source cannot be opened (no device, no file, a file of another kind)."""


class SourceEnded(FrameSourceError):
    """The source has no more frames (a replay read to its end) while frames were wanted."""


class SourceStalled(FrameSourceError):
    """No frame came within the source's ``timeout_s``."""


@runtime_checkable
class FrameSource(Protocol):
    """Frames in the order taken (module docstring)."""

    def open(self) -> None:
        """Start delivering (a second call is a no-op); :class:`SourceUnavailable` if not."""

    def read(self) -> Frame | None:
        """The next frame; None once ended; :class:`SourceStalled` past ``timeout_s``."""

    def close(self) -> None:
        """Release the device or file (idempotent)."""


@runtime_checkable
class ShowsWorld(Protocol):
    """A simulated source whose scene the simulator sets before each ``read()``."""

    def show(self, stamp_s: float, q: Sequence[float], balls: Sequence[BallMsg]) -> None:
        """The next frame is taken at ``stamp_s`` [s] of the arm at ``q`` (7,) [rad] and
        ``balls`` (world frame)."""


@runtime_checkable
class DefersNoise(Protocol):
    """A simulated source that leaves its sensor noise to the windows that are read."""

    def finish(self, frame: Frame, boxes: Sequence[np.ndarray]) -> Frame:
        """``frame`` with the sensor noise in each box (xyxy px) and a margin round it."""


def frames(source: FrameSource) -> Iterator[Frame]:
    """Every frame of an opened ``source`` until it ends (its :class:`SourceStalled` passes)."""
    while (frame := source.read()) is not None:
        yield frame
