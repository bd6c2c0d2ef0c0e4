"""One live trial's bookkeeping: the goal, the timer, collisions, the episode's figures.

A trial is the live twin of a study's episode (:class:`vlink.study.episode.EpisodeResult`,
whose fields the trials table shares). Per control step :meth:`Trial.step` takes the
loop time ``t`` [s], the joints ``q`` (7,) [rad], the tool point ``p`` (3,) [m], the
controller's :class:`~vlink.controller.shared.StepResult` and the master's force [N]:

- the timer starts at the first step whose tool speed exceeds ``motion_mps`` and stops
  when the tool is within ``goal_tolerance_m`` of the goal (``outcome: success``);
- collisions are exact link-to-ball distances from pybullet (:class:`~vlink.study.sim.
  SimWorld`), queried on the study's schedule (:mod:`vlink.study.episode`: after a query
  that found D, the next is due once the arm may have moved D − 5 mm); a *collision* is
  each time the distance goes from above 0 to 0 or below (a contact counts once however
  long it lasts), and the trial's ``collided`` is whether there was one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from vlink.controller.shared import StepResult
from vlink.study.episode import QUERY_M, REACH_RHO_M, SAFETY_M, EpisodeResult
from vlink.study.scene import Scene
from vlink.study.sim import SimWorld

F64 = NDArray[np.float64]


@dataclass
class Trial:
    """Figures of one trial (module docstring); ``index`` counts trials of the session."""

    scene: Scene
    index: int
    avoidance: bool
    perception: str
    seed: int
    tolerance_m: float
    motion_mps: float
    threshold_m: float
    started_at: float | None = None
    finished_at: float | None = None
    outcome: str = "running"
    collisions: int = 0
    in_contact: bool = False
    min_link_m: float = np.inf
    min_tool_m: float = np.inf
    path_m: float = 0.0
    active_s: float = 0.0
    protected_s: float = 0.0
    peak_force_n: float = 0.0
    peak_ori_rad: float = 0.0
    rejected: int = 0
    closest_link: str | None = None
    notes: list[str] = field(default_factory=list)
    wall_start: float = field(default_factory=time.time)
    _p: F64 | None = None
    _budget: float = np.inf
    _last_check: float = 0.0

    @property
    def elapsed_s(self) -> float:
        """Seconds on the timer at the last step (0 before the first motion)."""
        if self.started_at is None:
            return 0.0
        return (self.finished_at if self.finished_at is not None else self._t) - self.started_at

    _t: float = 0.0

    def step(
        self,
        world: SimWorld,
        t: float,
        dt: float,
        q: F64,
        p: F64,
        res: StepResult,
        force: F64,
    ) -> None:
        """Account for one control step that left the arm at ``q`` / ``p`` at time ``t``."""
        self._t = t
        if self._p is not None:
            d = float(np.linalg.norm(p - self._p))
            self.path_m += d
            if self.started_at is None and d / dt > self.motion_mps:
                self.started_at = t - dt
        self._p = p.copy()
        balls = self.scene.obstacles_at(t)
        for b in balls:
            self.min_tool_m = min(self.min_tool_m, float(np.linalg.norm(p - b.center_world)))
        self.active_s += dt * (res.mode == "shared")
        self.protected_s += dt * res.protected
        self.rejected += res.command_status == "rejected"
        self.peak_force_n = max(self.peak_force_n, float(np.linalg.norm(force)))
        self.peak_ori_rad = max(self.peak_ori_rad, res.ori_err_rad)
        v_obs = max((float(np.linalg.norm(b.velocity)) for b in balls), default=0.0)
        self._budget += (REACH_RHO_M * float(np.sum(np.abs(res.qdot))) + v_obs) * dt
        if self._budget >= self._last_check - SAFETY_M:
            world.set_q(q)
            world.move_obstacles(balls)
            dist, link, _ = world.closest(QUERY_M)
            self._last_check, self._budget = dist, 0.0
            if dist < self.min_link_m:
                self.min_link_m, self.closest_link = dist, world.link_name(link)
            contact = dist <= 0.0
            self.collisions += contact and not self.in_contact
            self.in_contact = contact
        if self.outcome == "running" and np.linalg.norm(p - self.scene.goal) < self.tolerance_m:
            self.outcome, self.finished_at = "success", t
            if self.started_at is None:
                self.started_at = t

    def stop(self, outcome: str, note: str = "") -> None:
        """End a running trial as ``outcome`` (``stopped``, ``fault``), with a note."""
        if self.outcome == "running":
            self.outcome = outcome
            self.finished_at = self._t
        if note:
            self.notes.append(note)

    def result(self) -> EpisodeResult:
        """The trial as a study episode (the trials table's row)."""
        sc = self.scene
        ob = sc.obstacles[0] if sc.obstacles else None
        success = self.outcome == "success"
        outcome = "collision" if self.collisions else self.outcome
        return EpisodeResult(
            operator="person", avoidance=self.avoidance, perception=self.perception,
            seed=self.seed, index=self.index, goal=sc.goal_name,
            obstacle_radius_m=float(ob.radius) if ob else 0.0,
            success=success, collided=self.collisions > 0,
            completion_time_s=self.elapsed_s if success else None,
            min_tool_obstacle_m=float(self.min_tool_m),
            min_link_obstacle_m=float(min(self.min_link_m, QUERY_M)),
            path_length_m=self.path_m, active_time_s=self.active_s,
            peak_force_n=self.peak_force_n,
            max_orientation_err_deg=float(np.degrees(self.peak_ori_rad)), max_speed_ratio=0.0,
            active_distance_dev_mm=0.0, commands_rejected=self.rejected, outcome=outcome,
            notes=[*self.notes, f"collisions: {self.collisions}"],
            start_xyz=sc.start.tolist(), goal_xyz=sc.goal.tolist(),
            obstacle_center_m=ob.center_world.tolist() if ob else [],
            obstacle_velocity_mps=ob.velocity.tolist() if ob else [],
            scene_index=sc.index, scene_name=sc.name,
            obstacles=[{"center": b.center_world.tolist(), "radius": float(b.radius),
                        "velocity": b.velocity.tolist()} for b in sc.obstacles],
            closest_link=self.closest_link, protected_time_s=self.protected_s,
        )  # fmt: skip
