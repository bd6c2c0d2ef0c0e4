"""Running one trial: a participant's plan entry -> a scene -> an operator at the master ->
the shared controller -> the simulated arm -> a :class:`~vlink.userstudy.store.TrialRecord`.

The scene is the paper's Fig. 7 distribution (``scene`` of the teleop config) with the
trial's goal: the obstacle is drawn from ``default_rng(trial.scene_seed)`` on the way to that
goal, so one plan entry is one scene, the same on every run. The operator is anything behind
:class:`vlink.controller.protocols.Operator`: the human model (:mod:`vlink.userstudy.human`)
or a scripted one (``direct``, ``careful``), built by :func:`make_operator`. The avoidance is
on in the ``with`` condition. Episodes run on the simulation clock, through the same
episode loop as ``vlink run`` and ``vlink experiment``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from vlink.controller.kinematics import ArmModel
from vlink.controller.perception import BallState
from vlink.study.config import TeleopConfig
from vlink.study.episode import run_episode
from vlink.study.operators import SimulatedOperator
from vlink.study.perception import make_perception
from vlink.study.scene import Scene, sample_scene
from vlink.study.sim import SimWorld
from vlink.userstudy.config import HumanModelConfig
from vlink.userstudy.human import HumanOperator
from vlink.userstudy.protocol import TrialSpec
from vlink.userstudy.store import TrialRecord

#: the operators a simulated session can run
OPERATORS = ("human", "direct", "careful")


def trial_scene(cfg: TeleopConfig, spec: TrialSpec) -> Scene:
    """The trial's scene (module docstring); its goal is ``spec.goal``."""
    sc = cfg.scene
    if spec.goal not in sc.goals:
        from vlink.errors import ConfigError

        raise ConfigError(
            f"goal {spec.goal!r} is not one of the scene's goals ({', '.join(sorted(sc.goals))})"
        )
    one = sc.model_copy(update={"goals": {spec.goal: sc.goals[spec.goal]}})
    scene = sample_scene(one, np.random.default_rng(spec.scene_seed))
    others = tuple(
        BallState(np.asarray(sc.goals[n], dtype=np.float64), sc.goal_radius_m, class_name=n)
        for n in sorted(sc.goals)
    )
    return replace(scene, others=others)


def make_operator(
    kind: str,
    scene: Scene,
    skill: str,
    human: HumanModelConfig,
    teleop: TeleopConfig,
    avoidance: bool,
    rng: np.random.Generator,
):
    """The operator ``kind`` (one of :data:`OPERATORS`) for one trial."""
    if kind == "human":
        return HumanOperator(
            scene.goal, scene.obstacles, skill, human, avoidance, rng, teleop.arm.tool_radius_m
        )
    if kind in ("direct", "careful"):
        return SimulatedOperator(
            kind, scene.goal, teleop.operator, rng, scene.obstacles, teleop.arm.tool_radius_m
        )
    from vlink.errors import ConfigError

    raise ConfigError(f"unknown operator {kind!r}; operators: {', '.join(OPERATORS)}")


class SimTrialRunner:
    """Runs trials in this process (one pybullet client, one arm model); close it after."""

    def __init__(self, teleop: TeleopConfig, human: HumanModelConfig) -> None:
        self.teleop, self.human = teleop, human
        self.arm = ArmModel(teleop.arm.tool_offset, tool_radius=teleop.arm.tool_radius_m)
        self.world = SimWorld(teleop.arm.tool_offset, teleop.arm.tool_radius_m)

    def __call__(
        self, spec: TrialSpec, participant: str, skill: str, operator: str, record_every: int = 0
    ) -> tuple[TrialRecord, list]:
        """Run ``spec``; the record and the tool's path (every ``record_every``-th step as
        [t, x, y, z, shared], empty for 0)."""
        scene = trial_scene(self.teleop, spec)
        avoidance = spec.condition == "with"
        rng = np.random.default_rng([spec.scene_seed, 1])
        op = make_operator(operator, scene, skill, self.human, self.teleop, avoidance, rng)
        perc = make_perception(
            self.teleop.perception_kind,
            self.teleop.perception,
            np.random.default_rng([spec.scene_seed, 2]),
        )
        res = run_episode(
            self.teleop,
            scene,
            operator,
            avoidance,
            perc,
            self.teleop.perception_kind,
            rng,
            self.world,
            self.arm,
            spec.scene_seed,
            record_every,
            master=op,
        )
        rec = TrialRecord(
            participant=participant,
            skill=skill,
            condition=spec.condition,
            index=spec.index,
            practice=spec.practice,
            goal=spec.goal,
            scene_seed=spec.scene_seed,
            operator=operator,
            success=bool(res.success),
            collisions=int(res.collided),
            completion_time_s=res.completion_time_s,
            min_clearance_m=float(res.min_link_obstacle_m),
            path_length_m=float(res.path_length_m),
            active_time_s=float(res.active_time_s),
            peak_force_n=float(res.peak_force_n),
        )
        return rec, res.trajectory

    def close(self) -> None:
        self.world.close()
