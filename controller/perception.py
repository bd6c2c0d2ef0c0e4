"""The perception plug-in point: obstacle estimates in, nothing else.

The controller sees obstacles only through :class:`ObstaclePerception`: called at every
control step with the sim time and the true world state, it returns the list of
obstacle estimates it currently stands by (world frame). A perception runs at its own
rate; between its updates it returns the same list again. Each estimate carries the
time its measurement was taken (``stamp_s``), so the controller can judge its age:

- an estimate younger than the controller's ``stale_after_s`` is *fresh*: it is used,
  extrapolated with its velocity over its age;
- an older one is *stale*: with ``stale_policy: hold`` it is used as it is (last known
  position, no extrapolation); with ``stale_policy: stop`` the arm holds still until a
  fresh estimate arrives (the operator's command is ignored, the damper still renders);
- an obstacle missing from the list is not there: a perception that still believes in an
  occluded obstacle reports it again with its old stamp (and so makes it stale).
  An empty list means free motion, eq. (1), once the perception has reported at all: before
  its first report (``delivered`` False, :func:`has_reported`) the arm holds still.

:class:`OraclePerception` reports the true obstacles, optionally with Gaussian noise, a
delay and a rate. The detector-backed perception lives in ``vlink.runtime.perception``
(a later stage), reached through :func:`make_perception` only.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from vlink.errors import ConfigError

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class BallState:
    """A ball in the simulated world: centre (3,) [m], radius [m], velocity (3,) [m/s]."""

    center_world: F64
    radius: float
    velocity: F64 = field(default_factory=lambda: np.zeros(3))
    class_name: str = "blue_ball"


@dataclass(frozen=True)
class WorldState:
    """The truth a perception may look at: sim time [s], arm joints (m,), balls."""

    t: float
    q: F64
    obstacles: tuple[BallState, ...]
    others: tuple[BallState, ...] = ()


@dataclass(frozen=True)
class ObstacleEstimate:
    """One obstacle estimate, world frame.

    Attributes:
        center_world: (3,) ball centre [m].
        radius: ball radius [m] (None: unknown).
        stamp_s: time the measurement was taken [s, sim clock].
        sigma_m: 1-σ position uncertainty [m] (0 for the noise-free oracle).
        velocity: (3,) estimated velocity [m/s] (zeros when unknown).
        track_id: identity kept across updates (None: the list position is the identity).
    """

    center_world: F64
    radius: float | None
    stamp_s: float
    sigma_m: float = 0.0
    velocity: F64 = field(default_factory=lambda: np.zeros(3))
    track_id: int | None = None


@runtime_checkable
class ObstaclePerception(Protocol):
    """Anything that turns the world into obstacle estimates (see the module docstring)."""

    def reset(self) -> None:
        """Forget everything (a new episode starts at t = 0)."""

    def estimates(self, t: float, world: WorldState) -> list[ObstacleEstimate]:
        """The estimates current at sim time ``t`` [s]."""


def has_reported(perception: object) -> bool:
    """Whether ``perception`` has released its first report of this episode (its
    ``delivered``; True for a perception that keeps none). Until then an empty list is no
    news, not free space, and the controller holds the arm (``step(perceiving=False)``)."""
    return bool(getattr(perception, "delivered", True))


@dataclass(frozen=True)
class PerceptionFigures:
    """What a perception did in one episode (:func:`perception_figures`).

    ``frames``: measurements processed; ``dropouts``: frames lost (dropped, late, garbled,
    peer dead); ``error_mm``: mean distance [mm] between each true obstacle and the nearest
    estimate that frame produced (None: no estimate at all); ``missed``: frames in which a
    true obstacle had no estimate; ``out_of_view``: frames in which a true obstacle's centre
    was outside the image (a moving ball that left the view: neither scored nor missed).
    """

    frames: int
    dropouts: int
    error_mm: float | None
    missed: int
    out_of_view: int = 0


def perception_figures(perception: object) -> PerceptionFigures | None:
    """A perception's :class:`PerceptionFigures` if it keeps them (``figures()``), else None."""
    fn = getattr(perception, "figures", None)
    return fn() if callable(fn) else None


def truth_errors(
    truth: list[np.ndarray] | tuple[np.ndarray, ...], centers: list[np.ndarray]
) -> list[float | None]:
    """Per true obstacle centre (3,) [m], the distance [m] to the nearest estimate centre (None
    when there is no estimate)."""
    if not centers:
        return [None] * len(truth)
    C = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    return [float(np.min(np.linalg.norm(C - np.asarray(c), axis=1))) for c in truth]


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
            raise ValueError(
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
    """The one factory for perceptions: ``"oracle"`` here, ``"detector"`` from the runtime stage.

    Args:
        name: ``"oracle"`` or ``"detector"``.
        cfg: the perception section of the job config (:class:`PerceptionConfig`).
        rng: seeded generator for the perception's randomness.

    ``"detector"`` imports ``vlink.runtime.perception`` lazily and calls its
    ``make_detector_perception(cfg, rng)``; a missing module is a one-line ConfigError.
    """
    if name == "oracle":
        return OraclePerception(cfg.noise_sigma_m, cfg.delay_s, cfg.rate_hz, rng)
    if name == "detector":
        try:
            mod = importlib.import_module("vlink.runtime.perception")
        except ModuleNotFoundError as e:
            if e.name not in ("vlink.runtime.perception", "vlink.runtime"):
                raise
            raise ConfigError(
                "perception 'detector' needs vlink.runtime.perception, which is not "
                "installed yet; use --perception oracle"
            ) from None
        factory = getattr(mod, "make_detector_perception", None)
        if factory is None:
            raise ConfigError("vlink.runtime.perception has no make_detector_perception(cfg, rng)")
        return factory(cfg, rng)
    raise ConfigError(f"unknown perception {name!r}; choose oracle or detector")
