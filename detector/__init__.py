"""vlink.detector: YOLOv2 (Darknet-19 and tiny), decode + NMS, ONNX export, runtime.

Self-contained: it never imports vlink.training (the checkpoint flows training -> detector;
the code depends the other way round).
"""

from vlink.detector.box_coder import BoxCoder
from vlink.detector.checkpoint import load_checkpoint, model_from_checkpoint, save_checkpoint
from vlink.detector.detection import Detection, Detector
from vlink.detector.export import export_model
from vlink.detector.model import ModelConfig, PostConfig, YoloV2, build_model
from vlink.detector.onnx_runtime import OnnxDetector
from vlink.detector.preprocess import LetterboxInfo, preprocess
from vlink.detector.torch_detector import TorchDetector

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
