"""Plausibility gating and track association of ball detections over frames.

A detector makes two kinds of mistakes that matter to the controller: a *false detection*
(a box where no ball is, or a red ball called blue) and a *miss* (no box on a ball, e.g.
when the arm hides it). :class:`BallTracker` turns per-frame candidates into confirmed,
persistent obstacle tracks:

1. Gating (:func:`gate`): a candidate must have a score >= ``min_score``, a fitted radius in
   ``radius_range``, a centre inside the workspace box, and a depth-consistent fit (the
   depth at the box centre is the ball's front surface, ``z_c - r``; :func:`depth_gap`).
2. Duplicates: two solid balls' centres are at least ``r1 + r2`` apart, so candidates (and
   tracks) closer than ``max(r1, r2)`` are the same ball (the detector's NMS can leave two
   boxes on one ball): the lower-scored candidate, the younger track, is dropped
   (:func:`dedupe`).
3. Association: greedy nearest-neighbour on the centre distance, gated at
   ``max(assoc_gate_m, 3 sigma)``, over *all* ball classes (so a red ball misread as blue
   in one frame lands on the red ball's track).
4. Update: a static-position Kalman filter per track, ``P <- P + q dt``,
   ``K = P / (P + R)``, ``c <- c + K (z - c)``, ``P <- (1 - K) P`` (isotropic, [m^2]);
   the radius is a running mean; the class is the score-weighted vote of all hits.
5. Life cycle: a track is *confirmed* after ``confirm_hits`` hits; a tentative track dies at
   its first miss. A confirmed one is forgotten only on evidence that its ball is gone:
   ``forget_misses`` frames in a row in which it was missed although the camera could see
   through where it was (``free_space(center, radius)``, e.g. the depth at its projection
   lies behind its centre; :func:`sees_through`). A ball hidden by the arm, or missed by the
   detector while its depth is still there, is kept: forgetting a real obstacle is the
   dangerous mistake. Obstacles are the confirmed tracks whose voted class is an obstacle
   class; their reported sigma grows with the age of the last hit by ``sigma_growth_mps``,
   and their stamp stays the time of the last hit, so a held track turns stale for the
   controller (its ``stale_policy`` decides, docs/runtime.md).

Several balls of the obstacle class give several tracks, hence several obstacles (the
controller attaches a virtual chain to each).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pydantic import Field, field_validator

from vlink.config import Config


class TrackingConfig(Config):
    """Gating and tracking parameters (every distance in metres, time in seconds)."""

    min_score: float = Field(0.3, ge=0.0, le=1.0)
    radius_range: tuple[float, float] = (0.015, 0.12)
    workspace_min: tuple[float, float, float] = (-0.2, -1.0, -0.2)
    workspace_max: tuple[float, float, float] = (1.6, 1.0, 1.2)
    depth_tol_m: float = Field(0.04, gt=0)
    assoc_gate_m: float = Field(0.08, gt=0)
    confirm_hits: int = Field(2, ge=1)
    forget_misses: int = Field(15, ge=1)
    process_noise_m2ps: float = Field(1e-5, ge=0)
    sigma_growth_mps: float = Field(0.02, ge=0)

    @field_validator("radius_range")
    @classmethod
    def _ordered(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not 0 < v[0] < v[1]:
            raise ValueError("radius_range must be 0 < min < max")
        return v


@dataclass(frozen=True)
class Candidate:
    """One localised detection in the world frame.

    ``center_world`` (3,) [m]; ``radius`` [m] or None; ``sigma`` isotropic std [m];
    ``depth_gap_m``: measured front-surface depth minus ``z_c - r`` [m] (None: not checked).
    """

    center_world: np.ndarray
    radius: float | None
    sigma: float
    class_name: str
    score: float
    depth_gap_m: float | None = None


@dataclass
class Track:
    """A ball followed over frames; ``P`` is the isotropic variance of ``center`` [m^2]."""

    track_id: int
    center: np.ndarray
    P: float
    radius: float
    first_s: float
    last_s: float
    hits: int = 1
    misses: int = 0
    class_votes: dict[str, float] = field(default_factory=lambda: defaultdict(float))

    @property
    def class_name(self) -> str:
        return max(self.class_votes.items(), key=lambda kv: kv[1])[0]

    def confirmed(self, confirm_hits: int) -> bool:
        return self.hits >= confirm_hits


def depth_gap(
    depth_m: np.ndarray, box_xyxy: np.ndarray, center_cam: np.ndarray, radius: float
) -> float | None:
    """Median valid depth in the central 3x3..9x9 pixels of the box minus ``z_c - r`` [m].

    A ball's centre lies ``r`` behind its front surface, so for a true ball the gap is
    about 0 (plus noise); a fit on the table or a wall behind the box leaves a large gap.
    None when no valid depth pixel is there.
    """
    H, W = depth_m.shape
    cu, cv = (box_xyxy[0] + box_xyxy[2]) / 2, (box_xyxy[1] + box_xyxy[3]) / 2
    h = int(np.clip(min(box_xyxy[2] - box_xyxy[0], box_xyxy[3] - box_xyxy[1]) / 6, 1, 4))
    u0, v0 = int(np.clip(cu - h, 0, W - 1)), int(np.clip(cv - h, 0, H - 1))
    win = depth_m[v0 : int(np.clip(cv + h + 1, 1, H)), u0 : int(np.clip(cu + h + 1, 1, W))]
    z = win[np.isfinite(win) & (win > 0)]
    if z.size == 0:
        return None
    return float(np.median(z) - (center_cam[2] - radius))


def sees_through(
    depth_m: np.ndarray, K: np.ndarray, T_cam_world: np.ndarray, center_world: np.ndarray
) -> bool:
    """Whether the depth at ``center_world``'s projection lies behind it (free space there).

    Median of the valid depth in the 5x5 pixels round the projection, compared with the
    centre's depth ``z_c``: a ball still there shows its front surface ``z_c - r < z_c``, an
    occluder in front shows less; only depth beyond ``z_c`` proves the ball is gone. A point
    outside the image or behind the camera proves nothing (False).
    """
    p_cam = T_cam_world[:3, :3] @ center_world + T_cam_world[:3, 3]
    if p_cam[2] <= 0:
        return False
    u = K[0, 0] * p_cam[0] / p_cam[2] + K[0, 2]
    v = K[1, 1] * p_cam[1] / p_cam[2] + K[1, 2]
    H, W = depth_m.shape
    ui, vi = round(u), round(v)
    if not (0 <= ui < W and 0 <= vi < H):
        return False
    win = depth_m[max(vi - 2, 0) : vi + 3, max(ui - 2, 0) : ui + 3]
    z = win[np.isfinite(win) & (win > 0)]
    return bool(z.size > 0 and np.median(z) > p_cam[2])


def dedupe(cands: list[Candidate]) -> list[Candidate]:
    """Drop candidates within ``max(r1, r2)`` of a higher-scored one (the same ball)."""
    keep: list[Candidate] = []
    for c in sorted(cands, key=lambda c: -c.score):
        r = c.radius or 0.0
        if all(
            np.linalg.norm(c.center_world - k.center_world) >= max(r, k.radius or 0.0) for k in keep
        ):
            keep.append(c)
    return keep


def gate(c: Candidate, cfg: TrackingConfig) -> str:
    """Empty string when ``c`` is plausible, else the reason it is rejected."""
    if c.score < cfg.min_score:
        return "score"
    if c.radius is None or not cfg.radius_range[0] <= c.radius <= cfg.radius_range[1]:
        return "radius"
    p = np.asarray(c.center_world)
    if not (
        np.all(np.isfinite(p)) and np.all(p >= cfg.workspace_min) and np.all(p <= cfg.workspace_max)
    ):
        return "workspace"
    if c.depth_gap_m is not None and abs(c.depth_gap_m) > cfg.depth_tol_m:
        return "depth"
    return ""


class BallTracker:
    """Tracks of balls from per-frame candidates (see the module docstring)."""

    def __init__(self, cfg: TrackingConfig, obstacle_classes: tuple[str, ...]) -> None:
        self.cfg = cfg
        self.obstacle_classes = tuple(obstacle_classes)
        self.tracks: list[Track] = []
        self.rejected: dict[str, int] = defaultdict(int)
        self._next_id = 0
        self._last_s: float | None = None

    def reset(self) -> None:
        self.tracks.clear()
        self.rejected.clear()
        self._last_s = None

    def update(
        self,
        stamp_s: float,
        candidates: list[Candidate],
        free_space: Callable[[np.ndarray, float], bool] | None = None,
    ) -> list[Track]:
        """Fold one processed frame (taken at ``stamp_s``) into the tracks; return them.

        ``free_space(center_world, radius)``: whether this frame shows free space where a
        missed track's ball was (None: every miss counts as seen through).
        """
        cfg = self.cfg
        dt = 0.0 if self._last_s is None else max(0.0, stamp_s - self._last_s)
        self._last_s = stamp_s
        good = []
        for c in candidates:
            why = gate(c, cfg)
            if why:
                self.rejected[why] += 1
            else:
                good.append(c)
        good = dedupe(good)
        for t in self.tracks:
            t.P += cfg.process_noise_m2ps * dt
        pairs = sorted(
            (float(np.linalg.norm(c.center_world - t.center)), i, j)
            for i, c in enumerate(good)
            for j, t in enumerate(self.tracks)
        )
        used_c: set[int] = set()
        used_t: set[int] = set()
        for dist, i, j in pairs:
            if i in used_c or j in used_t:
                continue
            t, c = self.tracks[j], good[i]
            if dist > max(cfg.assoc_gate_m, 3.0 * np.sqrt(t.P + c.sigma**2)):
                continue
            used_c.add(i)
            used_t.add(j)
            R = max(c.sigma, 1e-4) ** 2
            K = t.P / (t.P + R)
            t.center = t.center + K * (c.center_world - t.center)
            t.P = (1.0 - K) * t.P
            t.radius += (float(c.radius) - t.radius) / (t.hits + 1)
            t.hits += 1
            t.misses = 0
            t.last_s = stamp_s
            t.class_votes[c.class_name] += c.score
        keep = []
        for j, t in enumerate(self.tracks):
            if j not in used_t:
                if not t.confirmed(cfg.confirm_hits):
                    continue
                seen_through = free_space is None or free_space(t.center, t.radius)
                t.misses = t.misses + 1 if seen_through else 0
                if t.misses >= cfg.forget_misses:
                    continue
            keep.append(t)
        for i, c in enumerate(good):
            if i not in used_c:
                t = Track(
                    self._next_id,
                    np.asarray(c.center_world, dtype=np.float64).copy(),
                    max(c.sigma, 1e-4) ** 2,
                    float(c.radius),
                    stamp_s,
                    stamp_s,
                )
                t.class_votes[c.class_name] += c.score
                self._next_id += 1
                keep.append(t)
        self.tracks = self._merge(keep)
        return self.tracks

    def _merge(self, tracks: list[Track]) -> list[Track]:
        """Fold a track into an older one closer than ``max(r1, r2)`` (the same ball)."""
        out: list[Track] = []
        for t in sorted(tracks, key=lambda t: (t.first_s, t.track_id)):
            for o in out:
                if np.linalg.norm(t.center - o.center) < max(t.radius, o.radius):
                    for k, v in t.class_votes.items():
                        o.class_votes[k] += v
                    o.hits += t.hits
                    o.last_s = max(o.last_s, t.last_s)
                    break
            else:
                out.append(t)
        return out

    def obstacles(self, now_s: float) -> list[tuple[Track, float]]:
        """Confirmed obstacle-class tracks and their reported sigma [m] at ``now_s``."""
        out = []
        for t in self.tracks:
            if t.confirmed(self.cfg.confirm_hits) and t.class_name in self.obstacle_classes:
                age = max(0.0, now_s - t.last_s)
                out.append((t, float(np.sqrt(t.P)) + self.cfg.sigma_growth_mps * age))
        return out
