"""A human-operator model for simulated studies: a person at a master device who sees the
arm only through 2-D camera screens (the paper's Fig. 8).

What the paper says its people did, and how the model does it:

- *2-D screens, poor depth judgement* (Sec. 5.1, 6): the operator's belief of the ball's
  centre is the true one plus an error drawn once per trial, e = σ_depth z_d ĝ +
  σ_lat z_l (z ~ N(0, 1), z_l ~ N(0, I₃)), with ĝ the global camera's viewing axis (it looks
  back at the arm along −x: its depth is the ball's offset across the paper's paths, the
  one a detour depends on).
- *The ball is not visible in the hand-eye cameras at the start* (Sec. 4.2): until the tool
  comes within ``view_range_m`` (horizontally) of the ball, the belief is the global
  camera's; from then on the hand-eye cameras halve the depth error (still no stereo).
- *Skilled operators hit it too*: σ_depth is a parameter per skill group, calibrated
  (:mod:`vlink.userstudy.calibrate`) on the paper's collision figures without the algorithm.

From the motor-control literature:

- *Minimum-jerk sub-movements* (Flash & Hogan 1985; Meyer et al. 1988): the hand moves in
  discrete sub-movements; each covers ``submove_fraction`` of the remaining distance A to
  its via-point (the goal, or a detour point), open loop, with the minimum-jerk speed
  profile v(τ) = (A/T) 30 s² (1 − s)², s = τ/T, in a direction perturbed by motor noise
  (angle N(0, ``heading_noise``²) about the vertical, amplitude × (1 + N(0, heading_noise²))).
- *Fitts's law* (Shannon form, MacKenzie 1992): T = a + b log2(A / W + 1), W =
  ``target_width_m`` (the goal's tolerance), b per skill group.
- *Slowing under uncertainty* (the steering law, Accot & Zhai 1997: time grows as the
  tunnel narrows): a sub-movement that starts within ``caution_m`` of the believed ball's
  surface takes ``caution_slowdown`` times as long.
- *Reaction delay and checking*: each sub-movement is planned from the tool position seen
  ``reaction_delay_s`` earlier, after a dwell (looking at the screens) of ``dwell_s`` per
  group times a log-normal factor (σ 0.3).
- ``time_scale`` multiplies a, b and the dwell: the one temporal constant calibrated on the
  paper's 50.64 s.

Without the algorithm the operator detours round its belief, keeping ``margin_m`` (plus
the ball's and the tool's radii) to it, on the side the straight line already passes,
like the scripted ``careful`` operator. With the algorithm and ``trust_avoidance`` the
operator knows the arm cannot hit the ball (the paper's participants did, Sec. 5.3):
it heads "roughly in the direction of the target" (Sec. 5.1) with no detour and no
caution slowdown. Nothing of the with-condition is calibrated.

Velocities [m/s] in the world frame; the rendered force is recorded, not obeyed.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vlink.controller.perception import BallState
from vlink.errors import InputError
from vlink.study.operators import SimulatedHand
from vlink.userstudy.config import HumanModelConfig

F64 = NDArray[np.float64]

#: the global camera's viewing axis (world): it looks back at the arm across the table
GLOBAL_VIEW_AXIS = np.array([1.0, 0.0, 0.0])
#: how much the hand-eye cameras shrink the depth error once the ball is in their view
HAND_EYE_FACTOR = 0.5


def min_jerk_speed(s: float) -> float:
    """The minimum-jerk speed profile normalised to unit distance and duration:
    30 s² (1 − s)², which integrates to 1 over s in [0, 1]."""
    return 30.0 * s * s * (1.0 - s) ** 2 if 0.0 <= s <= 1.0 else 0.0


def fitts_time(a: float, b: float, amplitude: float, width: float) -> float:
    """Fitts's law, Shannon form: a + b log2(A / W + 1) [s]."""
    return a + b * float(np.log2(amplitude / width + 1.0))


class HumanOperator(SimulatedHand):
    """The model of the module docstring behind :class:`vlink.controller.protocols.Operator`.

    Args:
        goal: (3,) goal point [m].
        obstacles: the scene's balls (the operator's belief is drawn from them).
        skill: ``"skilled"`` or ``"non-skilled"``.
        cfg: the model's parameters.
        avoidance: whether the shared controller's avoidance is on (the condition).
        rng: seeded generator (belief error, motor noise, dwell).
        tool_radius: the tool's radius [m].
    """

    def __init__(
        self,
        goal: ArrayLike,
        obstacles: tuple[BallState, ...],
        skill: str,
        cfg: HumanModelConfig,
        avoidance: bool,
        rng: np.random.Generator,
        tool_radius: float = 0.025,
    ) -> None:
        if skill not in ("skilled", "non-skilled"):
            raise InputError(f"unknown skill group {skill!r}; choose skilled or non-skilled")
        self.goal = np.asarray(goal, dtype=np.float64)
        self.cfg, self.skill, self.rng = cfg, skill, rng
        self.trusting = avoidance and cfg.trust_avoidance
        sd = cfg.depth_sigma_m[skill]
        self.balls = obstacles
        self.errors = [
            sd * rng.normal() * GLOBAL_VIEW_AXIS + cfg.lateral_sigma_m * rng.normal(size=3)
            for _ in obstacles
        ]
        self.in_view = [False] * len(obstacles)
        self.clearance = cfg.margin_m + tool_radius
        s = cfg.time_scale
        self.a, self.b = s * cfg.fitts_a_s, s * cfg.fitts_b_s[skill]
        self.dwell = s * cfg.dwell_s[skill]
        self._seen: deque[tuple[float, F64]] = deque()
        self._twist = np.zeros(6)
        self._move: tuple[float, float, F64] | None = None  # (t0, T, displacement (3,))
        self._next_plan = self.dwell * float(rng.lognormal(0.0, 0.3))
        self.force = np.zeros(3)
        self.peak_force = 0.0
        self.submovements = 0
        self.waypoint: F64 | None = None

    # -- the operator's loop --------------------------------------------------------------
    def beliefs(self) -> list[tuple[F64, float]]:
        """The believed (centre (3,) [m], radius [m]) of each ball now."""
        out = []
        for i, b in enumerate(self.balls):
            f = HAND_EYE_FACTOR if self.in_view[i] else 1.0
            out.append((b.center_world + f * self.errors[i], float(b.radius)))
        return out

    def observe(self, t: float, p_tool: ArrayLike) -> None:
        """See the tool at ``p_tool`` (3,) [m] at time ``t`` [s]; run the sub-movement in
        progress, or plan the next one from what was seen ``reaction_delay_s`` ago."""
        p_now = np.asarray(p_tool, dtype=np.float64)
        self._seen.append((t, p_now.copy()))
        while len(self._seen) > 1 and self._seen[1][0] <= t - self.cfg.reaction_delay_s + 1e-12:
            self._seen.popleft()
        for i, b in enumerate(self.balls):
            if np.linalg.norm((p_now - b.center_world)[:2]) < self.cfg.view_range_m:
                self.in_view[i] = True
        if self._move is not None:
            t0, T, disp = self._move
            s = (t - t0) / T
            if s < 1.0:
                self._twist[:3] = disp * min_jerk_speed(s) / T
                return
            self._move = None
            self._twist[:] = 0.0
            self._next_plan = t + self.dwell * float(self.rng.lognormal(0.0, 0.3))
        if t + 1e-12 >= self._next_plan:
            self._plan(t, self._seen[0][1])

    def _plan(self, t: float, p: F64) -> None:
        target, near = (self.goal, False) if self.trusting else self._detour(p)
        e = target - p
        dist = float(np.linalg.norm(e))
        to_goal = float(np.linalg.norm(self.goal - p))
        if to_goal < 0.5 * self.cfg.target_width_m or dist < 1e-6:
            self._next_plan = t + self.dwell
            return
        # the last sub-movement aims at the goal itself, the others cover a fraction
        frac = 1.0 if dist < 2 * self.cfg.target_width_m else self.cfg.submove_fraction
        amp = frac * dist
        sigma = self.cfg.heading_noise
        ang = self.rng.normal(0.0, sigma)
        c, s = np.cos(ang), np.sin(ang)
        u = e / dist
        u = np.array([c * u[0] - s * u[1], s * u[0] + c * u[1], u[2]])
        amp *= max(0.2, 1.0 + self.rng.normal(0.0, sigma))
        T = fitts_time(self.a, self.b, amp, self.cfg.target_width_m)
        if near:
            T *= self.cfg.caution_slowdown
        T = max(T, 1.875 * amp / self.cfg.max_speed)  # the peak speed stays under max_speed
        self._move = (t, T, amp * u)
        self.submovements += 1

    def _detour(self, p: F64) -> tuple[F64, bool]:
        """The via-point (3,) towards which to move, and whether ``p`` is within
        ``caution_m`` of a believed ball's surface."""
        near = False
        for c, r in self.beliefs():
            clear = r + self.clearance
            if np.linalg.norm(p - c) - r < self.cfg.caution_m + self.clearance:
                near = True
            seg = self.goal - p
            L = float(np.linalg.norm(seg))
            if L < 1e-9:
                continue
            s = float(np.clip((c - p) @ seg / (L * L), 0.0, 1.0))
            off = p + s * seg - c
            if np.linalg.norm(off) >= clear or s >= 1.0:
                continue
            off[2] = 0.0  # a detour sideways, in the horizontal plane
            if np.linalg.norm(off) < 1e-6:
                off = np.cross([0.0, 0.0, 1.0], seg)
                off[2] = 0.0
            off /= np.linalg.norm(off)
            self.waypoint = c + 1.25 * clear * off
            self.waypoint[2] = p[2]
            return self.waypoint, near
        self.waypoint = None
        return self.goal, near
