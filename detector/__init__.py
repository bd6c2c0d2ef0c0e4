"""vlink.detector: YOLOv2 (Darknet-19 and tiny), decode + NMS, ONNX export, runtime.

Self-contained: it never imports vlink.training (the checkpoint flows training -> detector;
the code depends the other way round).

The torch side (the model, its checkpoints, export, ``TorchDetector``) and
``OnnxDetector`` (onnxruntime) are imported on first use (PEP 562), so the deployed path,
``OnnxDetector`` with numpy, OpenCV and onnxruntime, does not import torch (most of a cold
start: benchmarks/bench_startup.py), and ``vlink.detector.postprocess`` (the one box IoU,
which the localiser's evaluation shares) imports neither. The names whose module
shares their name (``preprocess``) are imported here: once ``vlink.detector.preprocess``
is imported, Python binds the package's attribute to the module.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from vlink.detector.detection import Detection, Detector
from vlink.detector.preprocess import LetterboxInfo, preprocess

if TYPE_CHECKING:
    from vlink.detector.box_coder import BoxCoder
    from vlink.detector.checkpoint import (
        load_checkpoint,
        model_from_checkpoint,
        save_checkpoint,
    )
    from vlink.detector.export import export_model
    from vlink.detector.model import YoloV2, build_model
    from vlink.detector.model_config import ModelConfig, PostConfig
    from vlink.detector.onnx_runtime import OnnxDetector
    from vlink.detector.torch_detector import TorchDetector

#: the names imported on first use (the torch side, and onnxruntime's) -> their module
_TORCH_SIDE = {
    "BoxCoder": "box_coder",
    "ModelConfig": "model_config",
    "OnnxDetector": "onnx_runtime",
    "PostConfig": "model_config",
    "TorchDetector": "torch_detector",
    "YoloV2": "model",
    "build_model": "model",
    "export_model": "export",
    "load_checkpoint": "checkpoint",
    "model_from_checkpoint": "checkpoint",
    "save_checkpoint": "checkpoint",
}


def __getattr__(name: str) -> Any:
    if name not in _TORCH_SIDE:
        raise AttributeError(f"module 'vlink.detector' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"vlink.detector.{_TORCH_SIDE[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_TORCH_SIDE])


__all__ = [
    "BoxCoder",
    "Detection",
    "Detector",
    "LetterboxInfo",
    "ModelConfig",
    "OnnxDetector",
    "PostConfig",
    "TorchDetector",
    "YoloV2",
    "build_model",
    "export_model",
    "load_checkpoint",
    "model_from_checkpoint",
    "preprocess",
    "save_checkpoint",
]
