"""Scripted operators: simulated people behind :class:`vlink.controller.protocols.Operator`.

:class:`SimulatedOperator` is a master device that also *sees* the tool (the camera
screens of the paper's Fig. 8) through :meth:`SimulatedOperator.observe`.

Operators (velocities [m/s], world frame):

- ``direct`` heads at the goal, as the paper's operators did with the algorithm on
  (Fig. 9a): v = min(speed, k_a |e|) ê, e = goal − p̃, where p̃ is the tool position it
  saw ``reaction_delay_s`` ago, and ê is perturbed by a smooth heading noise (an
  Ornstein-Uhlenbeck process, std ``heading_noise`` rad, correlation time ``noise_tau_s``:
  one angle about the vertical and 0.3 of a second one about the horizontal normal).
- ``careful`` does the same but detours round its own noisy guess of the obstacle
  (centre + N(0, ``guess_sigma_m``²), drawn once per episode): while the straight line to
  the goal passes closer than r + ``careful_margin_m`` + tool radius to the guess, it heads
  for a waypoint beside the guess on the side the line already passes, and it slows to
  ``careful_speed_factor`` near it, as an operator without the algorithm must.

The simulated hand is stiff: the rendered force is recorded (peak, impulse), not obeyed.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vlink.controller.perception import BallState
from vlink.controller.protocols import MasterReading
from vlink.errors import InputError
from vlink.study.config import OperatorConfig

F64 = NDArray[np.float64]


class SimulatedHand:
    """The master side of a simulated person: the handle moves as the operator decides
    (``_twist`` (6,), set by the operator's own loop) and is stiff to the rendered force,
    which is recorded (``force``, ``peak_force`` [N]), not obeyed."""

    _twist: F64
    force: F64
    peak_force: float

    def connect(self) -> None:
        """Nothing to open: the operator is simulated."""

    def close(self) -> None:
        """Nothing to release."""

    @property
    def connected(self) -> bool:
        return True

    def read(self, t: float) -> MasterReading:
        return MasterReading(self._twist.copy())

    def read_twist(self, t: float) -> F64:
        """The twist part of :meth:`read` (6,): linear [m/s], angular [rad/s]."""
        return self._twist.copy()

    def apply_force(self, force: F64) -> None:
        self.force = np.asarray(force, dtype=np.float64)
        self.peak_force = max(self.peak_force, float(np.linalg.norm(self.force)))


class SimulatedOperator(SimulatedHand):
    """An operator model behind :class:`MasterDevice` (see the module docstring).

    Args:
        kind: ``"direct"`` or ``"careful"``.
        goal: (3,) goal point [m].
        cfg: operator parameters.
        rng: seeded generator (heading noise, the careful operator's guess).
        obstacles: the obstacles (the careful operator guesses where they are).
        tool_radius: the tool's radius [m] (the careful operator keeps it clear).
    """

    def __init__(
        self,
        kind: str,
        goal: ArrayLike,
        cfg: OperatorConfig,
        rng: np.random.Generator,
        obstacles: tuple[BallState, ...] = (),
        tool_radius: float = 0.025,
    ) -> None:
        if kind not in ("direct", "careful"):
            raise InputError(f"unknown operator {kind!r}; choose direct or careful")
        self.kind, self.cfg, self.rng = kind, cfg, rng
        self.goal = np.asarray(goal, dtype=np.float64)
        self.guesses = [
            (b.center_world + rng.normal(0.0, cfg.guess_sigma_m, 3), b.radius) for b in obstacles
        ]
        self.clearance = cfg.careful_margin_m + tool_radius
        self._seen: deque[tuple[float, F64]] = deque()
        self._noise = np.zeros(2)
        self._twist = np.zeros(6)
        self._next_t = 0.0
        self.force = np.zeros(3)
        self.peak_force = 0.0
        self.waypoint: F64 | None = None

    # -- the operator's loop -------------------------------------------------------------
    def observe(self, t: float, p_tool: ArrayLike) -> None:
        """See the tool at ``p_tool`` (3,) [m] at time ``t`` and, at the operator's rate,
        decide the next command from what was seen ``reaction_delay_s`` ago."""
        self._seen.append((t, np.asarray(p_tool, dtype=np.float64).copy()))
        if t + 1e-12 < self._next_t:
            return
        dt = 1.0 / self.cfg.rate_hz
        self._next_t = t + dt
        delay = self.cfg.reaction_delay_s
        while len(self._seen) > 1 and self._seen[1][0] <= t - delay + 1e-12:
            self._seen.popleft()
        p = self._seen[0][1]
        self._twist = np.concatenate([self._velocity(p, dt), np.zeros(3)])

    def _velocity(self, p: F64, dt: float) -> F64:
        cfg = self.cfg
        tau, sig = cfg.noise_tau_s, cfg.heading_noise
        self._noise += -self._noise * (dt / tau) + sig * np.sqrt(2 * dt / tau) * self.rng.normal(
            size=2
        )
        target, speed = self.goal, cfg.speed
        if self.kind == "careful":
            target, near = self._detour(p)
            if near:
                speed *= cfg.careful_speed_factor
        e = target - p
        dist = float(np.linalg.norm(e))
        to_goal = float(np.linalg.norm(self.goal - p))
        if dist < 1e-9:
            return np.zeros(3)
        u = e / dist
        # heading noise: turn u by the OU angles about z and about the horizontal normal
        side = np.cross([0.0, 0.0, 1.0], u)
        ns = np.linalg.norm(side)
        side = side / ns if ns > 1e-9 else np.array([0.0, 1.0, 0.0])
        u = u + self._noise[0] * side + 0.3 * self._noise[1] * np.array([0.0, 0.0, 1.0])
        u /= np.linalg.norm(u)
        return min(speed, cfg.approach_gain * to_goal) * u

    def _detour(self, p: F64) -> tuple[F64, bool]:
        """Target point and whether the operator is near a guessed obstacle."""
        near = False
        for c, r in self.guesses:
            clear = r + self.clearance
            if np.linalg.norm(p - c) < clear + 0.15:
                near = True
            seg = self.goal - p
            L = float(np.linalg.norm(seg))
            if L < 1e-9:
                continue
            s = float(np.clip((c - p) @ seg / (L * L), 0.0, 1.0))
            closest = p + s * seg
            off = closest - c
            if np.linalg.norm(off) >= clear or s >= 1.0:
                continue
            off[2] = 0.0  # detour sideways, in the horizontal plane
            if np.linalg.norm(off) < 1e-6:
                off = np.cross([0.0, 0.0, 1.0], seg)
                off[2] = 0.0
            off /= np.linalg.norm(off)
            self.waypoint = c + 1.25 * clear * off
            return self.waypoint, near
        self.waypoint = None
        return self.goal, near
