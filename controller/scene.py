"""Randomised teleoperation scenes after the paper's Fig. 7.

The tool starts at ``start`` (world frame, the robot base is the origin and the table
lies in front along +x, :mod:`vlink.data.workspace`) and must reach one of the goal balls
(red, yellow, white; the goal point is the ball's centre). The blue obstacle is placed
where the straight path from start to goal hits it:

    c = start + a (goal − start) + s r ĥ + h r ẑ,   a ~ U(along), s ~ U(lateral), h ~ U(vertical)

with ĥ the horizontal normal of the path and r ~ U(radius) the obstacle's radius, so
|s| small is a head-on approach and |s| near 1 a glancing one. The obstacle floats at the
path's height (on a stand, as far as the simulation cares: only the ball collides).
A moving obstacle (``obstacle_speed`` > 0) drifts horizontally in a random direction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vlink.controller.config import SceneConfig
from vlink.controller.perception import BallState
from vlink.data.workspace import OBSTACLE_CLASS

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Scene:
    """One episode's geometry: tool start and goal (3,) [m], the obstacles, the other balls."""

    start: F64
    goal: F64
    goal_name: str
    obstacles: tuple[BallState, ...]
    others: tuple[BallState, ...] = ()
    index: int = 0

    def obstacles_at(self, t: float) -> tuple[BallState, ...]:
        """The obstacles at time ``t`` [s] (constant velocity)."""
        return tuple(
            BallState(b.center_world + b.velocity * t, b.radius, b.velocity, b.class_name)
            for b in self.obstacles
        )


def obstacle_center(start: F64, goal: F64, along, lateral, vertical, radius) -> F64:
    """The obstacle's centre [m] ``along`` the way from ``start`` to ``goal`` (a fraction),
    offset ``lateral`` radii horizontally across the path and ``vertical`` radii up; the
    four may be arrays of one shape (the centres then have that shape + (3,))."""
    path = goal - start
    horiz = np.cross([0.0, 0.0, 1.0], path)
    nh = np.linalg.norm(horiz)
    horiz = horiz / nh if nh > 1e-9 else np.array([0.0, 1.0, 0.0])
    a, s, h, r = (np.asarray(x, np.float64)[..., None] for x in (along, lateral, vertical, radius))
    return start + a * path + s * r * horiz + h * r * np.array([0.0, 0.0, 1.0])


def overlap_risk(cfg: SceneConfig, tool_radius_m: float, n: int = 9) -> str | None:
    """Where an obstacle drawn from ``cfg``'s ranges can touch the tool at the start or at a
    goal (its surface within ``tool_radius_m`` of the point), as ``"the start"`` or
    ``"goal NAME"``; None where none can. Checked on an ``n``-point grid of each range
    (their ends included)."""
    grid = np.meshgrid(
        *(np.linspace(lo, hi, n) for lo, hi in (cfg.obstacle_along, cfg.obstacle_lateral,
                                                 cfg.obstacle_vertical, cfg.obstacle_radius_m)),
        indexing="ij",
    )  # fmt: skip
    start = np.asarray(cfg.start, dtype=np.float64)
    for name in sorted(cfg.goals):
        goal = np.asarray(cfg.goals[name], dtype=np.float64)
        c = obstacle_center(start, goal, *grid)
        reach = grid[3] + tool_radius_m
        if (np.linalg.norm(c - start, axis=-1) <= reach).any():
            return "the start"
        if (np.linalg.norm(c - goal, axis=-1) <= reach).any():
            return f"goal {name}"
    return None


def sample_scene(cfg: SceneConfig, rng: np.random.Generator, index: int = 0) -> Scene:
    """Draw one scene from ``rng`` (the same generator state gives the same scene)."""
    names = sorted(cfg.goals)
    goal_name = names[int(rng.integers(len(names)))]
    start = np.asarray(cfg.start, dtype=np.float64)
    goal = np.asarray(cfg.goals[goal_name], dtype=np.float64)
    r = float(rng.uniform(*cfg.obstacle_radius_m))
    a = float(rng.uniform(*cfg.obstacle_along))
    s = float(rng.uniform(*cfg.obstacle_lateral))
    h = float(rng.uniform(*cfg.obstacle_vertical))
    center = obstacle_center(start, goal, a, s, h, r)
    velocity = np.zeros(3)
    if cfg.obstacle_speed > 0:
        phi = float(rng.uniform(0, 2 * np.pi))
        velocity = cfg.obstacle_speed * np.array([np.cos(phi), np.sin(phi), 0.0])
    obstacle = BallState(center, r, velocity, OBSTACLE_CLASS)
    others = tuple(
        BallState(np.asarray(cfg.goals[n], dtype=np.float64), cfg.goal_radius_m, class_name=n)
        for n in names
    )
    return Scene(start, goal, goal_name, (obstacle,), others, index)


def custom_scene(
    start: F64, goal: F64, obstacles: list[tuple[F64, float]], velocities: list[F64] | None = None
) -> Scene:
    """A hand-made scene (tests, bad-input cases): obstacles as ``(centre (3,), radius)``."""
    vel = velocities or [np.zeros(3)] * len(obstacles)
    balls = tuple(
        BallState(np.asarray(c, dtype=np.float64), float(r), np.asarray(v, dtype=np.float64))
        for (c, r), v in zip(obstacles, vel, strict=True)
    )
    return Scene(np.asarray(start, dtype=float), np.asarray(goal, dtype=float), "goal", balls)
