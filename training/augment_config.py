"""The typed config of the training augmentation (:mod:`vlink.training.augment`).

A light module (pydantic only, no torch), so that ``vlink train``'s config is validated
before torch is imported.
"""

from __future__ import annotations

from pydantic import Field, field_validator

from vlink.config import Config
from vlink.errors import ConfigError


class AugmentConfig(Config):
    """Augmentation of training images (all off with ``enabled=false``)."""

    enabled: bool = True
    hue: float = Field(0.015, ge=0, le=0.5)  #: hue shift, fraction of the circle (+-)
    saturation: float = Field(0.4, ge=0, lt=1)  #: saturation gain in 1 +- this
    value: float = Field(0.3, ge=0, lt=1)  #: value (exposure) gain in 1 +- this
    flip_lr: float = Field(0.5, ge=0, le=1)  #: probability of a left-right flip
    scale: tuple[float, float] = (0.8, 1.25)  #: affine scale range
    translate: float = Field(0.1, ge=0, le=0.5)  #: affine shift, fraction of the size
    min_box: float = Field(3.0, ge=1)  #: boxes smaller than this [px] after the crop go

    @field_validator("scale")
    @classmethod
    def _scale_range(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not 0 < v[0] <= v[1]:
            raise ConfigError(f"must be 0 < low <= high, got {list(v)}")
        return v
