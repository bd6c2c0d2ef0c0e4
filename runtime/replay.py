"""A recorded source perceived again: every frame through the detector perception, in order.

:func:`perceive_source` reads an opened source to its end (a replay: ``replay_lerobot``,
``replay_dataset``, or a ``.bag`` played back) and analyses each frame with a
:class:`~vlink.runtime.detector_perception.DetectorPerception`, as the live perception
analysed it: the same detector, localiser and tracker, started afresh where the source's
``episode`` changes (as each recorded episode had its own perception). Where the source
knows the simulator's truth (a recording's ``truth``: (N, 4) ``x y z radius`` [m, world]),
each frame's estimates are scored against it
(:class:`~vlink.runtime.perception_stats.PerceptionStats`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vlink.runtime.detector_perception import DetectorPerception
from vlink.runtime.protocol import ObstacleMsg
from vlink.runtime.sources import Frame


@dataclass(frozen=True)
class FrameEstimates:
    """One replayed frame's result: its episode (None: the source has none), its stamp [s]
    and the confirmed obstacles (world frame) after it."""

    episode: int | None
    stamp_s: float
    obstacles: tuple[ObstacleMsg, ...]


@dataclass
class ReplayResult:
    """Every frame's estimates, and the scores against the truth where it is known."""

    frames: list[FrameEstimates] = field(default_factory=list)
    errors_m: list[float] = field(default_factory=list)
    missed: int = 0
    out_of_view: int = 0

    def summary(self) -> dict[str, float | int | None]:
        """Frames, episodes, and the localisation error [mm] (mean, median, p95, max)."""
        e = np.asarray(self.errors_m) * 1e3
        stat = (lambda f: float(f(e))) if e.size else (lambda f: None)
        return {
            "frames": len(self.frames),
            "episodes": len({f.episode for f in self.frames}),
            "scored": int(e.size),
            "missed": self.missed,
            "out_of_view": self.out_of_view,
            "error_mm_mean": stat(np.mean),
            "error_mm_median": stat(np.median),
            "error_mm_p95": stat(lambda a: np.percentile(a, 95)),
            "error_mm_max": stat(np.max),
        }


def perceive_source(
    perception: DetectorPerception,
    on_frame: Callable[[Frame, FrameEstimates], None] | None = None,
    max_frames: int | None = None,
) -> ReplayResult:
    """Analyse every frame of ``perception.source`` (module docstring); ``on_frame`` sees
    each frame and its estimates; stops after ``max_frames`` frames if given."""
    source = perception.source
    out = ReplayResult()
    episode: object = object()  # no episode yet
    stats = perception.stats
    while max_frames is None or len(out.frames) < max_frames:
        frame = source.read()
        if frame is None:
            break
        ep = getattr(source, "episode", None)
        if ep != episode:  # a new episode had a new perception: tracks numbered from 0
            perception.reset()
            perception.pipeline.restart()
            episode = ep
        stats.frames += 1
        obstacles = perception.analyse_frame(frame)
        truth = getattr(source, "truth", None)
        if truth is not None:
            n_err, n_miss, n_out = len(stats.errors_m), stats.missed, stats.out_of_view
            stats.score([np.asarray(t[:3]) for t in truth], obstacles)
            out.errors_m.extend(stats.errors_m[n_err:])
            out.missed += stats.missed - n_miss
            out.out_of_view += stats.out_of_view - n_out
        fe = FrameEstimates(ep, frame.stamp_s, tuple(obstacles))
        out.frames.append(fe)
        if on_frame is not None:
            on_frame(frame, fe)
    return out
