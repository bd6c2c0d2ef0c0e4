"""vlink.detector: YOLOv2 (Darknet-19 and tiny), decode + NMS, ONNX export, runtime.

Self-contained: it never imports vlink.training (the checkpoint flows training -> detector;
the code depends the other way round).

The torch side (the model, its checkpoints, export, ``TorchDetector``) is imported on
first use (PEP 562), so the deployed path, ``OnnxDetector`` with numpy, OpenCV and
onnxruntime, does not import torch (3.3 s of a cold start here). The names whose module
shares their name (``preprocess``) are imported here: once ``vlink.detector.preprocess``
is imported, Python binds the package's attribute to the module.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from vlink.detector.detection import Detection, Detector
from vlink.detector.onnx_runtime import OnnxDetector
from vlink.detector.preprocess import LetterboxInfo, preprocess

if TYPE_CHECKING:
    from vlink.detector.box_coder import BoxCoder
    from vlink.detector.checkpoint import (
        load_checkpoint,
        model_from_checkpoint,
        save_checkpoint,
    )
    from vlink.detector.export import export_model
    from vlink.detector.model import ModelConfig, PostConfig, YoloV2, build_model
    from vlink.detector.torch_detector import TorchDetector

#: the torch side's public names -> the module that defines each
_TORCH_SIDE = {
    "BoxCoder": "box_coder",
    "ModelConfig": "model",
    "PostConfig": "model",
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
