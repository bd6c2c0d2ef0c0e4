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

The perceptions themselves live in later stages: the oracle in
:mod:`vlink.study.perception`, the detector-backed one in :mod:`vlink.runtime.perception`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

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
