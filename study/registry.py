"""The study's registries, filled here and nowhere else: robots, operators, perceptions.

Each kind is a :class:`vlink.registry.Registry`; adding a part is one new file (its config
class with a ``type`` literal, and the part) plus one ``register`` line below. The registry
test (tests/test_core_registries.py) builds and exercises every entry of every kind.

- :data:`ROBOTS`: ``make(cfg, arm, q0)`` → a :class:`vlink.controller.protocols.Robot`.
- :data:`OPERATORS`: ``make(cfg, operator_cfg, goal, rng, obstacles, tool_radius)`` → an
  :class:`vlink.controller.protocols.Operator` (a simulated person at the master).
- :data:`PERCEPTIONS`: ``make(cfg, perception_cfg, rng)`` → an
  :class:`vlink.controller.perception.ObstaclePerception`.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

from vlink.config import Config
from vlink.controller.perception import ObstaclePerception
from vlink.controller.protocols import Operator, Robot
from vlink.registry import Registry
from vlink.study.operators import SimulatedOperator
from vlink.study.robot_kinematic import KinematicRobot, KinematicRobotConfig


class DirectOperatorConfig(Config):
    """``direct``: heads at the goal (vlink.study.operators; parameters in ``operator:``)."""

    type: Literal["direct"] = "direct"


class CarefulOperatorConfig(Config):
    """``careful``: detours round its own guess of each obstacle, slowing near it."""

    type: Literal["careful"] = "careful"


class OraclePerceptionConfig(Config):
    """``oracle``: the true obstacles with noise, delay and rate from ``perception:``."""

    type: Literal["oracle"] = "oracle"


class DetectorPerceptionConfig(Config):
    """``detector``: the Kinect frame, the ONNX detector and the localiser in the loop."""

    type: Literal["detector"] = "detector"


def _scripted(cfg: Config, op_cfg: Any, goal: Any, rng: np.random.Generator,
              obstacles: tuple = (), tool_radius: float = 0.025) -> SimulatedOperator:  # fmt: skip
    return SimulatedOperator(cfg.type, goal, op_cfg, rng, obstacles, tool_radius)


def _oracle(cfg: Config, p_cfg: Any, rng: np.random.Generator) -> ObstaclePerception:
    from vlink.study.perception import OraclePerception

    return OraclePerception(p_cfg.noise_sigma_m, p_cfg.delay_s, p_cfg.rate_hz, rng)


def _detector(cfg: Config, p_cfg: Any, rng: np.random.Generator) -> ObstaclePerception:
    from vlink.runtime.perception import make_detector_perception

    return make_detector_perception(p_cfg, rng)


ROBOTS: Registry[Robot] = Registry("robot")
ROBOTS.register(KinematicRobotConfig, KinematicRobot.from_config)

OPERATORS: Registry[Operator] = Registry("operator")
OPERATORS.register(DirectOperatorConfig, _scripted)
OPERATORS.register(CarefulOperatorConfig, _scripted)

PERCEPTIONS: Registry[ObstaclePerception] = Registry("perception")
PERCEPTIONS.register(OraclePerceptionConfig, _oracle)
PERCEPTIONS.register(DetectorPerceptionConfig, _detector)
