"""Typed configs of the shared controller: the arm, the control law, whole-arm protection,
feedback.

Every key is documented in ``configs/sim/teleop.yaml``. Validation happens once, at
load (:func:`vlink.config.load_config`); the models are frozen afterwards.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator, model_validator

from vlink.config import Config
from vlink.errors import ConfigError

Vec3 = tuple[float, float, float]


class ArmConfig(Config):
    """The slave arm: tool point and control rate."""

    tool_offset: Vec3 = (0.0, 0.0, 0.145)
    tool_radius_m: float = Field(0.025, gt=0, le=0.2)
    control_rate_hz: float = Field(500.0, ge=100, le=5000)


class WholeArmConfig(Config):
    """Whole-arm protection (:mod:`vlink.controller.whole_arm`): a velocity damper per
    capsule-ball pair, ḋ ≥ −ξ (d − d_s) / (d_i − d_s), solved as a QP after eq. (5)."""

    enabled: bool = True
    margin_m: float = Field(0.02, ge=0, le=0.2)
    influence_m: float = Field(0.12, gt=0, le=1.0)
    approach_speed: float = Field(0.3, gt=0, le=5)
    sigma_gain: float = Field(3.0, ge=0, le=10)
    age_speed: float = Field(0.02, ge=0, le=5)
    speed_uncertainty: float = Field(0.2, ge=0, le=5)
    max_inflation_m: float = Field(0.15, ge=0, le=1.0)
    max_extrapolation_s: float = Field(1.0, ge=0, le=10)
    orientation_weight: float = Field(1.0, ge=0, le=100)
    nullspace_weight: float = Field(1e-3, gt=0, le=10)
    block_gain: float = Field(30.0, ge=0, le=500)
    unknown_radius_m: float = Field(0.1, gt=0, le=1.0)

    @model_validator(mode="after")
    def _band(self) -> WholeArmConfig:
        if self.influence_m <= self.margin_m:
            raise ConfigError(
                f"whole_arm.influence_m={self.influence_m:g} must exceed "
                f"whole_arm.margin_m={self.margin_m:g}: the damper acts between the two"
            )
        return self


class ControllerConfig(Config):
    """Eq. (1), (5), (6) and everything the paper leaves open (docs/design.md)."""

    threshold_m: float = Field(0.175, gt=0.02, le=1.0)
    k_lin: float = Field(1.0, gt=0, le=10)
    k_ori: float = Field(5.0, ge=0, le=100)
    lam_max: float = Field(0.05, ge=0, le=1)
    lam_min: float = Field(0.001, ge=0, le=1)
    manipulability_w0: float = Field(0.01, gt=0)
    virtual_weight: float = Field(0.001, gt=0, le=100)
    arm_metric: Literal["cartesian", "joint"] = "cartesian"
    arm_metric_reg: float = Field(1e-3, gt=0, le=1)
    m_gain: float = Field(1.0, gt=0, le=10)
    hold_orientation: bool = True
    drift_gain: float = Field(10.0, ge=0, le=200)
    drift_max_speed: float = Field(0.3, gt=0, le=5)
    activate_cos: float = Field(0.0, ge=-1, le=1)
    release_cos: float = Field(0.1, ge=0, le=1)
    release_margin_m: float = Field(0.03, gt=0, le=0.5)
    bias_ratio: float = Field(1.0, ge=0, le=10)
    bias_direction: Vec3 = (0.0, 0.0, 1.0)
    min_elevation_deg: float = Field(-15.0, ge=-90, le=0)
    command_max_speed: float = Field(0.5, gt=0, le=5)
    command_deadband: float = Field(1e-4, ge=0)
    stale_after_s: float = Field(0.25, gt=0)
    stale_policy: Literal["hold", "stop"] = "hold"
    joint_limit_margin_deg: float = Field(2.0, ge=0, le=20)
    reanchor_rad: float = Field(0.5, gt=0, le=1.2)
    bias_choice: Literal["roomy", "fixed"] = "roomy"
    whole_arm: WholeArmConfig = WholeArmConfig()

    @model_validator(mode="after")
    def _hysteresis(self) -> ControllerConfig:
        if self.release_cos < 0 or -self.release_cos > self.activate_cos:
            raise ConfigError("need -release_cos <= activate_cos (a hysteresis band)")
        if not any(abs(c) > 0 for c in self.bias_direction):
            raise ConfigError("bias_direction must not be the zero vector")
        return self


class FeedbackConfig(Config):
    """Eq. (6): damper gains (diagonal of K_m) and the device's force limit."""

    damping: Vec3 = (30.0, 30.0, 30.0)
    f_max: float = Field(12.0, gt=0, le=100)

    @field_validator("damping")
    @classmethod
    def _positive(cls, v: Vec3) -> Vec3:
        if any(not x > 0 for x in v):
            raise ConfigError("damping gains must be > 0")
        return v
