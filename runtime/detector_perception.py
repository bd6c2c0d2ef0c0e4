"""The detector perception in process: frames from a source -> detect -> localise -> track.

At each camera tick ``t_k = k / rate_hz`` (:class:`~vlink.runtime.ticks.Ticks`) it reads
one :class:`~vlink.runtime.sources.frame.Frame` from its
:class:`~vlink.runtime.sources.protocol.FrameSource` (a simulated source is first shown the
world at ``t_k``), runs the detector, localises and tracks
(:class:`~vlink.runtime.pipeline.PerceptionPipeline`), and releases the result at
``t_k + latency_s`` (+ ``faults.extra_latency_s``); a frame is lost with probability
``faults.drop_frac``. With ``pipelined`` the analysis of frame k runs in the worker thread
while the controller steps on and reads frame k+1 (the same results, in the same order).

Each :class:`~vlink.controller.perception.ObstacleEstimate` carries the stamp of the frame
that last saw the obstacle, so lost frames or an occluded ball make the estimate age. The
stamps are on the controller's clock: a source whose frames are stamped on another clock (a
camera's, a recording's) has its tracks' stamps shifted by ``t_k - frame.stamp_s`` (none
for a simulated source, whose frame is taken at ``t_k``).

A source that ends (``read()`` gives None) or stalls (:class:`SourceStalled`) mid-episode
makes :meth:`DetectorPerception.estimates` raise :class:`SourceEnded` /
:class:`SourceStalled` (both :class:`FrameSourceError`); :attr:`DetectorPerception.fault`
keeps it, and every later call raises it again, so the episode stops the arm and records
``str(fault)`` as the reason.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from vlink.controller.perception import ObstacleEstimate, PerceptionFigures, WorldState
from vlink.detector import Detector
from vlink.runtime.caches import shared_detector, shared_worker
from vlink.runtime.config import RuntimePerceptionConfig
from vlink.runtime.perception_stats import PerceptionStats, to_estimates, world_balls
from vlink.runtime.pipeline import PerceptionPipeline
from vlink.runtime.protocol import BallMsg, ObstacleMsg
from vlink.runtime.sources import (
    DefersNoise,
    Frame,
    FrameSource,
    FrameSourceError,
    ShowsWorld,
    SourceEnded,
    make_frame_source,
)
from vlink.runtime.sources.kinect_sim import KinectSimSource
from vlink.runtime.ticks import Ticks
from vlink.runtime.tracking import sees_through

if TYPE_CHECKING:
    from vlink.runtime.scene_view import SceneView


class DetectorPerception:
    """In-process frames -> detect -> localise -> track (module docstring).

    Args:
        cfg: the detector perception's config (its ``source`` is built unless given).
        rng: seeds the frame drops, the source's noise and the injected faults.
        detector: the detector (default: this process's shared one for ``cfg``).
        view: a simulated Kinect's renderer to use for a ``kinect_sim`` source.
        source: the frame source (default: ``cfg.source`` built, or the ``view``'s).
    """

    def __init__(
        self,
        cfg: RuntimePerceptionConfig,
        rng: np.random.Generator,
        detector: Detector | None = None,
        view: SceneView | None = None,
        source: FrameSource | None = None,
    ) -> None:
        self.cfg = cfg
        kind = getattr(cfg, "detector_kind", "onnx")
        self.detector = detector if detector is not None else shared_detector(cfg, kind)
        seeds = rng.integers(0, 2**63, 3)
        self._drop_rng = np.random.default_rng(seeds[0])
        noise_rng = np.random.default_rng(seeds[1])
        if source is None:
            source = (
                KinectSimSource(view, noise_rng)
                if view is not None
                else make_frame_source(cfg.source, noise_rng)
            )
        self.source = source
        self.source.open()
        self.pipeline = PerceptionPipeline(self.detector, cfg, np.random.default_rng(seeds[2]))
        self.ticks = Ticks(
            cfg.rate_hz, cfg.latency_s + cfg.faults.extra_latency_s, cfg.tracking.confirm_hits
        )
        self.stats = PerceptionStats()
        if isinstance(source, KinectSimSource):  # the camera is known before its first frame
            cam = source.view.camera
            self.stats = PerceptionStats.seen_by(cam.K, (cam.width, cam.height), source.T_world_cam)
        #: the last frame read (None before the first)
        self.last_frame: Frame | None = None
        #: why the source failed mid-episode (None: it has not)
        self.fault: FrameSourceError | None = None

    @property
    def view(self) -> SceneView | None:
        """The simulated Kinect's renderer (None for another source)."""
        return getattr(self.source, "view", None)

    @property
    def record_full_noise(self) -> bool:
        """Whether a simulated source puts full-frame noise in every frame (a recording's)."""
        return bool(getattr(self.source, "full_noise", False))

    @record_full_noise.setter
    def record_full_noise(self, on: bool) -> None:
        if isinstance(self.source, KinectSimSource):
            self.source.full_noise = on

    def reset(self) -> None:
        self.ticks.wait_all()  # the worker is done with the last episode's frames
        self.pipeline.reset()
        self.ticks.reset()
        self.stats.mark()
        self.fault = None

    def read_frame(
        self, stamp: float, q: Any = None, balls: Sequence[BallMsg] = ()
    ) -> tuple[Frame, float]:
        """The source's next frame (a simulated source shows the world ``q``, ``balls`` at
        ``stamp`` [s] first) and the read's wall time [s]; :class:`SourceEnded` where the
        source has ended, its :class:`SourceStalled` where it stalled."""
        t0 = time.perf_counter()
        if isinstance(self.source, ShowsWorld):
            self.source.show(stamp, q, balls)
        frame = self.source.read()
        if frame is None:
            raise SourceEnded(f"the frame source ({_name(self.source)}) has ended")
        self.stats.frames += 1
        self.last_frame = frame
        return frame, time.perf_counter() - t0

    def analyse_frame(self, frame: Frame, t_read: float = 0.0) -> list[ObstacleMsg]:
        """Detect, localise and track one frame (no pybullet: a worker may run it); the
        current obstacles at ``frame.stamp_s``.

        The free-space check of the tracks reads the frame as delivered; a simulated source
        that defers its noise (:class:`DefersNoise`) gets the boxes to finish it before the
        localiser reads it."""
        if self.stats.K is None:
            self.stats = _seen_from(self.stats, frame)
        T_cam_world = np.linalg.inv(frame.T_world_cam)

        def free(c: np.ndarray, r: float) -> bool:
            return sees_through(frame.depth_m, frame.K, T_cam_world, c)

        dets, t_detect = self.pipeline.detect(frame)
        measured = frame
        if isinstance(self.source, DefersNoise):
            measured = self.source.finish(frame, [d.box_xyxy for d in dets])
        res = self.pipeline.update(measured, dets, free)
        self.stats.add({"render": t_read, "detect": t_detect, **res.timings})
        return self.pipeline.obstacles(frame.stamp_s)

    def _frame_estimates(
        self, frame: Frame, t_read: float, truth: list, stamp: float
    ) -> list[ObstacleEstimate]:
        """Frame ``frame``, read at tick ``stamp`` [s, controller clock], as estimates whose
        stamps are on the controller's clock (module docstring)."""
        obs = self.analyse_frame(frame, t_read)
        self.stats.score(truth, obs)
        out = to_estimates(obs)
        shift = stamp - frame.stamp_s
        if shift != 0.0:
            out = [replace(e, stamp_s=e.stamp_s + shift) for e in out]
        return out

    def estimates(self, t: float, world: WorldState) -> list[ObstacleEstimate]:
        if self.fault is not None:
            raise self.fault
        for stamp in self.ticks.due(t):
            if self._drop_rng.random() < self.cfg.faults.drop_frac:
                self.stats.dropped += 1
                continue
            truth = [b.center_world for b in world.obstacles]
            try:
                frame, t_read = self.read_frame(stamp, world.q, world_balls(world))
            except FrameSourceError as e:
                self.fault = e
                raise
            if self.cfg.pipelined and not self.record_full_noise:
                # frame k is analysed while the controller steps on and reads frame k+1;
                # its estimates are collected when due (t_k + latency): the same as in line
                fut = shared_worker().submit(self._frame_estimates, frame, t_read, truth, stamp)
                self.ticks.release(stamp, fut)
            else:
                self.ticks.release(stamp, self._frame_estimates(frame, t_read, truth, stamp))
        return self.ticks.current_at(t)

    @property
    def delivered(self) -> bool:
        """Whether the tracker's ``confirm_hits``-th frame of this episode has been released
        (before it no track can be confirmed: an empty list is no news)."""
        return self.ticks.delivered

    def figures(self) -> PerceptionFigures:
        """This episode's frames, dropouts and localisation error (the episode result's)."""
        self.ticks.wait_all()
        return self.stats.figures()

    def close(self) -> None:
        """Wait for the frames in the worker and close the source (a simulated source's
        view, like the detector and the worker, is shared and stays)."""
        self.ticks.wait_all()
        self.source.close()


def _seen_from(stats: PerceptionStats, frame: Frame) -> PerceptionStats:
    """``stats`` scoring from ``frame``'s camera on (the counters kept)."""
    stats.K, stats.size, stats.T_cam_world = frame.K, frame.size, np.linalg.inv(frame.T_world_cam)
    return stats


def _name(source: object) -> str:
    return type(source).__name__
