"""The detector's typed configs: the network's shape and the deployed operating point.

A light module (pydantic only, no torch), so that a job's config is validated, and a bad
key reported, before torch is imported.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator, model_validator

from vlink.config import Config
from vlink.detector.strides import STRIDE
from vlink.errors import ConfigError


class ModelConfig(Config):
    """The network's shape."""

    arch: Literal["tiny", "darknet19"] = "tiny"
    #: channel multiplier of every layer (rounded to multiples of 8)
    width: float = Field(0.25, gt=0, le=2)
    #: network input (W, H) in pixels, multiples of 32; images are letterboxed onto it
    input_size: tuple[int, int] = (416, 352)
    num_anchors: int = Field(5, ge=1, le=16)
    #: input pixels per output cell: 32 is YOLOv2's; 16 or 8 (tiny only) for small objects
    stride: Literal[8, 16, 32] = 32
    #: tiny only: the seven 3x3 conv widths, replacing Darknet's (16 .. 1024) x width
    channels: tuple[int, int, int, int, int, int, int] | None = None

    @field_validator("input_size")
    @classmethod
    def _multiple_of_stride(cls, v: tuple[int, int]) -> tuple[int, int]:
        if any(s <= 0 or s % STRIDE for s in v):
            raise ConfigError(f"must be positive multiples of {STRIDE}, got {list(v)}")
        return v

    @model_validator(mode="after")
    def _darknet19_is_published(self) -> ModelConfig:
        if self.arch == "darknet19" and (self.stride != 32 or self.channels is not None):
            raise ConfigError("darknet19 takes neither stride nor channels (tiny only)")
        if self.channels is not None and min(self.channels) < 1:
            raise ConfigError(f"channels must be positive, got {list(self.channels)}")
        return self


class PostConfig(Config):
    """Operating point of the deployed detector (recorded in the ONNX metadata)."""

    conf_threshold: float = Field(0.25, ge=0, le=1)
    nms_iou: float = Field(0.45, gt=0, le=1)
    max_det: int = Field(100, ge=1)
