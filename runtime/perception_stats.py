"""What a perception did, scored against the simulator's truth: frames, losses, errors.

:class:`PerceptionStats` counts frames and lost frames, scores each frame's estimates
against the true obstacle centres (world frame, [m]) and keeps per-stage wall times [s];
:meth:`PerceptionStats.figures` gives one episode's :class:`~vlink.controller.perception.
PerceptionFigures`. :func:`world_balls` and :func:`to_estimates` convert between the
controller's world and estimates and the wire messages of :mod:`vlink.runtime.protocol`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from vlink.controller.perception import (
    ObstacleEstimate,
    PerceptionFigures,
    WorldState,
    truth_errors,
)
from vlink.geometry import project, transform_points
from vlink.runtime.protocol import BallMsg, ObstacleMsg


def in_image(
    centres: Sequence[np.ndarray], K: np.ndarray, size: tuple[int, int], T_cam_world: np.ndarray
) -> list[bool]:
    """Whether each world point (3,) [m] projects into the image: in front of the camera
    and at a pixel index (u, v) with -0.5 <= u < W - 0.5, -0.5 <= v < H - 0.5 (``size`` =
    (W, H)). A ball whose centre is outside may still show an edge; it is not scored."""
    if len(centres) == 0:
        return []
    W, H = size
    p_cam = transform_points(T_cam_world, np.asarray(centres, dtype=np.float64).reshape(-1, 3))
    front = p_cam[:, 2] > 1e-9
    uv = project(np.where(front[:, None], p_cam, [0.0, 0.0, 1.0]), K)
    inside = (uv >= -0.5).all(1) & (uv[:, 0] < W - 0.5) & (uv[:, 1] < H - 0.5)
    return (front & inside).tolist()


@dataclass
class PerceptionStats:
    """Frame counters, localisation errors against the simulator's truth [m], and per-stage
    wall times [s] (medians are the benchmark's business).

    With a camera (``K``, ``size`` = (W, H), ``T_cam_world``), a true obstacle whose centre
    is outside the image that frame is counted in ``out_of_view`` and neither scored nor
    missed: a ball that has drifted out of the camera's view is not the detector's error.
    """

    K: np.ndarray | None = None
    size: tuple[int, int] | None = None
    T_cam_world: np.ndarray | None = None
    frames: int = 0
    dropped: int = 0
    timeouts: int = 0
    errors_m: list[float] = field(default_factory=list)
    missed: int = 0
    out_of_view: int = 0
    timings: dict[str, list[float]] = field(default_factory=dict)
    #: (frames, dropouts, errors, missed, out of view) when the episode started (:meth:`mark`)
    _mark: tuple[int, ...] = field(default=(0, 0, 0, 0, 0), repr=False)

    @classmethod
    def seen_by(
        cls, K: np.ndarray, size: tuple[int, int], T_world_cam: np.ndarray
    ) -> PerceptionStats:
        """Counters that score only the obstacles in the image of a camera with ``K``,
        ``size`` (W, H) [px] at ``T_world_cam``."""
        return cls(K, size, np.linalg.inv(T_world_cam))

    def add(self, timings: dict[str, float]) -> None:
        for k, v in timings.items():
            self.timings.setdefault(k, []).append(v)

    def score(self, truth: list[np.ndarray], obstacles: Sequence[ObstacleMsg]) -> None:
        """One frame's estimates against the true obstacle centres (world frame)."""
        if self.K is not None and self.size is not None and self.T_cam_world is not None:
            seen = in_image(truth, self.K, self.size, self.T_cam_world)
            self.out_of_view += len(truth) - sum(seen)
            truth = [c for c, s in zip(truth, seen, strict=True) if s]
        for e in truth_errors(truth, [np.asarray(o.center) for o in obstacles]):
            if e is None:
                self.missed += 1
            else:
                self.errors_m.append(e)

    def mark(self) -> None:
        """Start an episode: :meth:`figures` counts from here (the counters run on)."""
        lost = self.dropped + self.timeouts
        self._mark = (self.frames, lost, len(self.errors_m), self.missed, self.out_of_view)

    def figures(self) -> PerceptionFigures:
        """Frames, dropouts, mean error [mm], missed and out-of-view counts since :meth:`mark`."""
        f0, d0, e0, m0, o0 = self._mark
        errs = self.errors_m[e0:]
        err = 1e3 * float(np.mean(errs)) if errs else None
        lost = self.dropped + self.timeouts - d0
        return PerceptionFigures(
            self.frames - f0, lost, err, self.missed - m0, self.out_of_view - o0
        )


def world_balls(world: WorldState) -> list[BallMsg]:
    """Every ball of the simulated world (obstacles and others) as scene messages."""
    return [
        BallMsg(b.class_name, tuple(float(x) for x in b.center_world), float(b.radius))  # type: ignore[arg-type]
        for b in (*world.obstacles, *world.others)
    ]


def to_estimates(obstacles: list[ObstacleMsg] | tuple[ObstacleMsg, ...]) -> list[ObstacleEstimate]:
    """Wire obstacles -> the controller's estimates (stamp = the frame that last saw each)."""
    return [
        ObstacleEstimate(
            center_world=o.center,
            radius=o.radius,
            stamp_s=o.last_seen_s,
            sigma_m=o.sigma,
            velocity=o.velocity,
            track_id=o.track_id,
        )
        for o in obstacles
    ]
