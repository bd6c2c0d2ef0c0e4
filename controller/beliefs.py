"""What the shared controller believes of the obstacles: estimates aged, extrapolated and
inflated, broken ones replaced by the last good one of their track.

An estimate of age a (``t`` − its stamp) is believed at c + v min(a, a_max)
(``whole_arm.max_extrapolation_s``), with a margin that grows with its age,
u = k_σ σ + (σ_v + η |v|) a (``sigma_gain``, ``age_speed``, ``speed_uncertainty``). A
*stale* one (a > ``stale_after_s``: occluded, or a late perception) is believed anywhere
between where it was last seen and where its velocity takes it: the sphere round the
midpoint of that segment, its half-length added to u. u is capped at ``max_inflation_m``. A
broken estimate (a non-finite centre or stamp) is replaced by the last good one of the same
key, which then ages; a key never seen well is ignored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from vlink.controller.clearance import Balls
from vlink.controller.config import ControllerConfig
from vlink.controller.perception import ObstacleEstimate
from vlink.controller.shaping import norm3

F64 = NDArray[np.float64]
Obstacles = dict[int, tuple[F64, F64]]  # key -> (p_obs (3,) [m], v_obs (3,) [m/s])


@dataclass
class Beliefs:
    """One step's beliefs: ``obs`` by key (centre, velocity); whether a stale one is within
    2d of the tool (``stale_near``) and where those were seen and are believed (``stale``);
    the same obstacles as :class:`Balls` for the whole-arm protection."""

    obs: Obstacles
    stale_near: bool
    stale: list[F64] = field(default_factory=list)
    balls: Balls = field(default_factory=Balls.empty)


class ObstacleBook:
    """The estimates' last good values by key, and :meth:`believe` (module docstring)."""

    def __init__(self, cfg: ControllerConfig) -> None:
        self.cfg = cfg
        self.last_good: dict[int, ObstacleEstimate] = {}

    def reset(self) -> None:
        self.last_good = {}

    def believe(self, obstacles: list[ObstacleEstimate], t: float, p: F64) -> Beliefs:
        """The beliefs at sim time ``t`` [s] with the tool at ``p`` (3,) [m]."""
        out: Obstacles = {}
        stale_near = False
        stale: list[F64] = []
        wa, d = self.cfg.whole_arm, self.cfg.threshold_m
        rows: list[tuple[F64, float, F64, float]] = []
        for i, raw in enumerate(obstacles):
            key = raw.track_id if raw.track_id is not None else i
            est = self.good(key, raw)
            if est is None:
                continue
            c = np.asarray(est.center_world, dtype=np.float64)
            vel = np.asarray(est.velocity, dtype=np.float64)
            if vel.shape != (3,) or not np.all(np.isfinite(vel)):
                vel = np.zeros(3)
            age = max(t - est.stamp_s, 0.0)
            c_now = c + vel * min(age, wa.max_extrapolation_s)
            sigma = float(est.sigma_m) if math.isfinite(est.sigma_m) else 0.0
            infl = wa.sigma_gain * sigma + (wa.age_speed + wa.speed_uncertainty * norm3(vel)) * age
            if t - est.stamp_s > self.cfg.stale_after_s:
                if min(norm3(c_now - p), norm3(c - p)) < 2.0 * d:
                    stale_near = True
                    stale.extend((c, c_now))
                half = 0.5 * (c_now - c)
                c_now, infl = c + half, infl + norm3(half)
            out[key] = (c_now, vel)
            r = est.radius
            known = r is not None and math.isfinite(r) and r > 0
            radius = float(r) if known else wa.unknown_radius_m
            rows.append((c_now, radius, vel, min(infl, wa.max_inflation_m)))
        if not rows:
            return Beliefs(out, stale_near, stale)
        balls = Balls(
            np.array([r[0] for r in rows]), np.array([r[1] for r in rows]),
            np.array([r[2] for r in rows]), np.array([r[3] for r in rows]),
        )  # fmt: skip
        return Beliefs(out, stale_near, stale, balls)

    def good(self, key: int, est: ObstacleEstimate) -> ObstacleEstimate | None:
        """``est`` where its centre and stamp are finite, else the last good one of ``key``."""
        c = np.asarray(est.center_world, dtype=np.float64)
        stamp = est.stamp_s
        ok = c.shape == (3,) and bool(np.all(np.isfinite(c)))
        ok = ok and isinstance(stamp, int | float) and math.isfinite(stamp)
        if ok:
            self.last_good[key] = est
            return est
        return self.last_good.get(key)
