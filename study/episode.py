"""One simulated teleoperation episode: operator -> master -> controller -> arm -> world.

Rates: the controller and the kinematic integration q ← q + q̇ dt run at
``arm.control_rate_hz`` (500 Hz); the operator decides at ``operator.rate_hz`` from what it
saw ``reaction_delay_s`` ago; the perception measures at its own rate. The episode ends
when the tool is within ``goal_tolerance_m`` of the goal (success) or at the time limit.
A goal inside an obstacle's threshold sphere cannot be reached with the avoidance on: the
tool rests on the sphere next to it until the time limit (``outcome: timeout``, with a
note); a start inside it is pushed out to d as soon as the command has a component
towards the obstacle (at ``drift_max_speed`` at most).

Collision checking is exact and cheap: pybullet's closest points between every link's
collision geometry (tool included) and the ball are queried only when the arm may have
come close. After a query that found distance D, no point of the arm can have moved more
than B = Σ_t (ρ Σ_i |q̇_i| + |v_obs|) dt (ρ = 1.3 m bounds any point's distance from any
joint axis), so the next query is due once B reaches D − 5 mm: between two queries the
arm stays at least 5 mm clear, so no collision is missed. The episode's minimum link-ball
distance is the least over the queries, an upper bound on the true minimum (a closest
approach between two queries is not seen; measured 0-1.4 mm above a query at every step,
over 16 episodes), whenever it is below the query radius (0.3 m).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np
from numpy.typing import NDArray

from vlink.controller.kinematics import ArmModel
from vlink.controller.perception import ObstaclePerception, WorldState, perception_figures
from vlink.controller.protocols import Operator
from vlink.controller.shared import SharedController, StepResult
from vlink.study.config import TeleopConfig
from vlink.study.loop import SimClock, Tick, teleop_loop
from vlink.study.registry import OPERATORS
from vlink.study.robot_kinematic import KinematicRobot
from vlink.study.scene import R_TOOL_DOWN, Scene
from vlink.study.sim import SimWorld

F64 = NDArray[np.float64]

REACH_RHO_M = 1.3
QUERY_M = 0.3
SAFETY_M = 0.005


class _Metrics:
    """An episode's running figures (see :class:`EpisodeResult`), kept by its tick hook."""

    def __init__(self, scene: Scene, world: SimWorld, p_tool: F64) -> None:
        self.scene = scene
        self.balls = scene.obstacles_at(0.0)
        self.min_tool = min((float(np.linalg.norm(p_tool - b.center_world)) for b in self.balls),
                            default=np.inf)  # fmt: skip
        self.min_link, link, point = world.closest(QUERY_M)
        self.closest = (link, point, 0.0)
        self.last_check, self.budget = self.min_link, 0.0
        self.protected = self.path = self.active = self.peak_ori = self.peak_speed = 0.0
        self.dev = self.peak_force = 0.0
        self.rejected = 0
        self.success, self.t_done = False, None

    def balls_at(self, t: float) -> tuple:
        """The scene's balls at ``t`` [s] (moving ones advanced); cached per time."""
        if getattr(self, "_t", None) != t:
            self._t, self._at = t, self.scene.obstacles_at(t)
        return self._at


@dataclass
class EpisodeResult:
    """Per-episode figures (JSON-ready through :meth:`to_dict`)."""

    operator: str
    avoidance: bool
    perception: str
    seed: int
    index: int
    goal: str
    obstacle_radius_m: float
    success: bool
    collided: bool
    completion_time_s: float | None
    min_tool_obstacle_m: float
    min_link_obstacle_m: float
    path_length_m: float
    active_time_s: float
    peak_force_n: float
    max_orientation_err_deg: float
    max_speed_ratio: float
    active_distance_dev_mm: float
    commands_rejected: int
    outcome: str
    notes: list[str] = field(default_factory=list)
    #: perception figures (None for a perception that keeps none, e.g. the oracle)
    perception_frames: int | None = None
    perception_dropouts: int | None = None
    perception_error_mm: float | None = None
    perception_missed: int | None = None
    perception_out_of_view: int | None = None
    start_xyz: list[float] = field(default_factory=list)
    goal_xyz: list[float] = field(default_factory=list)
    obstacle_center_m: list[float] = field(default_factory=list)
    #: the first obstacle's velocity [m/s] (world frame; zeros for a still ball): its centre
    #: at time t is obstacle_center_m + t * obstacle_velocity_mps
    obstacle_velocity_mps: list[float] = field(default_factory=list)
    trajectory: list[list[float]] = field(default_factory=list, repr=False)
    #: the scene's index (its entry in a scenes file) and name ("" for drawn ones)
    scene_index: int = 0
    scene_name: str = ""
    #: every obstacle: {"center": [x, y, z] at t = 0, "radius", "velocity"} (world, m, m/s)
    obstacles: list[dict] = field(default_factory=list)
    #: the link (or ``vlink_tool``) that came closest to a ball, the point of it that did
    #: (world, m), and when [s]; None / [] where none came within the query radius
    closest_link: str | None = None
    closest_point_m: list[float] = field(default_factory=list)
    closest_time_s: float = 0.0
    #: time the whole-arm protection changed the command [s]
    protected_time_s: float = 0.0

    def to_dict(self, with_trajectory: bool = False) -> dict:
        d = asdict(self)
        if not with_trajectory:
            d.pop("trajectory")
        return d


def scene_notes(scene: Scene, d: float) -> list[str]:
    """What makes a scene unusual for the avoidance (a documented, not an error, case)."""
    notes = []
    for i, b in enumerate(scene.obstacles):
        if np.linalg.norm(scene.goal - b.center_world) < d:
            notes.append(f"goal inside obstacle {i}'s threshold sphere: unreachable with avoidance")
        if np.linalg.norm(scene.start - b.center_world) < d:
            notes.append(f"start inside obstacle {i}'s threshold sphere")
    return notes


def run_episode(
    cfg: TeleopConfig,
    scene: Scene,
    operator: str,
    avoidance: bool,
    perception: ObstaclePerception,
    perception_name: str,
    rng: np.random.Generator,
    world: SimWorld,
    arm: ArmModel,
    seed: int = 0,
    record_every: int = 0,
    master: Operator | None = None,
    on_step: Callable[[float, np.ndarray, np.ndarray, StepResult], None] | None = None,
) -> EpisodeResult:
    """Run one episode through :func:`vlink.study.loop.teleop_loop` on the simulation clock;
    ``record_every`` > 0 keeps every n-th tool position (for plots).

    ``master`` replaces the registered operator named by ``operator`` (any
    :class:`vlink.controller.protocols.Operator`). ``on_step(t, q, xdot_master, result)``,
    when given, is called after every control step with the joint state the step started
    from (a recorder hooks in here). A loop stopped by a fault (a device, a perception
    source that ended) ends the episode with ``outcome: stopped`` and the reason in
    ``notes``.
    """
    dt = 1.0 / cfg.arm.control_rate_hz
    q = arm.solve_ik(scene.start, R_TOOL_DOWN)
    ctl = SharedController(arm, cfg.controller, cfg.feedback, avoidance)
    ctl.reset(q, R_TOOL_DOWN)
    op = master or OPERATORS.make(OPERATORS.parse(operator), cfg.operator, scene.goal, rng,
                                  scene.obstacles, cfg.arm.tool_radius_m)  # fmt: skip
    robot = KinematicRobot(arm, q)
    perception.reset()
    world.set_obstacles(scene.obstacles)
    world.set_q(q)
    moving = any(np.any(b.velocity != 0) for b in scene.obstacles)
    v_obs_max = max((float(np.linalg.norm(b.velocity)) for b in scene.obstacles), default=0.0)
    d = cfg.controller.threshold_m
    n_steps = round(cfg.episode.time_limit_s / dt)

    p, _ = arm.tool_pose(q)
    m = _Metrics(scene, world, p)
    traj: list[list[float]] = [[0.0, *p.tolist(), 0.0]] if record_every else []

    def truth(t: float, q: F64) -> WorldState:
        return WorldState(t, q, m.balls_at(t) if moving else m.balls, scene.others)

    def tick(k: Tick) -> bool:
        res, p_new = k.result, k.p_next
        if on_step is not None:
            on_step(k.t, k.q, k.twist, res)
        m.path += float(np.linalg.norm(p_new - k.p_tool))
        m.peak_force = max(m.peak_force, float(np.linalg.norm(res.force)))
        m.rejected += res.command_status == "rejected"
        m.protected += dt * res.protected
        m.peak_ori = max(m.peak_ori, res.ori_err_rad)
        m.peak_speed = max(m.peak_speed, float(np.max(np.abs(res.qdot) / arm.qd_max)))
        t1 = k.t + dt
        balls = m.balls_at(t1) if moving else m.balls
        for b in balls:
            m.min_tool = min(m.min_tool, float(np.linalg.norm(p_new - b.center_world)))
        if res.mode == "shared":
            m.active += dt
            # the active chains' balls: the len(res.active) true balls whose distance from
            # the tool is nearest d (a ball far away is not being held at d)
            devs = sorted(abs(float(np.linalg.norm(p_new - b.center_world)) - d) for b in balls)
            m.dev = max([m.dev, *devs[: max(1, len(res.active))]])
        m.budget += (REACH_RHO_M * float(np.sum(np.abs(res.qdot))) + v_obs_max) * dt
        done = float(np.linalg.norm(p_new - scene.goal)) < cfg.episode.goal_tolerance_m
        if m.budget >= m.last_check - SAFETY_M or done:
            world.set_q(k.q_next)
            if moving:
                world.move_obstacles(balls)
            m.last_check, link, point = world.closest(QUERY_M)
            if m.last_check < m.min_link:
                m.min_link, m.closest = m.last_check, (link, point, t1)
            m.budget = 0.0
        if record_every and (k.k % record_every == 0 or done):
            traj.append([t1, *p_new.tolist(), float(res.mode == "shared")])
        if done:
            m.success, m.t_done = True, t1
        return done

    report = teleop_loop(op, robot, perception, ctl, SimClock(), cfg.arm.control_rate_hz,
                         world=truth, on_tick=tick, max_ticks=n_steps)  # fmt: skip
    success, t_done, min_link, min_tool, closest = (
        m.success,
        m.t_done,
        m.min_link,
        m.min_tool,
        m.closest,
    )
    path, active, peak_ori, peak_speed, dev = m.path, m.active, m.peak_ori, m.peak_speed, m.dev
    protected, rejected = m.protected, m.rejected
    collided = min_link <= 0.0
    notes = scene_notes(scene, d) if avoidance else []
    outcome = "collision" if collided else ("success" if success else "timeout")
    if report.safe_stopped:
        notes.append(f"the arm was stopped: {report.stop_reason}")
        outcome = "collision" if collided else "stopped"
    fig = perception_figures(perception)
    return EpisodeResult(
        operator=operator, avoidance=avoidance, perception=perception_name, seed=seed,
        index=scene.index, goal=scene.goal_name,
        obstacle_radius_m=float(scene.obstacles[0].radius) if scene.obstacles else 0.0,
        success=success, collided=collided, completion_time_s=t_done,
        min_tool_obstacle_m=float(min_tool), min_link_obstacle_m=float(min_link),
        path_length_m=path, active_time_s=active, peak_force_n=m.peak_force,
        max_orientation_err_deg=float(np.degrees(peak_ori)), max_speed_ratio=peak_speed,
        active_distance_dev_mm=1000.0 * dev, commands_rejected=rejected, outcome=outcome,
        notes=notes,
        perception_frames=fig.frames if fig else None,
        perception_dropouts=fig.dropouts if fig else None,
        perception_error_mm=fig.error_mm if fig else None,
        perception_missed=fig.missed if fig else None,
        perception_out_of_view=fig.out_of_view if fig else None,
        start_xyz=scene.start.tolist(), goal_xyz=scene.goal.tolist(),
        obstacle_center_m=scene.obstacles[0].center_world.tolist() if scene.obstacles else [],
        obstacle_velocity_mps=scene.obstacles[0].velocity.tolist() if scene.obstacles else [],
        trajectory=traj,
        scene_index=scene.index, scene_name=scene.name,
        obstacles=[{"center": b.center_world.tolist(), "radius": float(b.radius),
                    "velocity": b.velocity.tolist()} for b in scene.obstacles],
        closest_link=world.link_name(closest[0]),
        closest_point_m=[] if closest[1] is None else closest[1].tolist(),
        closest_time_s=closest[2], protected_time_s=protected,
    )  # fmt: skip
