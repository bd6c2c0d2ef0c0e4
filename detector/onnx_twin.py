"""A torch YoloV2 that computes what an exported ONNX file computes, from the file alone.

``vlink export`` folds each batch norm into its convolution (in eval mode,
``BN(W * x) = W' * x + b'`` with ``W' = W gamma / sqrt(var + eps)`` and
``b' = beta - mean gamma / sqrt(var + eps)``), so the file holds one (W', b') pair per
conv and no BN statistics. The twin is the metadata's architecture (``arch``, ``width``,
``channels``, ``stride``, anchors) with each conv given W' and each BN made the identity
plus b' (mean 0, var 1, gamma = sqrt(1 + eps), beta = b'). Its use is to run a shipped
model where only torch can: eager latency against onnxruntime (benchmarks/bench_detector.py)
and re-export at another test-time input size (the network is fully convolutional).
"""

from __future__ import annotations

import numpy as np
import onnx
import torch
from onnx import numpy_helper

from vlink.detector.model import ModelConfig, YoloV2, build_model
from vlink.detector.onnx_runtime import OnnxDetector
from vlink.errors import ModelError

#: largest |torch raw - onnxruntime raw| a twin may show on its self-check (the export's own
#: check_export tolerance).
TWIN_ATOL = 1e-4


def model_from_onnx(det: OnnxDetector) -> YoloV2:
    """The eval-mode twin of ``det``'s network; ModelError if the graph's convolutions do
    not fit the metadata's architecture or the twin's raw grid drifts from onnxruntime's by
    more than :data:`TWIN_ATOL` on a random input."""
    meta = det.meta
    cfg = ModelConfig(
        arch=meta.arch,
        width=meta.width,
        input_size=meta.input_size,
        stride=meta.stride,
        channels=meta.channels,
    )
    model = build_model(cfg, len(meta.class_names), meta.anchors).eval()
    proto = onnx.load(str(det.path))
    inits = {i.name: numpy_helper.to_array(i) for i in proto.graph.initializer}
    convs = [n for n in proto.graph.node if n.op_type == "Conv"]
    t_convs = [m for m in model.modules() if isinstance(m, torch.nn.Conv2d)]
    shapes = [tuple(inits[n.input[1]].shape) if n.input[1] in inits else None for n in convs]
    biased = all(len(n.input) == 3 and n.input[2] in inits for n in convs)  # BN folded in
    if shapes != [tuple(c.weight.shape) for c in t_convs] or not biased:
        raise ModelError(
            f"{str(det.path)!r}: its convolutions do not fit the metadata's arch "
            f"{meta.arch!r} (width {meta.width}, channels {meta.channels})"
        )
    bns = {  # conv -> the batch norm after it in a (conv, bn, act) block
        id(seq[0]): seq[1]
        for seq in model.modules()
        if isinstance(seq, torch.nn.Sequential)
        and len(seq) == 3
        and isinstance(seq[0], torch.nn.Conv2d)
        and isinstance(seq[1], torch.nn.BatchNorm2d)
    }
    with torch.no_grad():
        for node, conv in zip(convs, t_convs, strict=True):
            conv.weight.copy_(torch.from_numpy(inits[node.input[1]].copy()))
            bias = torch.from_numpy(inits[node.input[2]].copy())
            bn = bns.get(id(conv))
            if bn is None:
                conv.bias.copy_(bias)
            else:
                bn.running_mean.zero_()
                bn.running_var.fill_(1.0)
                bn.weight.fill_(float(np.sqrt(1.0 + bn.eps)))
                bn.bias.copy_(bias)
    w, h = meta.input_size
    x = np.random.default_rng(0).random((1, 3, h, w), dtype=np.float32)
    with torch.inference_mode():
        drift = float(np.abs(model(torch.from_numpy(x)).numpy() - det.raw(x)[0]).max())
    if not drift <= TWIN_ATOL:
        raise ModelError(f"{str(det.path)!r}: the torch twin drifts from onnxruntime by {drift}")
    return model
