"""Detector-backed obstacle perception for the controller (``perception_kind: detector``).

:func:`make_detector_perception` is what the study's perception factory calls for the
detector: with ``mode: inprocess`` a :class:`~vlink.runtime.detector_perception.
DetectorPerception` (frames from ``cfg.source``, analysed in this process), with
``mode: tcp`` a :class:`~vlink.runtime.remote_perception.RemotePerception` (the analysis in
``vlink perceive``). ``cfg`` is the typed detector config, or the study's perception section
whose ``detector`` it takes (:func:`vlink.runtime.config.runtime_config`: the section's
``rate_hz`` / ``delay_s``, where the user set them to other than the section's defaults,
stand for ``rate_hz`` / ``latency_s`` unless ``detector`` sets those).

Either way each :class:`~vlink.controller.perception.ObstacleEstimate` carries the stamp of
the frame that last *saw* the obstacle; once older than the controller's ``stale_after_s``
it is stale and the controller's ``stale_policy`` applies (docs/runtime.md).

The parts, one job a module: :mod:`~vlink.runtime.perception_stats` (scoring against the
truth), :mod:`~vlink.runtime.model_path` (the model file), :mod:`~vlink.runtime.caches`
(the process-wide view, detector, worker and connection), :mod:`~vlink.runtime.ticks` (the
camera's clock and release queue), the two perceptions, and this factory; the names other
modules import from here are listed in ``__all__``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vlink.runtime.caches import (
    _VIEWS,
    shared_client,
    shared_detector,
    shared_view,
    shared_worker,
)
from vlink.runtime.config import PipelineConfig, RuntimePerceptionConfig, runtime_config
from vlink.runtime.detector_perception import DetectorPerception
from vlink.runtime.model_path import load_detector, resolve_model
from vlink.runtime.perception_stats import PerceptionStats, in_image, to_estimates, world_balls
from vlink.runtime.remote_perception import RemotePerception, wait_for_server
from vlink.runtime.ticks import Ticks

__all__ = [
    "_VIEWS",
    "DetectorPerception",
    "PerceptionStats",
    "PipelineConfig",
    "RemotePerception",
    "RuntimePerceptionConfig",
    "Ticks",
    "in_image",
    "load_detector",
    "make_detector_perception",
    "resolve_model",
    "runtime_config",
    "shared_client",
    "shared_detector",
    "shared_view",
    "shared_worker",
    "to_estimates",
    "wait_for_server",
    "world_balls",
]


def make_detector_perception(
    cfg: Any, rng: np.random.Generator
) -> DetectorPerception | RemotePerception:
    """The detector perception of ``cfg`` (module docstring), seeded by ``rng``."""
    rc = cfg if isinstance(cfg, RuntimePerceptionConfig) else runtime_config(cfg)
    if rc.mode == "tcp":
        return RemotePerception(rc)
    return DetectorPerception(rc, rng)
