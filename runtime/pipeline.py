"""One RGB-D frame -> obstacle estimates: detect, localise, to the world frame, gate, track.

:class:`PerceptionPipeline` is the renderer-free core of the deployed perception (used in
process by :mod:`vlink.runtime.perception` and by ``vlink perceive``)::

    rgb (H, W, 3) uint8 ──detector──> boxes (xyxy px), class, score
    depth (H, W) m  ──localize(method)──> c_cam (3,), r, Σ_cam          (per box)
    c_world = R c_cam + t,  Σ_world = R Σ_cam Rᵀ   with T_world_cam = [R t; 0 1]
    sigma = max(sqrt(trace(Σ_world) / 3), sigma_floor_m)   (isotropic [m]; the residual
            when no Σ; the floor covers the fit's systematic error, which Σ omits)
    gate + associate + track (vlink.runtime.tracking)  ──> obstacles (world frame)

Injected faults (``cfg.faults``: false detections, misclassification) act on the
detector's output, before localisation, so they go through the same gates as real ones.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vlink.detector import Detection, Detector
from vlink.errors import ConfigError
from vlink.localizer.api import localize
from vlink.localizer.kmeans import load_libraries
from vlink.localizer.types import to_world
from vlink.runtime.config import PipelineConfig
from vlink.runtime.protocol import ObstacleMsg
from vlink.runtime.sources.frame import Frame
from vlink.runtime.tracking import BallTracker, Candidate, depth_gap


@dataclass
class FrameResult:
    """What one frame gave: detections (after fault injection), candidates, timings [s]."""

    stamp_s: float
    detections: list[Detection]
    candidates: list[Candidate]
    timings: dict[str, float] = field(default_factory=dict)


def inject_faults(
    dets: list[Detection],
    cfg: PipelineConfig,
    hw: tuple[int, int],
    rng: np.random.Generator,
) -> list[Detection]:
    """Add false boxes of the obstacle class and relabel some non-obstacle detections.

    False boxes: Poisson(``false_per_frame``) squares of 8..60 px at uniform spots, score
    uniform in [0.5, 1]. Misclassification: each non-obstacle detection becomes the first
    obstacle class with probability ``misclass_frac``.
    """
    f = cfg.faults
    H, W = hw
    target = cfg.obstacle_classes[0]
    out = []
    for d in dets:
        if d.class_name not in cfg.obstacle_classes and rng.random() < f.misclass_frac:
            d = Detection(d.box_xyxy, d.score, -1, target)
        out.append(d)
    for _ in range(int(rng.poisson(f.false_per_frame)) if f.false_per_frame > 0 else 0):
        s = float(rng.uniform(8, 60))
        x, y = float(rng.uniform(0, W - s)), float(rng.uniform(0, H - s))
        out.append(
            Detection(np.array([x, y, x + s, y + s]), float(rng.uniform(0.5, 1)), -1, target)
        )
    return out


class PerceptionPipeline:
    """Detector + localiser + tracker. ``process`` one frame, then read ``obstacles(now)``.

    Args:
        detector: any :class:`~vlink.detector.Detector` (the deployed one: ``OnnxDetector``).
        cfg: the perception config (obstacle classes, method, tracking, faults).
        rng: generator of the injected faults.
    """

    def __init__(self, detector: Detector, cfg: PipelineConfig, rng: np.random.Generator):
        unknown = [c for c in cfg.obstacle_classes if c not in detector.class_names]
        if unknown:  # a typo would switch the avoidance off, silently
            raise ConfigError(
                f"obstacle_classes: {unknown} not among the model's "
                f"classes {list(detector.class_names)}"
            )
        self.detector, self.cfg, self.rng = detector, cfg, rng
        self.tracker = BallTracker(cfg.tracking, cfg.obstacle_classes)
        if any(m.startswith("kmeans") for m in (cfg.method, cfg.others_method)):
            load_libraries()  # not in the first frame's latency

    def reset(self) -> None:
        """Forget the tracks (their ids go on counting: none is reused in this process)."""
        self.tracker.reset()

    def restart(self) -> None:
        """Forget the tracks and number them from 0 again, as a new pipeline would."""
        self.tracker = BallTracker(self.cfg.tracking, self.cfg.obstacle_classes)

    def detect(self, frame: Frame) -> tuple[list[Detection], float]:
        """The detector's boxes in ``frame.rgb`` with the injected faults, and the detector's
        wall time [s]."""
        t0 = time.perf_counter()
        dets = self.detector(frame.rgb)
        t1 = time.perf_counter()
        return inject_faults(dets, self.cfg, frame.depth_m.shape, self.rng), t1 - t0

    def update(
        self,
        frame: Frame,
        dets: list[Detection],
        free_space: Callable[[np.ndarray, float], bool] | None = None,
    ) -> FrameResult:
        """Localise ``dets`` in ``frame.depth_m`` (camera ``frame.K``, pose
        ``frame.T_world_cam``) and track them at ``frame.stamp_s`` [s].

        ``free_space``: see :meth:`~vlink.runtime.tracking.BallTracker.update`.
        """
        t1 = time.perf_counter()
        depth_m, K = frame.depth_m, frame.K
        cands = []
        for d in dets:
            obstacle = d.class_name in self.cfg.obstacle_classes
            method = self.cfg.method if obstacle else self.cfg.others_method
            est = localize(depth_m, d.box_xyxy, K, method=method)
            if est is None:
                continue
            radius = est.radius
            gap = None if radius is None else depth_gap(depth_m, d.box_xyxy, est.center, radius)
            w = to_world(est, frame.T_world_cam)
            sigma = (
                float(np.sqrt(np.trace(w.cov) / 3)) if w.cov is not None else float(est.residual_m)
            )
            sigma = max(sigma, self.cfg.sigma_floor_m)
            cands.append(Candidate(w.center, radius, sigma, d.class_name, float(d.score), gap))
        t2 = time.perf_counter()
        self.tracker.update(frame.stamp_s, cands, free_space)
        t3 = time.perf_counter()
        timings = {"localize": t2 - t1, "track": t3 - t2}
        return FrameResult(frame.stamp_s, dets, cands, timings)

    def obstacles(self, now_s: float) -> list[ObstacleMsg]:
        """The confirmed obstacle tracks, sigma grown to ``now_s``, as wire messages."""
        out = []
        for t, sigma in self.tracker.obstacles(now_s):
            sigma = max(sigma, self.cfg.sigma_floor_m)
            score = max(t.class_votes.values()) / max(t.hits, 1)
            c = tuple(float(x) for x in t.center)
            v = tuple(float(x) for x in t.velocity)
            out.append(
                ObstacleMsg(
                    c,  # type: ignore[arg-type]
                    float(t.radius),
                    sigma,
                    t.class_name,
                    min(score, 1.0),
                    t.track_id,
                    t.last_s,
                    v,  # type: ignore[arg-type]
                )
            )
        return out
