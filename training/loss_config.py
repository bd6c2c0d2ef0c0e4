"""The typed config of the region loss (:mod:`vlink.training.loss`).

A light module (pydantic only, no torch), so that ``vlink train``'s config is validated
before torch is imported.
"""

from __future__ import annotations

from pydantic import Field

from vlink.config import Config


class LossConfig(Config):
    """Scales of the region loss (Darknet's names and yolov2-tiny defaults)."""

    coord_scale: float = Field(1.0, ge=0)
    object_scale: float = Field(5.0, ge=0)
    noobject_scale: float = Field(1.0, ge=0)
    class_scale: float = Field(1.0, ge=0)
    ignore_thresh: float = Field(0.6, ge=0, le=1)
    prior_scale: float = Field(0.01, ge=0)
    prior_images: int = Field(12800, ge=0)
