"""Torch-backed detector: a checkpoint behind the :class:`~vlink.detector.detection.Detector`
interface (same preprocessing and post-processing as :class:`OnnxDetector`)."""

from __future__ import annotations

import os

import numpy as np
import torch

from vlink.detector.checkpoint import load_checkpoint, model_from_checkpoint
from vlink.detector.model import PostConfig, YoloV2
from vlink.detector.postprocess import RawDetector


class TorchDetector(RawDetector):
    """``TorchDetector(model, class_names, input_size, post)`` or ``.from_checkpoint(path)``."""

    def __init__(
        self,
        model: YoloV2,
        class_names: list[str],
        input_size: tuple[int, int],
        post: PostConfig | None = None,
        device: str | torch.device = "cpu",
    ) -> None:
        self.model = model.eval().to(device)
        self.device = torch.device(device)
        self.class_names = list(class_names)
        self.input_size = (int(input_size[0]), int(input_size[1]))
        post = post or PostConfig()
        self.conf_threshold = post.conf_threshold
        self.nms_iou = post.nms_iou
        self.max_det = post.max_det

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike[str], device: str = "cpu") -> TorchDetector:
        model, mcfg, pcfg, names = model_from_checkpoint(load_checkpoint(path))
        return cls(model, names, mcfg.input_size, pcfg, device)

    @classmethod
    def from_onnx(cls, path: str | os.PathLike[str], device: str = "cpu") -> TorchDetector:
        """The network of an exported file, run by torch (:mod:`vlink.detector.onnx_twin`),
        with the file's class names, input size and operating point."""
        from vlink.detector.onnx_runtime import OnnxDetector
        from vlink.detector.onnx_twin import model_from_onnx

        det = OnnxDetector(path, threads=1)
        m = det.meta
        post = PostConfig(conf_threshold=m.conf_threshold, nms_iou=m.nms_iou, max_det=m.max_det)
        return cls(model_from_onnx(det), m.class_names, m.input_size, post, device)

    @torch.no_grad()
    def raw(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Network outputs (raw, boxes, scores) as numpy for a preprocessed batch x."""
        raw = self.model(torch.from_numpy(x).to(self.device))
        boxes, scores = self.model.decode(raw)
        return raw.cpu().numpy(), boxes.cpu().numpy(), scores.cpu().numpy()
