"""onnxruntime-backed detector of an exported model (docs/design.md, "Python API").

>>> det = OnnxDetector("models/yolov2_balls.onnx")     # doctest: +SKIP
>>> [(d.class_name, round(d.score, 2)) for d in det(rgb)]  # doctest: +SKIP
[('blue_ball', 0.97)]
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from vlink.detector.metadata import ModelMeta
from vlink.detector.postprocess import RawDetector
from vlink.errors import InputError, ModelError
from vlink.io import not_a_file
from vlink.limits import MAX_THREADS


class OnnxDetector(RawDetector):
    """``OnnxDetector(path, providers=None, threads=None)``; ``det(rgb) -> list[Detection]``.

    Args:
        path: the .onnx file written by ``vlink export``.
        providers: onnxruntime execution providers (default: CPU); one this onnxruntime
            lacks is an InputError (onnxruntime would fall back to the CPU with a banner).
        threads: intra-op threads (default: onnxruntime's choice).
        conf_threshold: override of the metadata's operating threshold (e.g. 0.001 for mAP).
        spin: let idle intra-op threads spin-wait for work (onnxruntime's default). Off, they
            sleep between calls and leave the cores to other work of the process (the
            runtime's renderer): slower to wake, but no CPU burnt between frames.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        providers: list[str] | None = None,
        threads: int | None = None,
        conf_threshold: float | None = None,
        spin: bool = True,
    ) -> None:
        import onnxruntime as ort

        p = Path(path)
        if not p.is_file():
            raise ModelError(f"model file {str(p)!r} {not_a_file(p)}")
        opts = ort.SessionOptions()
        if threads is not None:
            if not 1 <= threads <= MAX_THREADS:
                raise InputError(f"threads must be in 1..{MAX_THREADS}, got {threads}")
            opts.intra_op_num_threads = int(threads)
            opts.inter_op_num_threads = 1
        opts.log_severity_level = 3
        if not spin:
            opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        providers = list(providers or ["CPUExecutionProvider"])
        names = [x[0] if isinstance(x, tuple) else x for x in providers]  # or (name, options)
        available = ort.get_available_providers()
        unknown = [x for x in names if x not in available]
        if unknown:  # onnxruntime would print a banner and fall back to the CPU
            raise InputError(
                f"execution provider(s) {unknown} not available in this onnxruntime "
                f"(available: {available})"
            )
        try:
            self.session = ort.InferenceSession(str(p), opts, providers=providers)
        except Exception as e:  # onnxruntime raises its own exception types
            if _is_torch_checkpoint(p):
                raise ModelError(
                    f"model file {str(p)!r} is a torch checkpoint, not an ONNX model: export it "
                    f"first (vlink export --checkpoint {p} writes {p.with_suffix('.onnx')})"
                ) from None
            msg = str(e).splitlines()[0][:200]
            raise ModelError(
                f"model file {str(p)!r} is not an ONNX model that onnxruntime can load "
                f"(a .onnx of vlink export is): {msg}"
            ) from None
        props = dict(self.session.get_modelmeta().custom_metadata_map)
        self.meta = ModelMeta.from_props(props, str(p))
        self.path = p
        self.class_names = list(self.meta.class_names)
        self.input_size = self.meta.input_size
        if conf_threshold is not None and not 0.0 <= float(conf_threshold) <= 1.0:
            raise InputError(f"conf_threshold must be in [0, 1], got {conf_threshold}")
        self.conf_threshold = (
            self.meta.conf_threshold if conf_threshold is None else float(conf_threshold)
        )
        self.nms_iou = self.meta.nms_iou
        self.max_det = self.meta.max_det
        self._input = self.session.get_inputs()[0].name
        names = [o.name for o in self.session.get_outputs()]
        if names[:3] != ["raw", "boxes", "scores"]:
            raise ModelError(f"{str(p)!r}: outputs {names}, expected raw, boxes, scores")
        self._check_graph(str(p))

    def _check_graph(self, source: str) -> None:
        """ModelError where the metadata disagrees with the graph's static shapes: the
        input's (H, W) with ``input_size``, and raw's channels, A (5 + C), with the anchors
        and class names (a short class list would fail only on the first frame that
        detects a class past its end; a long one would name the classes wrongly)."""
        w_in, h_in = self.input_size
        shape = list(self.session.get_inputs()[0].shape)
        if len(shape) != 4 or _fixed(shape[1:]) not in (None, [3, h_in, w_in]):
            raise ModelError(
                f"{source}: the graph's input is {shape}, the metadata's input_size "
                f"[{w_in}, {h_in}] needs (N, 3, {h_in}, {w_in})"
            )
        raw = self.session.get_outputs()[0].shape
        want = len(self.meta.anchors) * (5 + len(self.class_names))
        have = _fixed(raw[1:2]) if len(raw) == 4 else None
        if have is not None and have != [want]:
            raise ModelError(
                f"{source}: raw has {have[0]} channels, but the metadata's "
                f"{len(self.meta.anchors)} anchors x (5 + {len(self.class_names)} classes) "
                f"make {want}"
            )

    def raw(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Network outputs (raw, boxes, scores) for a preprocessed batch (N, 3, H_in, W_in)."""
        raw, boxes, scores = self.session.run(None, {self._input: x})
        return raw, boxes, scores


def _fixed(dims: list) -> list[int] | None:
    """``dims`` as ints where all are fixed in the graph, else None (a named axis)."""
    return [int(d) for d in dims] if all(isinstance(d, int) for d in dims) else None


def _is_torch_checkpoint(path: Path) -> bool:
    """Whether ``path`` looks like what ``torch.save`` writes (a zip archive holding a
    ``data.pkl``), read without torch."""
    import zipfile

    try:
        with zipfile.ZipFile(path) as z:
            return any(n.endswith("data.pkl") for n in z.namelist())
    except (OSError, zipfile.BadZipFile):
        return False
