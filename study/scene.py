"""Teleoperation scenes: the paper's Fig. 7 distribution, the wide ``clutter`` one, and
scenes given explicitly (``vlink run --scenes FILE``).

The tool starts at ``start`` (world frame, the robot base is the origin and the table
lies in front along +x, :mod:`vlink.data.workspace`) and must reach one of the goal balls
(red, yellow, white; the goal point is the ball's centre). The blue obstacle is placed
where the straight path from start to goal hits it:

    c = start + a (goal − start) + s r ĥ + h r ẑ,   a ~ U(along), s ~ U(lateral), h ~ U(vertical)

with ĥ the horizontal normal of the path and r ~ U(radius) the obstacle's radius, so
|s| small is a head-on approach and |s| near 1 a glancing one. The obstacle floats at the
path's height (on a stand, as far as the simulation cares: only the ball collides).
A moving obstacle (``obstacle_speed`` > 0) drifts horizontally in a random direction.

``clutter`` (:func:`sample_clutter_scene`) draws start and goal on the arm's reachable ring
at heights of 0.3-0.6 m, and one to four balls round the straight route between them, each
at a placement drawn by weight: on the path, above it (the wrist's and forearm's route),
below it, towards the base, outward, or resting on the table; some move at up to 0.3 m/s.
A ball is drawn again where it would hold the start or the goal inside its threshold
sphere (the goal would be unreachable by the paper's rule, the start pushed out at once)
or come within ``start_clearance_m`` of a link's capsule at the start (a moving one within
that plus its speed times ``blind_s``: no perception sees it before its first report, and a
ball that reaches the arm sooner cannot be avoided by any control), and a moving one
whose path meets the arm's fixed column (links 0 and 1, which only turn about the base axis).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vlink.controller.clearance import Balls, clearances
from vlink.controller.kinematics import ArmModel
from vlink.controller.perception import BallState
from vlink.data.workspace import OBSTACLE_CLASS
from vlink.errors import InputError
from vlink.study.config import SceneConfig, SceneSpec, TeleopConfig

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
    name: str = ""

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


def range_grid(cfg: SceneConfig, n: int) -> list[F64]:
    """The ``n``-point grids (ends included) of the obstacle's along, lateral, vertical and
    radius ranges, as a 4-D mesh (``indexing="ij"``)."""
    return np.meshgrid(
        *(np.linspace(lo, hi, n) for lo, hi in (cfg.obstacle_along, cfg.obstacle_lateral,
                                                 cfg.obstacle_vertical, cfg.obstacle_radius_m)),
        indexing="ij",
    )  # fmt: skip


def overlap_risk(cfg: SceneConfig, tool_radius_m: float, n: int = 9) -> str | None:
    """Where an obstacle drawn from ``cfg``'s ranges can touch the tool at the start or at a
    goal (its surface within ``tool_radius_m`` of the point), as ``"the start"`` or
    ``"goal NAME"``; None where none can. Checked on an ``n``-point grid of each range
    (their ends included)."""
    grid = range_grid(cfg, n)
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


#: The tool points straight down (its z axis along −z of the world), the paper's pose.
R_TOOL_DOWN = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])


def scene_from_spec(spec: SceneSpec, index: int) -> Scene:
    """The :class:`Scene` of one scenes-file entry (goal named ``goal``)."""
    balls = tuple(
        BallState(np.asarray(b.center, np.float64), float(b.radius),
                  np.asarray(b.velocity, np.float64), OBSTACLE_CLASS)
        for b in spec.obstacles
    )  # fmt: skip
    return Scene(np.asarray(spec.start, np.float64), np.asarray(spec.goal, np.float64), "goal",
                 balls, (), index, spec.name)  # fmt: skip


def draw_scene(cfg: TeleopConfig, rng: np.random.Generator, index: int, arm: ArmModel) -> Scene:
    """Episode ``index``'s scene: the scenes file's entry, else one drawn from ``rng``."""
    if cfg.scenes:
        return scene_from_spec(cfg.scenes[index], index)
    if cfg.scene.kind == "clutter":
        return sample_clutter_scene(cfg.scene, rng, index, arm, cfg.controller.threshold_m,
                                    cfg.episode.time_limit_s)  # fmt: skip
    return sample_scene(cfg.scene, rng, index)


def _on_ring(rng: np.random.Generator, radius: tuple[float, float], angle_deg: tuple[float, float],
             height: tuple[float, float]) -> F64:  # fmt: skip
    rho, phi = rng.uniform(*radius), np.deg2rad(rng.uniform(*angle_deg))
    return np.array([rho * np.cos(phi), rho * np.sin(phi), rng.uniform(*height)])


def start_clearance(arm: ArmModel, q: F64, balls: tuple[BallState, ...]) -> float:
    """The least capsule-ball clearance [m] of the arm at ``q`` (inf without balls)."""
    if not balls:
        return np.inf
    _, _, _, oMi, _ = arm.joint_kinematics(q)
    bs = Balls(np.array([b.center_world for b in balls]), np.array([b.radius for b in balls]),
               np.zeros((len(balls), 3)), np.zeros(len(balls)))  # fmt: skip
    return float(clearances(arm.capsules, oMi, bs).distance.min())


#: The arm's fixed column: links 0 and 1 turn about the base axis only, so nothing the
#: controller does moves them out of a ball's way. A segment on that axis [m] and a radius
#: that holds both links' capsules in any turn of joint 1 (the test checks it).
COLUMN = (np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.36]), 0.19)


def _hits_column(ball: BallState, horizon_s: float, n: int = 400) -> bool:
    """Whether a moving ball's path over ``horizon_s`` comes within 2 cm of the column."""
    a, b, rho = COLUMN
    t = np.linspace(0.0, horizon_s, n)
    c = ball.center_world[None, :] + t[:, None] * ball.velocity[None, :]
    z = np.clip(c[:, 2], a[2], b[2])
    gap = np.hypot(c[:, 0], c[:, 1]) ** 2 + (c[:, 2] - z) ** 2
    return bool(np.sqrt(gap.min()) < rho + ball.radius + 0.02)


def sample_clutter_scene(
    cfg: SceneConfig, rng: np.random.Generator, index: int, arm: ArmModel, d: float,
    horizon_s: float = 20.0, tries: int = 50,
) -> Scene:  # fmt: skip
    """Draw one ``clutter`` scene from ``rng`` (module docstring); ``d`` the threshold [m],
    ``horizon_s`` the episode's time limit (a moving ball whose path meets the arm's fixed
    column, :data:`COLUMN`, within it is drawn again: no control can move links 0-1 out of
    its way)."""
    c = cfg.clutter
    for _ in range(tries):
        start = _on_ring(rng, c.start_range_m, c.start_angle_deg, c.height_m)
        goal = _on_ring(rng, c.goal_range_m, c.goal_angle_deg, c.height_m)
        try:
            q0 = arm.solve_ik(start, R_TOOL_DOWN)
            arm.solve_ik(goal, R_TOOL_DOWN, q0=q0)
        except ValueError:
            continue
        break
    else:
        raise InputError("no reachable start and goal in the clutter ranges")
    names = sorted(cfg.goals)
    goal_name = names[int(rng.integers(len(names)))]
    kinds = sorted(c.placement_weights)
    w = np.array([c.placement_weights[k] for k in kinds], dtype=np.float64)
    balls: list[BallState] = []
    for _ in range(int(rng.integers(c.balls[0], c.balls[1] + 1))):
        for _ in range(tries):
            ball = _clutter_ball(c, rng, kinds[int(rng.choice(len(kinds), p=w / w.sum()))],
                                 start, goal)  # fmt: skip
            if min(np.linalg.norm(ball.center_world - start), np.linalg.norm(
                    ball.center_world - goal)) <= d + 0.03:  # fmt: skip
                continue
            speed = float(np.linalg.norm(ball.velocity))
            if start_clearance(arm, q0, (ball,)) < c.start_clearance_m + speed * c.blind_s:
                continue
            if np.any(ball.velocity) and _hits_column(ball, horizon_s):
                continue
            balls.append(ball)
            break
    others = (BallState(goal.copy(), cfg.goal_radius_m, class_name=goal_name),)
    return Scene(start, goal, goal_name, tuple(balls), others, index, f"clutter-{index}")


def _clutter_ball(c, rng: np.random.Generator, kind: str, start: F64, goal: F64) -> BallState:
    r = float(rng.uniform(*c.radius_m))
    path = goal - start
    base = start + rng.uniform(0.2, 0.8) * path
    horiz = np.cross([0.0, 0.0, 1.0], path)
    horiz /= max(np.linalg.norm(horiz), 1e-9)
    out = np.array([base[0], base[1], 0.0])
    out /= max(np.linalg.norm(out), 1e-9)
    off = r + float(rng.uniform(*c.offset_m))
    jitter = rng.uniform(-0.6, 0.6, 2) * r
    z = np.array([0.0, 0.0, 1.0])
    if kind == "path":
        center = base + jitter[0] * horiz + jitter[1] * z
    elif kind == "above":
        center = base + off * z + jitter[0] * horiz
    elif kind == "below":
        center = base - off * z + jitter[0] * horiz
        center[2] = max(center[2], r)
    elif kind == "base":
        center = base - off * out + jitter[1] * z
    elif kind == "outward":
        center = base + off * out + jitter[1] * z
    else:  # table: resting on the table top (z = 0)
        center = np.array([base[0] + jitter[0], base[1] + jitter[1], r])
    velocity = np.zeros(3)
    if rng.uniform() < c.moving_fraction:
        phi = float(rng.uniform(0, 2 * np.pi))
        tilt = 0.0 if kind == "table" else float(rng.uniform(-0.3, 0.3))
        u = np.array([np.cos(phi), np.sin(phi), tilt])
        velocity = float(rng.uniform(*c.speed_mps)) * u / np.linalg.norm(u)
    return BallState(center, r, velocity, OBSTACLE_CLASS)
