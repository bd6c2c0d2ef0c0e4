"""Where the deployed detector's model is, and the detector built from it."""

from __future__ import annotations

from typing import TYPE_CHECKING

from vlink.assets import given_or_shipped
from vlink.detector import Detector

if TYPE_CHECKING:
    from vlink.runtime.config import PipelineConfig


def resolve_model(model: str) -> str:
    """``model`` as given if it exists, else the shipped file it names
    (:func:`vlink.assets.given_or_shipped`: ``models/yolov2_balls.onnx`` from any folder)."""
    return str(given_or_shipped(model, "model", quiet=True))


def load_detector(cfg: PipelineConfig, kind: str = "onnx") -> Detector:
    """The configured detector: ``kind`` ``onnx`` is the ONNX model at ``cfg.model``
    (repo-relative allowed), ``color`` the colour-threshold detector of the tests."""
    if kind == "color":
        from vlink.runtime.color_detector import ColorDetector

        return ColorDetector()
    from vlink.detector import OnnxDetector

    path = resolve_model(cfg.model)
    # no spin-waiting: between frames the detector's threads would take the renderer's cores
    return OnnxDetector(path, threads=cfg.threads, conf_threshold=cfg.conf_threshold, spin=False)
