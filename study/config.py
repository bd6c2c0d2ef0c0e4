"""Typed configs of the simulated teleoperation study: operators, perception, scenes, episodes.

Every key is documented in ``configs/sim/teleop.yaml``. Validation happens once, at
load (:func:`vlink.config.load_config`); the models are frozen afterwards.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator, model_validator

from vlink.config import Config
from vlink.controller.config import ArmConfig, ControllerConfig, FeedbackConfig, Vec3
from vlink.errors import ConfigError
from vlink.runtime.config import RuntimePerceptionConfig, runtime_config


class OperatorConfig(Config):
    """Simulated operators behind the MasterDevice interface."""

    speed: float = Field(0.15, gt=0, le=1.0)
    approach_gain: float = Field(1.5, gt=0, le=20)
    reaction_delay_s: float = Field(0.15, ge=0, le=2)
    rate_hz: float = Field(100.0, gt=0, le=1000)
    heading_noise: float = Field(0.15, ge=0, le=2)
    noise_tau_s: float = Field(0.5, gt=0)
    guess_sigma_m: float = Field(0.02, ge=0, le=0.5)
    careful_margin_m: float = Field(0.10, ge=0, le=1)
    careful_speed_factor: float = Field(0.85, gt=0, le=1.5)


class PerceptionConfig(Config):
    """The study's perception: the oracle's noise, delay and rate, and the detector
    perception's typed config (:class:`vlink.runtime.config.RuntimePerceptionConfig`: the
    pipeline, its frame source, where it runs). With ``perception_kind: detector`` the
    section's ``rate_hz`` / ``delay_s``, where set to other than their defaults and not set
    in ``detector``, are the detector's ``rate_hz`` / ``latency_s`` (merged once, at load)."""

    noise_sigma_m: float = Field(0.0, ge=0, le=0.5)
    delay_s: float = Field(0.0, ge=0, le=2)
    rate_hz: float = Field(30.0, gt=0, le=1000)
    detector: RuntimePerceptionConfig = RuntimePerceptionConfig()


class ClutterConfig(Config):
    """The wide scene distribution (``scene.kind: clutter``, :func:`vlink.study.scene.
    sample_clutter_scene`): several balls anywhere round the arm's route, some moving."""

    balls: tuple[int, int] = (1, 4)
    radius_m: tuple[float, float] = (0.04, 0.08)
    height_m: tuple[float, float] = (0.30, 0.60)
    start_range_m: tuple[float, float] = (0.45, 0.65)
    start_angle_deg: tuple[float, float] = (-65.0, -35.0)
    goal_range_m: tuple[float, float] = (0.45, 0.65)
    goal_angle_deg: tuple[float, float] = (0.0, 30.0)
    placement_weights: dict[str, float] = Field(
        default_factory=lambda: {
            "path": 3.0, "above": 2.0, "below": 1.0, "base": 1.0, "outward": 1.0, "table": 1.0,
        }
    )  # fmt: skip
    offset_m: tuple[float, float] = (0.0, 0.25)
    moving_fraction: float = Field(0.3, ge=0, le=1)
    speed_mps: tuple[float, float] = (0.05, 0.3)
    start_clearance_m: float = Field(0.03, ge=0, le=0.5)
    blind_s: float = Field(0.5, ge=0, le=5)

    @field_validator("balls")
    @classmethod
    def _counts(cls, v: tuple[int, int]) -> tuple[int, int]:
        if not 1 <= v[0] <= v[1] <= 8:
            raise ConfigError(f"need 1 <= low <= high <= 8 balls, got {v}")
        return v

    @field_validator("placement_weights")
    @classmethod
    def _placements(cls, v: dict[str, float]) -> dict[str, float]:
        known = {"path", "above", "below", "base", "outward", "table"}
        if unknown := set(v) - known:
            raise ConfigError(f"unknown placements {sorted(unknown)}; known: {sorted(known)}")
        if any(w < 0 for w in v.values()) or not sum(v.values()) > 0:
            raise ConfigError("placement weights must be >= 0 and not all 0")
        return v

    @field_validator("radius_m", "height_m", "start_range_m", "start_angle_deg", "goal_range_m",
                     "goal_angle_deg", "offset_m", "speed_mps")  # fmt: skip
    @classmethod
    def _range(cls, v: tuple[float, float]) -> tuple[float, float]:
        if v[0] > v[1]:
            raise ConfigError(f"range must be (low, high) with low <= high, got {v}")
        return v


class SceneConfig(Config):
    """The Fig. 7 workspace: start, goals and the randomised obstacle (``kind: paper``), or
    the wide distribution of ``clutter`` (``kind: clutter``)."""

    kind: Literal["paper", "clutter"] = "paper"
    clutter: ClutterConfig = ClutterConfig()

    start: Vec3 = (0.41, -0.41, 0.45)
    goals: dict[str, Vec3] = Field(
        default_factory=lambda: {
            "red_ball": (0.526, 0.245, 0.45),
            "yellow_ball": (0.56, 0.15, 0.45),
            "white_ball": (0.578, 0.05, 0.45),
        }
    )
    goal_radius_m: float = Field(0.03, gt=0, le=0.2)
    obstacle_radius_m: tuple[float, float] = (0.04, 0.08)
    obstacle_along: tuple[float, float] = (0.4, 0.6)
    obstacle_lateral: tuple[float, float] = (-0.6, 0.6)
    obstacle_vertical: tuple[float, float] = (-0.3, 0.3)
    obstacle_speed: float = Field(0.0, ge=0, le=1)

    @field_validator("obstacle_radius_m", "obstacle_along", "obstacle_lateral", "obstacle_vertical")
    @classmethod
    def _range(cls, v: tuple[float, float]) -> tuple[float, float]:
        if v[0] > v[1]:
            raise ConfigError(f"range must be (low, high) with low <= high, got {v}")
        return v

    @field_validator("obstacle_radius_m")
    @classmethod
    def _positive_radius(cls, v: tuple[float, float]) -> tuple[float, float]:
        if v[0] <= 0:
            raise ConfigError(f"obstacle radii must be > 0 m, got {v}")
        return v

    @field_validator("goals")
    @classmethod
    def _goals(cls, v: dict[str, Vec3]) -> dict[str, Vec3]:
        if not v:
            raise ConfigError("at least one goal is needed")
        return v


class ObstacleSpec(Config):
    """One ball of a scenes file: centre [x, y, z] (world, m), radius (m), velocity (m/s)."""

    center: Vec3
    radius: float = Field(gt=0, le=1.0)
    velocity: Vec3 = (0.0, 0.0, 0.0)


class SceneSpec(Config):
    """One scene of a scenes file (``vlink run --scenes FILE``): the tool point's start and
    goal [x, y, z] (world, m), the obstacles, and a free-form name kept in the results."""

    start: Vec3
    goal: Vec3
    obstacles: tuple[ObstacleSpec, ...] = ()
    name: str = ""


class EpisodeConfig(Config):
    """One episode's limits."""

    time_limit_s: float = Field(20.0, gt=0, le=600)
    goal_tolerance_m: float = Field(0.02, gt=0, le=0.5)


class TeleopConfig(Config):
    """``vlink run`` / ``vlink experiment``: everything of one simulated teleoperation study."""

    arm: ArmConfig = ArmConfig()
    controller: ControllerConfig = ControllerConfig()
    feedback: FeedbackConfig = FeedbackConfig()
    operator: OperatorConfig = OperatorConfig()
    perception: PerceptionConfig = PerceptionConfig()
    scene: SceneConfig = SceneConfig()
    episode: EpisodeConfig = EpisodeConfig()
    perception_kind: str = "oracle"
    operators: tuple[str, ...] = Field(("direct",), min_length=1)

    @field_validator("perception_kind")
    @classmethod
    def _registered_perception(cls, v: str) -> str:
        from vlink.study.registry import PERCEPTIONS

        if v not in PERCEPTIONS.names():
            raise ConfigError(
                f"unknown perception {v!r}; registered: {', '.join(PERCEPTIONS.names())}"
            )
        return v

    @field_validator("operators")
    @classmethod
    def _registered_operators(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        from vlink.study.registry import OPERATORS

        bad = [o for o in v if o not in OPERATORS.names()]
        if bad:
            raise ConfigError(
                f"unknown operator {bad[0]!r}; registered: {', '.join(OPERATORS.names())}"
            )
        return v

    avoidance: tuple[bool, ...] = Field((True,), min_length=1)

    @field_validator("operators", "avoidance")
    @classmethod
    def _each_once(cls, v: tuple) -> tuple:
        # a condition given twice ran twice and was counted as one of twice the episodes
        if len(set(v)) != len(v):
            raise ConfigError("names a condition twice")
        return v

    episodes: int = Field(4, ge=1, le=100000)
    scenes: tuple[SceneSpec, ...] = ()
    seed: int = Field(0, ge=0)
    workers: int = Field(0, ge=0, le=64)
    plot: bool = True

    @model_validator(mode="after")
    def _detector_rate_and_latency(self) -> TeleopConfig:
        # the section's rate and delay stand for the detector's where it does not set them
        # (PerceptionConfig's docstring): merged here, so every reader sees one config
        if self.perception_kind == "detector":
            merged = runtime_config(self.perception)
            if merged != self.perception.detector:
                perception = self.perception.model_copy(update={"detector": merged})
                object.__setattr__(self, "perception", perception)
        return self

    @model_validator(mode="after")
    def _threshold_clears_the_ball(self) -> TeleopConfig:
        # d is measured from the obstacle's centre: at or under its radius plus the tool's,
        # the virtual link holds the tool in the ball (with avoidance on, every episode hit it)
        # with whole-arm protection on, also beyond its margin: the chain would hold the tool
        # where the protection pushes it out, and the two would fight
        wa = self.controller.whole_arm
        margin = wa.margin_m if wa.enabled else 0.0
        r_max = max([self.scene.obstacle_radius_m[1] if self.scene.kind == "paper"
                     else self.scene.clutter.radius_m[1]]
                    + [b.radius for sc in self.scenes for b in sc.obstacles])  # fmt: skip
        reach = r_max + self.arm.tool_radius_m + margin
        if self.controller.threshold_m <= reach:
            raise ConfigError(
                f"controller.threshold_m={self.controller.threshold_m:g} m must exceed the "
                f"largest obstacle's radius plus the tool's plus whole_arm.margin_m ({r_max:g}"
                f" + {self.arm.tool_radius_m:g} + {margin:g} m): d is measured from the ball's "
                "centre, and the virtual link would hold the tool in the ball's margin"
            )
        return self
