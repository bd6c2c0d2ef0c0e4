"""The study's perceptions: the oracle, and the factory that builds any registered one.

:class:`OraclePerception` reports the true obstacles, optionally with Gaussian noise, a
delay and a rate; the detector-backed perception is :mod:`vlink.runtime.perception`'s. Both
honour :class:`vlink.controller.perception.ObstaclePerception`'s contract.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vlink.controller.perception import ObstacleEstimate, ObstaclePerception, WorldState
from vlink.errors import InputError


class OraclePerception:
    """The true obstacles, sampled at ``rate_hz``, released ``delay_s`` later, with noise.

    A measurement taken at tick ``t_k = k / rate_hz`` is the true centre plus N(0, σ² I),
    stamped ``t_k`` and visible from ``t_k + delay_s``. Velocity is the true one.

    Args:
        noise_sigma_m: σ of the centre noise per axis [m] (≥ 0).
        delay_s: latency from measurement to availability [s] (≥ 0).
        rate_hz: measurement rate [Hz] (> 0).
        rng: the generator for the noise (seeded by the caller).
    """

    def __init__(
        self, noise_sigma_m: float, delay_s: float, rate_hz: float, rng: np.random.Generator
    ) -> None:
        if not (noise_sigma_m >= 0 and delay_s >= 0 and rate_hz > 0):
            raise InputError(
                f"oracle needs noise >= 0, delay >= 0, rate > 0; got "
                f"{noise_sigma_m}, {delay_s}, {rate_hz}"
            )
        self.noise_sigma_m, self.delay_s, self.rate_hz = noise_sigma_m, delay_s, rate_hz
        self.rng = rng
        self.reset()

    def reset(self) -> None:
        self._next_tick = 0
        self._pending: list[tuple[float, list[ObstacleEstimate]]] = []
        self._current: list[ObstacleEstimate] = []
        #: whether a measurement has been released yet (before it, [] means "no news")
        self.delivered = False

    def estimates(self, t: float, world: WorldState) -> list[ObstacleEstimate]:
        while self._next_tick / self.rate_hz <= t + 1e-12:
            stamp = self._next_tick / self.rate_hz
            self._next_tick += 1
            if stamp < t - 1.0 / self.rate_hz:  # caller skipped time: measure now only
                continue
            out = []
            for i, ball in enumerate(world.obstacles):
                noise = self.rng.normal(0.0, self.noise_sigma_m, 3) if self.noise_sigma_m else 0
                center = ball.center_world + noise
                out.append(
                    ObstacleEstimate(
                        center_world=np.asarray(center, dtype=np.float64),
                        radius=ball.radius,
                        stamp_s=stamp,
                        sigma_m=self.noise_sigma_m,
                        velocity=np.asarray(ball.velocity, dtype=np.float64),
                        track_id=i,
                    )
                )
            self._pending.append((stamp + self.delay_s, out))
        while self._pending and self._pending[0][0] <= t + 1e-12:
            self._current = self._pending.pop(0)[1]
            self.delivered = True
        return self._current


def make_perception(name: str, cfg: Any, rng: np.random.Generator) -> ObstaclePerception:
    """The perception registered as ``name`` (:data:`vlink.study.registry.PERCEPTIONS`:
    ``oracle``, ``detector``), built from the job's ``perception:`` section ``cfg`` with the
    seeded generator ``rng``; an unknown name is one ConfigError line naming the choices."""
    from vlink.study.registry import PERCEPTIONS

    return PERCEPTIONS.make(PERCEPTIONS.parse(name), cfg, rng)
