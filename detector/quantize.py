"""INT8 static quantisation of an exported detector (onnxruntime.quantization, QDQ format).

Calibration runs real frames through THE :func:`~vlink.detector.preprocess.preprocess`;
activations (UINT8) are calibrated by MinMax, weights are INT8 per channel. Only the
convolutions are quantised; the decode (sigmoid, exp, softmax) stays in float. The float
model's metadata is copied over, so an INT8 file is an ordinary OnnxDetector model.

Weights use 7 of their 8 bits by default (``reduce_range``): onnxruntime's u8 x s8 kernels on
x86 CPUs without VNNI (AVX2, AVX-512 before VNNI) add pairs of products in 16 bits, which
saturate at full range (the shipped model's scores at 7 and 8 bits: docs/decisions.md,
"INT8 weights in 7 bits").
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import onnx

from vlink.detector.metadata import ModelMeta
from vlink.detector.preprocess import preprocess
from vlink.errors import InputError
from vlink.io import write_bytes


def quantize_int8(
    float_path: str | os.PathLike[str],
    out_path: str | os.PathLike[str],
    calibration_frames: list[np.ndarray],
    reduce_range: bool = True,
) -> Path:
    """Write the INT8 (QDQ) version of ``float_path`` calibrated on ``calibration_frames``.

    ``reduce_range``: 7-bit weights, safe on CPUs without VNNI (see the module docstring).
    """
    from onnxruntime.quantization import (
        CalibrationDataReader,
        QuantFormat,
        QuantType,
        quantize_static,
    )

    proto = onnx.load(str(float_path))
    props = {p.key: p.value for p in proto.metadata_props}
    meta = ModelMeta.from_props(props, str(float_path))
    if not calibration_frames:
        raise InputError("calibration needs at least one frame")

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self._it = iter(calibration_frames)

        def get_next(self):
            f = next(self._it, None)
            return None if f is None else {"images": preprocess(f, meta.input_size)[0]}

    with tempfile.TemporaryDirectory() as tmp:
        q = Path(tmp) / "q.onnx"
        quantize_static(
            str(float_path),
            str(q),
            Reader(),
            quant_format=QuantFormat.QDQ,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            per_channel=True,
            reduce_range=reduce_range,
            op_types_to_quantize=["Conv"],
        )
        qp = onnx.load(str(q))
    del qp.metadata_props[:]
    for k, v in props.items():
        qp.metadata_props.add(key=k, value=v)
    bits = "7-bit" if reduce_range else "8-bit"
    qp.metadata_props.add(
        key="quantization", value=f"int8 static QDQ (Conv, {bits} weights), MinMax calibration"
    )
    write_bytes(out_path, qp.SerializeToString())
    return Path(out_path)
