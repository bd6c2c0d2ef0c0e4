"""Typed configs of the perception runtime (every key documented in configs/runtime/*.yaml).

``PipelineConfig``: the deployed pipeline (model, obstacle classes, localisation method,
camera rate and latency, gating and tracking, injected faults).
``RuntimePerceptionConfig``: the detector perception: the pipeline, its frame source
(``source.type``: :mod:`vlink.runtime.sources`), and where it runs.
``TransportConfig``: the TCP link between ``vlink perceive`` and the controller's process.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, field_validator

from vlink.config import Config, validate_config
from vlink.errors import ConfigError
from vlink.localizer.registry import MethodName
from vlink.runtime.sources.kinect_sim import KinectSimConfig
from vlink.runtime.sources.registry import FrameSourceConfig
from vlink.runtime.tracking import TrackingConfig
from vlink.runtime.transport import LOOPBACK_HOSTS

Method = MethodName  #: a registered localisation method (vlink.localizer.registry)


class FaultConfig(Config):
    """Faults injected into the perception output (tests and robustness runs).

    ``drop_frac``: fraction of frames lost (never published); ``extra_latency_s``: added to
    the pipeline's latency; ``false_per_frame``: mean number (Poisson) of false detections
    added to each frame, boxes of the obstacle class at random spots of the image;
    ``misclass_frac``: fraction of non-obstacle detections relabelled as the first obstacle
    class; ``garbage_frac`` (``vlink perceive`` only): fraction of estimates replaced on the
    socket by garbage (random bytes, a truncated frame, malformed JSON, a huge length).
    Their randomness comes from the generator the perception is given.
    """

    drop_frac: float = Field(0.0, ge=0.0, lt=1.0)
    extra_latency_s: float = Field(0.0, ge=0.0, le=5.0)
    false_per_frame: float = Field(0.0, ge=0.0, le=20.0)
    misclass_frac: float = Field(0.0, ge=0.0, le=1.0)
    garbage_frac: float = Field(0.0, ge=0.0, le=1.0)


class PipelineConfig(Config):
    """The deployed perception: RGB-D frame -> detector -> localiser -> world estimate.

    ``method`` localises detections of the obstacle classes; ``others_method`` the other
    balls, which only feed the tracks' class vote (a cheaper method does: the default
    ``bbox_center+bc`` reads the box centre's depth; the costs are in docs/localizer.md).

    ``pipelined`` (in process): frame k is detected, localised and tracked in a worker
    thread while the controller steps on and renders frame k+1; its estimates are collected
    when they are due (``t_k + latency_s``), so an episode is the same as without, only
    faster (onnxruntime and the renderer leave Python's lock while they work).

    Staleness is the controller's business (``controller.stale_after_s`` and
    ``controller.stale_policy``): each estimate carries the stamp of the frame that last saw
    the obstacle (docs/runtime.md, "When perception goes quiet").
    """

    model: str = "models/yolov2_balls.onnx"
    threads: int = Field(1, ge=1, le=16)
    conf_threshold: float | None = Field(None, gt=0.0, lt=1.0)
    obstacle_classes: tuple[str, ...] = ("blue_ball",)
    method: Method = "sphere"
    others_method: Method = "bbox_center+bc"
    rate_hz: float = Field(30.0, gt=0.0, le=120.0)
    latency_s: float = Field(0.05, ge=0.0, le=5.0)
    pipelined: bool = True
    sigma_floor_m: float = Field(0.003, ge=0.0, le=0.5)
    tracking: TrackingConfig = TrackingConfig()
    faults: FaultConfig = FaultConfig()

    @field_validator("obstacle_classes")
    @classmethod
    def _nonempty(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        if not v or not all(v):
            raise ConfigError("obstacle_classes must name at least one class")
        return v


class TransportConfig(Config):
    """``host`` (loopback only) and ``port`` of ``vlink perceive``; ``frame_timeout_s``: how
    long the controller waits for the estimate of a frame before counting it as dropped;
    ``reconnect_s``: retry period when the perception process is down; ``connect_wait_s``:
    how long a study (``vlink run`` / ``experiment`` / ``demo``) waits at its start for
    ``vlink perceive`` to answer before it stops with an error (a study without its
    perception server would run every episode blind; 0: no check, the study starts anyway
    and counts the frames of a missing server as dropouts). The server itself ignores
    ``reconnect_s`` and ``connect_wait_s``."""

    host: str = "127.0.0.1"
    port: int = Field(5555, ge=1, le=65535)
    frame_timeout_s: float = Field(0.5, gt=0.0, le=30.0)
    reconnect_s: float = Field(0.1, gt=0.0, le=10.0)
    connect_wait_s: float = Field(15.0, ge=0.0, le=600.0)

    @field_validator("host")
    @classmethod
    def _loopback(cls, v: str) -> str:
        if v not in LOOPBACK_HOSTS:
            raise ConfigError(f"must be a loopback address ({', '.join(LOOPBACK_HOSTS)})")
        return v


class RuntimePerceptionConfig(PipelineConfig):
    """:class:`PipelineConfig` plus its frame source and where the pipeline runs
    (``inprocess`` or ``tcp``). ``source``: one of :data:`vlink.runtime.sources.SOURCES`,
    chosen by ``type`` (default the simulated Kinect v2, ``kinect_sim``); with ``mode: tcp``
    the source is ``vlink perceive``'s."""

    source: FrameSourceConfig = KinectSimConfig()
    mode: Literal["inprocess", "tcp"] = "inprocess"
    detector_kind: Literal["onnx", "color"] = "onnx"
    transport: TransportConfig = TransportConfig()

    @field_validator("source", mode="before")
    @classmethod
    def _simulated_unless_said(cls, v: Any) -> Any:
        # `source.renderer=tiny` alone names the default source's key: the simulated Kinect
        if isinstance(v, dict) and "type" not in v:
            return {"type": "kinect_sim", **v}
        return v


def runtime_config(section: Any) -> RuntimePerceptionConfig:
    """The detector perception's config from the study's perception section: its typed
    ``detector``, with the section's ``rate_hz`` / ``delay_s`` standing for ``rate_hz`` /
    ``latency_s`` where they were set to other than their defaults and ``detector`` does
    not set those (:mod:`vlink.runtime.perception`'s docstring); errors name
    ``perception.detector``."""
    det: RuntimePerceptionConfig = section.detector
    fields = type(section).model_fields
    update = {
        dst: getattr(section, src)
        for src, dst in (("rate_hz", "rate_hz"), ("delay_s", "latency_s"))
        if dst not in det.model_fields_set
        and src in section.model_fields_set
        and getattr(section, src) != fields[src].default
    }
    if not update:
        return det
    data = {**det.model_dump(exclude_unset=True), **update}
    return validate_config(RuntimePerceptionConfig, data, source="perception.detector")
