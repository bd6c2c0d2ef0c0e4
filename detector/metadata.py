"""ONNX metadata of an exported vlink detector (onnx ``metadata_props``, all strings).

Keys: ``vlink_format`` (:data:`FORMAT`), ``class_names`` (JSON list), ``input_size``
(JSON [W, H]), ``anchors`` (JSON [[w, h], ...] in input pixels), ``stride``,
``preprocess`` (JSON of :data:`~vlink.detector.preprocess.PREPROCESS_SPEC`),
``conf_threshold``, ``nms_iou``, ``max_det``, ``outputs`` (their layout), ``nms``
(where NMS runs), ``arch``, ``width`` and ``channels`` (the network's shape), and
``train_scenes`` (JSON of :mod:`vlink.data.scenes`: the ``vlink synth`` frames it was trained
on, so that ``vlink val`` and ``vlink eval-loc`` can say when they score it on them; absent
where not known).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from vlink.data.scenes import SceneRecord, check_record
from vlink.detector.preprocess import PREPROCESS_SPEC
from vlink.detector.strides import STRIDE
from vlink.errors import InputError, ModelError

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
    train_scenes: SceneRecord | None = None  # the synth frames trained on (None: not known)

    def to_props(self) -> dict[str, str]:
        known = {} if self.train_scenes is None else {"train_scenes": json.dumps(self.train_scenes)}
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
        } | known

    @classmethod
    def from_props(cls, props: dict[str, str], source: str) -> ModelMeta:
        """Parse and check the metadata: ModelError (one line, naming the key) where a key
        is missing, not JSON, of the wrong type or out of range, so that a bad file fails
        at load and never as a wrong class name or an empty detection list later."""
        missing = [k for k in REQUIRED if k not in props]
        if missing:
            raise ModelError(f"{source}: not a vlink detector, metadata lacks {missing}")
        if props["vlink_format"] != FORMAT:
            raise ModelError(f"{source}: metadata format {props['vlink_format']!r} != {FORMAT}")
        key = "preprocess"
        try:
            theirs = json.loads(props[key])
            if theirs != PREPROCESS_SPEC:
                raise ModelError(
                    f"{source}: was exported with another preprocessing: "
                    + _differences(theirs, PREPROCESS_SPEC)
                )
            key = "class_names"
            names = json.loads(props[key])
            if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
                raise InputError(f"expected a JSON list of class names, got {props[key]!r}")
            key = "input_size"
            w, h = _positive(json.loads(props[key]), 2, int)
            key = "anchors"
            anchors = json.loads(props[key])
            if not (isinstance(anchors, list) and anchors):
                raise InputError(f"expected a JSON list of [w, h] pairs, got {props[key]!r}")
            anchors = [list(_positive(a, 2, float)) for a in anchors]
            key = "conf_threshold"
            conf = float(props.get(key, 0.25))
            if not 0.0 <= conf <= 1.0:
                raise InputError(f"expected a score in [0, 1], got {conf}")
            key = "nms_iou"
            nms_iou = float(props.get(key, 0.45))
            if not 0.0 < nms_iou <= 1.0:
                raise InputError(f"expected an IoU in (0, 1], got {nms_iou}")
            key = "max_det"
            max_det = _whole(props.get(key, "100"))
            key = "stride"
            stride = _whole(props.get(key, str(STRIDE)))
            key = "width"
            width = float(props.get(key, 0.0))
            key = "channels"
            channels = json.loads(props.get(key, "null"))
            channels = None if channels is None else _positive(channels, 7, int)
            key = "train_scenes"
            scenes = None if key not in props else check_record(json.loads(props[key]))
        except (ValueError, TypeError) as e:  # json.JSONDecodeError is a ValueError
            raise ModelError(f"{source}: malformed metadata {key!r}: {e}") from None
        return cls(
            class_names=names,
            input_size=(w, h),
            anchors=anchors,
            conf_threshold=conf,
            nms_iou=nms_iou,
            max_det=max_det,
            arch=props.get("arch", ""),
            width=width,
            stride=stride,
            channels=channels,
            train_scenes=scenes,
        )


def _differences(theirs: object, ours: dict) -> str:
    """``'color_order' 'BGR' (this vlink: 'RGB'); ...``: where a recorded spec differs."""
    if not isinstance(theirs, dict):
        return f"{theirs!r} (this vlink: {ours!r})"
    keys = sorted(set(theirs) | set(ours))
    return "; ".join(
        f"{k!r} {theirs.get(k, '(none)')!r} (this vlink: {ours.get(k, '(none)')!r})"
        for k in keys
        if theirs.get(k) != ours.get(k)
    )


def _whole(text: str) -> int:
    """``text`` as a positive integer."""
    v = int(text)
    if v < 1:
        raise InputError(f"expected a positive integer, got {v}")
    return v


def _positive(values: object, n: int, kind: type) -> tuple:
    """``values`` as a tuple of ``n`` positive ``kind`` (int: whole numbers only)."""
    ok = isinstance(values, list) and len(values) == n
    ok = ok and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    ok = ok and all(v > 0 and (kind is float or float(v).is_integer()) for v in values)
    if not ok:  # NaN fails v > 0
        what = "integers" if kind is int else "numbers"
        raise InputError(f"expected {n} positive {what}, got {values!r}")
    return tuple(kind(v) for v in values)
