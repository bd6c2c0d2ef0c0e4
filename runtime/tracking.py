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
3. Association (:func:`associate`): the assignment of candidates to tracks with the most
   pairs within their gate, ``max(assoc_gate_m, 3 sigma)``, and of those the least total
   centre distance (scipy's ``linear_sum_assignment``), over *all* ball classes (so a red
   ball misread as blue in one frame lands on the red ball's track).
4. Update: a Kalman filter per track (:func:`predict`, :func:`correct`), isotropic, so
   one 2x2 covariance ``[[P, P_cv], [P_cv, P_vv]]`` ([m^2], [m^2/s], [m^2/s^2]) serves all
   three axes. ``motion: static`` (default; the paper's obstacle stands still): the state is
   the centre c alone, ``P <- P + q dt``, ``K = P / (P + R)``, ``c <- c + K (z - c)``,
   ``P <- (1 - K) P``. ``motion: constant_velocity``: the state is (c, v), predicted by
   ``c <- c + v dt`` with white-acceleration noise of density ``q_a``
   (``Q = q_a [[dt^3/3, dt^2/2], [dt^2/2, dt]]`` on top of the static ``q dt``); a new
   track starts at rest with speed sigma ``init_speed_sigma_mps``. The static filter is the
   constant-velocity one with ``P_vv = q_a = 0``. The state is kept at the time of the
   track's last hit (``last_s``): association and the free-space check use it predicted to
   the frame, and an obstacle is reported at ``last_s`` with its velocity, which the
   controller extrapolates over the estimate's age. A track coasts at its velocity for at
   most ``max_coast_s`` (0.25 s, the controller's ``stale_after_s``) after its last hit and
   is held there after that, its covariance likewise: extrapolated further, a hidden still
   ball's few cm/s of velocity noise would carry its free-space check off the occluder (and
   forget it), and its growing gate would capture another ball. The radius is a running
   mean; the class is the score-weighted vote of all hits.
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
from typing import Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from vlink.config import Config
from vlink.errors import ConfigError, InputError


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
    motion: Literal["static", "constant_velocity"] = "static"
    accel_noise_m2ps3: float = Field(0.01, ge=0)
    init_speed_sigma_mps: float = Field(0.5, ge=0)
    max_coast_s: float = Field(0.25, ge=0)

    @field_validator("radius_range")
    @classmethod
    def _ordered(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not 0 < v[0] < v[1]:
            raise ConfigError("radius_range must be 0 < min < max")
        return v

    @model_validator(mode="after")
    def _a_box(self) -> TrackingConfig:
        # an inverted box gates every estimate out: the study ran blind without a word
        if not all(a < b for a, b in zip(self.workspace_min, self.workspace_max, strict=True)):
            raise ConfigError(
                f"workspace_min {list(self.workspace_min)} must be below workspace_max "
                f"{list(self.workspace_max)} on every axis"
            )
        return self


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
    """A ball followed over frames, its state at its last hit ``last_s``.

    ``center`` (3,) [m] and ``velocity`` (3,) [m/s], world frame; ``P`` is the isotropic
    variance of ``center`` [m^2], ``P_cv`` the centre-velocity covariance [m^2/s] and
    ``P_vv`` the velocity variance [m^2/s^2] (both 0 for the static model).
    """

    track_id: int
    center: np.ndarray
    P: float
    radius: float
    first_s: float
    last_s: float
    hits: int = 1
    misses: int = 0
    class_votes: dict[str, float] = field(default_factory=lambda: defaultdict(float))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    P_cv: float = 0.0
    P_vv: float = 0.0

    @property
    def class_name(self) -> str:
        return max(self.class_votes.items(), key=lambda kv: kv[1])[0]

    def confirmed(self, confirm_hits: int) -> bool:
        return self.hits >= confirm_hits

    def center_at(self, t_s: float, max_coast_s: float) -> np.ndarray:
        """(3,) centre predicted to ``t_s`` [s]: ``c + v min(t - last_s, max_coast_s)``."""
        return self.center + self.velocity * min(max(0.0, t_s - self.last_s), max_coast_s)


def predict(
    P: float, P_cv: float, P_vv: float, dt: float, cfg: TrackingConfig
) -> tuple[float, float, float]:
    """The covariance ``(P, P_cv, P_vv)`` predicted ``dt`` [s] ahead.

    ``F = [[1, τ], [0, 1]]``, ``P <- F P F^T + Q``, ``Q = q dt [[1, 0], [0, 0]] +
    q_a [[τ^3/3, τ^2/2], [τ^2/2, τ]]`` with ``τ = min(dt, max_coast_s)`` (the track coasts
    that long, then holds; ``q_a = 0`` for the static model).
    """
    qa = cfg.accel_noise_m2ps3 if cfg.motion == "constant_velocity" else 0.0
    tau = min(dt, cfg.max_coast_s)
    return (
        P + 2.0 * tau * P_cv + tau * tau * P_vv + cfg.process_noise_m2ps * dt + qa * tau**3 / 3.0,
        P_cv + tau * P_vv + qa * tau * tau / 2.0,
        P_vv + qa * tau,
    )


def correct(t: Track, z: np.ndarray, R: float, stamp_s: float, cfg: TrackingConfig) -> None:
    """Fold the measurement ``z`` (3,) [m] of variance ``R`` [m^2], taken at ``stamp_s``,
    into ``t``: predict to ``stamp_s``, then ``K = [P, P_cv] / (P + R)``, ``c <- c + K_0 y``,
    ``v <- v + K_1 y`` with ``y = z - c``, and ``P <- (I - K H) P``."""
    P, P_cv, P_vv = predict(t.P, t.P_cv, t.P_vv, max(0.0, stamp_s - t.last_s), cfg)
    c = t.center_at(stamp_s, cfg.max_coast_s)
    y = z - c
    S = P + R
    k0, k1 = P / S, P_cv / S
    t.center = c + k0 * y
    t.velocity = t.velocity + k1 * y
    t.P, t.P_cv, t.P_vv = (1.0 - k0) * P, (1.0 - k0) * P_cv, P_vv - k1 * P_cv
    t.last_s = stamp_s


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


def associate(dist: np.ndarray, gates: np.ndarray) -> list[tuple[int, int]]:
    """Pairs ``(candidate i, track j)``, each index at most once, with ``dist[i, j] <=
    gates[i, j]``: as many pairs as the gates allow, and of those the least total distance.

    Args:
        dist: shape (C, T), candidate-to-track centre distances [m].
        gates: shape (C, T), the largest distance at which each pair may associate [m].

    An infeasible pair costs more than all feasible ones together, so the optimal
    assignment (``scipy.optimize.linear_sum_assignment``) takes it only where nothing
    feasible is left; those are dropped. Where each candidate is within the gate of one
    track only, this is the greedy nearest-neighbour matching.
    """
    dist = np.asarray(dist, dtype=np.float64)
    gates = np.asarray(gates, dtype=np.float64)
    if dist.shape != gates.shape or dist.ndim != 2:
        raise InputError(f"dist {dist.shape} and gates {gates.shape} must be one (C, T) shape")
    if dist.size == 0:
        return []
    from scipy.optimize import linear_sum_assignment  # 0.3-0.5 s of import: on first use

    ok = dist <= gates
    big = 1.0 + float(dist[ok].sum()) if ok.any() else 1.0
    rows, cols = linear_sum_assignment(np.where(ok, dist, big))
    return sorted((int(i), int(j)) for i, j in zip(rows, cols, strict=True) if ok[i, j])


class BallTracker:
    """Tracks of balls from per-frame candidates (see the module docstring)."""

    def __init__(self, cfg: TrackingConfig, obstacle_classes: tuple[str, ...]) -> None:
        self.cfg = cfg
        self.obstacle_classes = tuple(obstacle_classes)
        self.tracks: list[Track] = []
        self.rejected: dict[str, int] = defaultdict(int)
        self._next_id = 0

    def reset(self) -> None:
        self.tracks.clear()
        self.rejected.clear()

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
        good = []
        for c in candidates:
            why = gate(c, cfg)
            if why:
                self.rejected[why] += 1
            else:
                good.append(c)
        good = dedupe(good)
        # every track's centre and variance predicted to this frame
        ahead = [t.center_at(stamp_s, cfg.max_coast_s) for t in self.tracks]
        P_ahead = [
            predict(t.P, t.P_cv, t.P_vv, max(0.0, stamp_s - t.last_s), cfg)[0] for t in self.tracks
        ]
        dist = np.array(
            [[float(np.linalg.norm(c.center_world - a)) for a in ahead] for c in good]
        ).reshape(len(good), len(self.tracks))  # (candidates, tracks) [m]
        gates = np.array(
            [[max(cfg.assoc_gate_m, 3.0 * np.sqrt(P + c.sigma**2)) for P in P_ahead] for c in good]
        ).reshape(dist.shape)
        used_c: set[int] = set()
        used_t: set[int] = set()
        for i, j in associate(dist, gates):
            t, c = self.tracks[j], good[i]
            used_c.add(i)
            used_t.add(j)
            correct(t, np.asarray(c.center_world, dtype=np.float64), max(c.sigma, 1e-4) ** 2,
                    stamp_s, cfg)  # fmt: skip
            t.radius += (float(c.radius) - t.radius) / (t.hits + 1)
            t.hits += 1
            t.misses = 0
            t.class_votes[c.class_name] += c.score
        keep = []
        for j, t in enumerate(self.tracks):
            if j not in used_t:
                if not t.confirmed(cfg.confirm_hits):
                    continue
                seen_through = free_space is None or free_space(ahead[j], t.radius)
                t.misses = t.misses + 1 if seen_through else 0
                if t.misses >= cfg.forget_misses:
                    continue
            keep.append(t)
        moving = cfg.motion == "constant_velocity"
        for i, c in enumerate(good):
            if i not in used_c:
                t = Track(
                    self._next_id,
                    np.asarray(c.center_world, dtype=np.float64).copy(),
                    max(c.sigma, 1e-4) ** 2,
                    float(c.radius),
                    stamp_s,
                    stamp_s,
                    P_vv=cfg.init_speed_sigma_mps**2 if moving else 0.0,
                )
                t.class_votes[c.class_name] += c.score
                self._next_id += 1
                keep.append(t)
        self.tracks = self._merge(keep, stamp_s)
        return self.tracks

    def _merge(self, tracks: list[Track], now_s: float) -> list[Track]:
        """Fold a track into an older one whose centre, both predicted to ``now_s``, is
        closer than ``max(r1, r2)`` (the same ball). The older keeps its id, age and votes
        (summed) and takes the state (centre, velocity, covariance, ``last_s``) of the newer
        where that was measured later, so a merged track is never fresher than its centre
        (measured in the same frame, the older, with its history, keeps its own)."""
        coast = self.cfg.max_coast_s
        out: list[Track] = []
        for t in sorted(tracks, key=lambda t: (t.first_s, t.track_id)):
            for o in out:
                gap = np.linalg.norm(t.center_at(now_s, coast) - o.center_at(now_s, coast))
                if gap < max(t.radius, o.radius):
                    for k, v in t.class_votes.items():
                        o.class_votes[k] += v
                    o.hits += t.hits
                    if t.last_s > o.last_s:
                        o.center, o.velocity, o.last_s = t.center, t.velocity, t.last_s
                        o.P, o.P_cv, o.P_vv = t.P, t.P_cv, t.P_vv
                    break
            else:
                out.append(t)
        return out

    def obstacles(self, now_s: float) -> list[tuple[Track, float]]:
        """Confirmed obstacle-class tracks and their reported sigma [m] at ``now_s``:
        the centre's standard deviation predicted to ``now_s``, plus ``sigma_growth_mps``
        times the age of the last hit."""
        out = []
        for t in self.tracks:
            if t.confirmed(self.cfg.confirm_hits) and t.class_name in self.obstacle_classes:
                age = max(0.0, now_s - t.last_s)
                P = predict(t.P, t.P_cv, t.P_vv, age, self.cfg)[0]
                out.append((t, float(np.sqrt(P)) + self.cfg.sigma_growth_mps * age))
        return out
