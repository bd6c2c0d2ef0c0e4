"""Export a trained YOLOv2 to ONNX and check the export against torch.

The graph takes ``images`` (N, 3, H_in, W_in) float32 (the output of
:func:`~vlink.detector.preprocess.preprocess`, dynamic batch axis N) and returns ``raw``
(N, A*(5+C), H_in/s, W_in/s) for the output stride s, ``boxes`` (N, P, 4) xyxy input
pixels and ``scores`` (N, P, C). NMS runs in the runtime (numpy,
:mod:`vlink.detector.postprocess`), so the torch and onnxruntime detectors share it. The
metadata (:mod:`vlink.detector.metadata`) records class names, input size, anchors,
preprocessing and thresholds.
"""

from __future__ import annotations

import copy
import io
import os
import warnings
from dataclasses import dataclass

import numpy as np
import onnx
import torch

from vlink.data.scenes import SceneRecord
from vlink.detector.metadata import ModelMeta
from vlink.detector.model import DecodedYolo, PostConfig, YoloV2
from vlink.detector.preprocess import preprocess
from vlink.errors import ModelError
from vlink.io import write_bytes

OPSET = 17


@dataclass(frozen=True)
class ExportCheck:
    """Largest |onnxruntime - torch| over the checked inputs, per output, and the outputs
    that held NaN or inf in either runtime (a difference with NaN compares as no drift, so
    these are kept apart and fail the check)."""

    max_abs_raw: float
    max_abs_scores: float
    max_rel_boxes: float
    n_inputs: int
    not_finite: tuple[str, ...] = ()  #: e.g. ("torch raw", "onnxruntime scores")

    @property
    def ok(self) -> bool:
        worst = max(self.max_abs_raw, self.max_abs_scores, self.max_rel_boxes)
        return not self.not_finite and worst <= 1e-4


def to_onnx_bytes(model: YoloV2, input_size: tuple[int, int], meta: ModelMeta) -> bytes:
    """Serialise ``model`` (a copy, in eval mode) with decode to ONNX (opset 17) plus
    metadata; ``model`` itself is left as it was."""
    wrapped = DecodedYolo(copy.deepcopy(model).eval().cpu())
    w, h = input_size
    dummy = torch.zeros(1, 3, h, w)
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            wrapped,
            (dummy,),
            buf,
            opset_version=OPSET,
            input_names=["images"],
            output_names=["raw", "boxes", "scores"],
            dynamic_axes={k: {0: "batch"} for k in ("images", "raw", "boxes", "scores")},
            dynamo=False,
        )
    proto = onnx.load_from_string(buf.getvalue())
    del proto.metadata_props[:]
    for k, v in meta.to_props().items():
        proto.metadata_props.add(key=k, value=v)
    proto.doc_string = "vlink YOLOv2 ball detector"
    onnx.checker.check_model(proto, full_check=True)
    return proto.SerializeToString()


def check_export(
    model: YoloV2,
    onnx_bytes: bytes,
    input_size: tuple[int, int],
    frames: list[np.ndarray],
    rng: np.random.Generator,
    n_random: int = 2,
) -> ExportCheck:
    """Compare onnxruntime's outputs with torch's on random inputs and on real ``frames``.

    Real frames go through the same :func:`preprocess` as the runtime; random inputs are
    uniform in [0, 1] (batch of ``n_random``, which also exercises the dynamic batch axis).
    Torch runs a copy of ``model`` in eval mode; ``model`` itself is left as it was.
    """
    import onnxruntime as ort

    sess = ort.InferenceSession(onnx_bytes, providers=["CPUExecutionProvider"])
    w, h = input_size
    batches = [rng.random((n_random, 3, h, w), dtype=np.float32)]
    batches += [preprocess(f, input_size)[0] for f in frames]
    worst = [0.0, 0.0, 0.0]
    not_finite: list[str] = []
    model = copy.deepcopy(model).eval().cpu()
    for x in batches:
        with torch.no_grad():
            raw_t = model(torch.from_numpy(x))
            boxes_t, scores_t = model.decode(raw_t)
        raw_o, boxes_o, scores_o = sess.run(None, {"images": x})
        named = {"raw": (raw_t, raw_o), "boxes": (boxes_t, boxes_o), "scores": (scores_t, scores_o)}
        for name, (t, o) in named.items():
            for side, v in (("torch", t.numpy()), ("onnxruntime", o)):
                if f"{side} {name}" not in not_finite and not np.isfinite(v).all():
                    not_finite.append(f"{side} {name}")
        worst[0] = max(worst[0], float(np.abs(raw_o - raw_t.numpy()).max()))
        worst[1] = max(worst[1], float(np.abs(scores_o - scores_t.numpy()).max()))
        bt = boxes_t.numpy()
        rel = np.abs(boxes_o - bt) / np.maximum(np.abs(bt), 1.0)
        worst[2] = max(worst[2], float(rel.max()))
    n = sum(len(b) for b in batches)
    return ExportCheck(worst[0], worst[1], worst[2], n, tuple(not_finite))


def export_model(
    model: YoloV2,
    class_names: list[str],
    input_size: tuple[int, int],
    post: PostConfig,
    out: str | os.PathLike[str],
    frames: list[np.ndarray] | None = None,
    seed: int = 0,
    arch: str = "",
    width: float = 0.0,
    channels: tuple[int, ...] | None = None,
    train_scenes: SceneRecord | None = None,
) -> ExportCheck:
    """Export, check (raises ModelError beyond 1e-4) and atomically write ``out``."""
    meta = ModelMeta(
        class_names=list(class_names),
        input_size=(int(input_size[0]), int(input_size[1])),
        anchors=[[float(a), float(b)] for a, b in model.anchors.tolist()],
        conf_threshold=post.conf_threshold,
        nms_iou=post.nms_iou,
        max_det=post.max_det,
        arch=arch,
        width=width,
        stride=model.coder.stride,
        channels=channels,
        train_scenes=train_scenes,
    )
    data = to_onnx_bytes(model, meta.input_size, meta)
    check = check_export(model, data, meta.input_size, frames or [], np.random.default_rng(seed))
    if check.not_finite:
        raise ModelError(
            f"ONNX export check: NaN or inf in {', '.join(check.not_finite)} "
            "(a checkpoint whose weights diverged, or a runtime fault); nothing written"
        )
    if not check.ok:
        raise ModelError(f"ONNX export drifts from torch beyond 1e-4: {check}")
    write_bytes(out, data)
    return check
