"""ONNX metadata of an exported vlink detector (onnx ``metadata_props``, all strings).

Keys: ``vlink_format`` (:data:`FORMAT`), ``class_names`` (JSON list), ``input_size``
(JSON [W, H]), ``anchors`` (JSON [[w, h], ...] in input pixels), ``stride``,
``preprocess`` (JSON of :data:`~vlink.detector.preprocess.PREPROCESS_SPEC`),
``conf_threshold``, ``nms_iou``, ``max_det``, ``outputs`` (their layout), ``nms``
(where NMS runs), ``arch``, ``width`` and ``channels`` (the network's shape).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from vlink.detector.box_coder import STRIDE
from vlink.detector.preprocess import PREPROCESS_SPEC
from vlink.errors import ModelError

FORMAT = "vlink-yolov2-onnx/1"
REQUIRED = ("vlink_format", "class_names", "input_size", "anchors", "preprocess")


@dataclass(frozen=True)
class ModelMeta:
    class_names: list[str]
    input_size: tuple[int, int]
    anchors: list[list[float]]
    conf_threshold: float = 0.25
    nms_iou: float = 0.45
    max_det: int = 100
    arch: str = ""
    width: float = 0.0
    stride: int = STRIDE
    channels: tuple[int, ...] | None = None  # tiny's conv widths when not Darknet's x width

    def to_props(self) -> dict[str, str]:
        return {
            "vlink_format": FORMAT,
            "class_names": json.dumps(self.class_names),
            "input_size": json.dumps(list(self.input_size)),
            "anchors": json.dumps(self.anchors),
            "stride": str(self.stride),
            "preprocess": json.dumps(PREPROCESS_SPEC),
            "conf_threshold": repr(self.conf_threshold),
            "nms_iou": repr(self.nms_iou),
            "max_det": str(self.max_det),
            "outputs": f"raw (N, A*(5+C), H/{self.stride}, W/{self.stride}); "
            "boxes (N, P, 4) xyxy input pixels; scores (N, P, C) = sigmoid(obj) * softmax(cls)",
            "nms": "runtime (numpy, per class, vlink.detector.postprocess)",
            "arch": self.arch,
            "width": repr(self.width),
            "channels": json.dumps(None if self.channels is None else list(self.channels)),
        }

    @classmethod
    def from_props(cls, props: dict[str, str], source: str) -> ModelMeta:
        missing = [k for k in REQUIRED if k not in props]
        if missing:
            raise ModelError(f"{source}: not a vlink detector, metadata lacks {missing}")
        if props["vlink_format"] != FORMAT:
            raise ModelError(f"{source}: metadata format {props['vlink_format']!r} != {FORMAT}")
        if json.loads(props["preprocess"]) != PREPROCESS_SPEC:
            raise ModelError(f"{source}: was exported with another preprocessing")
        try:
            size = json.loads(props["input_size"])
            return cls(
                class_names=[str(n) for n in json.loads(props["class_names"])],
                input_size=(int(size[0]), int(size[1])),
                anchors=[[float(a), float(b)] for a, b in json.loads(props["anchors"])],
                conf_threshold=float(props.get("conf_threshold", 0.25)),
                nms_iou=float(props.get("nms_iou", 0.45)),
                max_det=int(props.get("max_det", 100)),
                arch=props.get("arch", ""),
                width=float(props.get("width", 0.0)),
                stride=int(props.get("stride", STRIDE)),
                channels=_channels(props.get("channels", "null")),
            )
        except (ValueError, TypeError, IndexError) as e:
            raise ModelError(f"{source}: malformed metadata: {e}") from None


def _channels(text: str) -> tuple[int, ...] | None:
    v = json.loads(text)
    return None if v is None else tuple(int(c) for c in v)
