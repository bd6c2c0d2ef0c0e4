"""Typed config of ``vlink synth`` (every key documented in configs/data/kinect2_balls.yaml).

Sections: ``camera`` (Kinect v2 intrinsics, renderer), ``camera_pose`` (jitter of the mount),
``balls``, ``distractors``, ``arm``, ``appearance`` (colours, textures, light) and ``noise``
(the Kinect v2 depth model of :mod:`vlink.data.kinect`). ``frames`` is the total over the
splits, shared out by ``splits`` proportions; ``seed`` fixes every frame's randomness.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator, model_validator

from vlink.config import Config
from vlink.data.workspace import BALL_COLORS
from vlink.errors import ConfigError
from vlink.limits import MAX_FRAMES

SPLITS = ("train", "val", "test")


class BallClass(Config):
    """One ball class: its COCO category name and base colour (RGB in 0..1)."""

    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_\-]+$")
    rgb: tuple[float, float, float]

    @field_validator("rgb")
    @classmethod
    def _rgb_range(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if not all(0.0 <= c <= 1.0 for c in v):
            raise ConfigError("colour components must be in [0, 1]")
        return v


def _default_classes() -> list[BallClass]:
    return [BallClass(name=n, rgb=c) for n, c in BALL_COLORS.items()]


class CameraConfig(Config):
    width: int = Field(512, gt=0, le=4096)
    height: int = Field(424, gt=0, le=4096)
    fx: float = Field(365.0, gt=0)
    fy: float = Field(365.0, gt=0)
    cx: float = 255.5
    cy: float = 211.5
    near: float = Field(0.4, gt=0)
    far: float = Field(8.0, gt=0)
    renderer: Literal["auto", "egl", "tiny"] = "auto"

    @model_validator(mode="after")
    def _near_far(self) -> CameraConfig:
        if self.far <= self.near:
            raise ConfigError(f"far ({self.far}) must exceed near ({self.near})")
        return self


class CameraPoseConfig(Config):
    eye_jitter_m: float = Field(0.08, ge=0)
    target_jitter_m: float = Field(0.10, ge=0)
    roll_jitter_deg: float = Field(3.0, ge=0)


class BallsConfig(Config):
    count_min: int = Field(1, ge=0)
    count_max: int = Field(6, ge=0, le=32)
    radius_min: float = Field(0.03, gt=0)
    radius_max: float = Field(0.10, gt=0)
    radius_step: float = Field(0.0005, gt=0)
    in_air_fraction: float = Field(0.35, ge=0, le=1)
    reach_m: float = Field(0.80, gt=0)
    color_jitter: float = Field(0.06, ge=0, le=0.5)
    min_visible_pixels: int = Field(40, ge=1)
    mesh_subdivisions: int = Field(3, ge=2, le=6)

    @model_validator(mode="after")
    def _ranges(self) -> BallsConfig:
        if self.count_max < self.count_min:
            raise ConfigError(f"count_max ({self.count_max}) < count_min ({self.count_min})")
        if self.radius_max < self.radius_min:
            raise ConfigError(f"radius_max ({self.radius_max}) < radius_min ({self.radius_min})")
        return self


class DistractorsConfig(Config):
    count_min: int = Field(0, ge=0)
    count_max: int = Field(3, ge=0, le=32)
    size_min: float = Field(0.03, gt=0)
    size_max: float = Field(0.15, gt=0)
    ball_colored_fraction: float = Field(0.3, ge=0, le=1)

    @model_validator(mode="after")
    def _ranges(self) -> DistractorsConfig:
        if self.count_max < self.count_min:
            raise ConfigError(f"count_max ({self.count_max}) < count_min ({self.count_min})")
        if self.size_max < self.size_min:
            raise ConfigError(f"size_max ({self.size_max}) < size_min ({self.size_min})")
        return self


class ArmConfig(Config):
    randomize: bool = True
    range_fraction: float = Field(0.6, ge=0, le=1)


class AppearanceConfig(Config):
    texture_prob: float = Field(0.5, ge=0, le=1)
    shadow_prob: float = Field(0.7, ge=0, le=1)
    light_strength_min: float = Field(0.6, gt=0)
    light_strength_max: float = Field(1.2, gt=0)
    ambient_min: float = Field(0.4, ge=0, le=1)
    ambient_max: float = Field(0.8, ge=0, le=1)
    rgb_noise_std: float = Field(2.0, ge=0)

    @model_validator(mode="after")
    def _ranges(self) -> AppearanceConfig:
        for lo, hi in (
            ("light_strength_min", "light_strength_max"),
            ("ambient_min", "ambient_max"),
        ):
            if getattr(self, hi) < getattr(self, lo):
                raise ConfigError(f"{hi} ({getattr(self, hi)}) < {lo} ({getattr(self, lo)})")
        return self


class AxialNoise(Config):
    enabled: bool = True
    scale: float = Field(1.0, ge=0)


class LateralNoise(Config):
    enabled: bool = True
    sigma_px: float = Field(1.6, ge=0)


class FlyingPixels(Config):
    enabled: bool = True
    edge_threshold_m: float = Field(0.05, gt=0)
    prob: float = Field(0.5, ge=0, le=1)


class Dropout(Config):
    enabled: bool = True
    min_range_m: float = Field(0.5, ge=0)
    max_range_m: float = Field(4.5, gt=0)
    max_incidence_deg: float = Field(80.0, gt=0, le=90)
    random_prob: float = Field(0.002, ge=0, le=1)

    @model_validator(mode="after")
    def _range(self) -> Dropout:
        if self.max_range_m <= self.min_range_m:
            raise ConfigError(
                f"max_range_m ({self.max_range_m}) must exceed min_range_m ({self.min_range_m}): "
                "no depth would be valid"
            )
        return self


class Quantization(Config):
    enabled: bool = True
    step_m: float = Field(0.001, gt=0)


class NoiseConfig(Config):
    """Kinect v2 depth noise; ``enabled=false`` switches every part off at once."""

    enabled: bool = True
    axial: AxialNoise = AxialNoise()
    lateral: LateralNoise = LateralNoise()
    flying_pixels: FlyingPixels = FlyingPixels()
    dropout: Dropout = Dropout()
    quantization: Quantization = Quantization()


class SplitsConfig(Config):
    train: float = Field(0.8, ge=0)
    val: float = Field(0.1, ge=0)
    test: float = Field(0.1, ge=0)

    @model_validator(mode="after")
    def _positive_total(self) -> SplitsConfig:
        if self.train + self.val + self.test <= 0:
            raise ConfigError("split proportions must not all be 0")
        return self


class SynthConfig(Config):
    """Everything that decides a synthesised dataset's bytes (workers and shards do not)."""

    seed: int = Field(0, ge=0)
    frames: int = Field(1000, ge=1, le=MAX_FRAMES)
    splits: SplitsConfig = SplitsConfig()
    classes: list[BallClass] = Field(default_factory=_default_classes)
    camera: CameraConfig = CameraConfig()
    camera_pose: CameraPoseConfig = CameraPoseConfig()
    balls: BallsConfig = BallsConfig()
    distractors: DistractorsConfig = DistractorsConfig()
    arm: ArmConfig = ArmConfig()
    appearance: AppearanceConfig = AppearanceConfig()
    noise: NoiseConfig = NoiseConfig()

    @field_validator("classes")
    @classmethod
    def _classes(cls, v: list[BallClass]) -> list[BallClass]:
        if not v:
            raise ConfigError("at least one ball class is needed")
        names = [c.name for c in v]
        if len(set(names)) != len(names):
            raise ConfigError(f"class names must be unique, got {names}")
        return v

    @property
    def class_names(self) -> list[str]:
        return [c.name for c in self.classes]
