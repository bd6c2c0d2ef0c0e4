"""Detector latency: OnnxDetector (float and INT8) vs torch eager on one 512x424 frame.

Every timing is one full call ``det(rgb)``: preprocessing (letterbox), the network, decode
and NMS. Torch eager runs the same network: a YOLOv2 of the model's ``arch`` / ``width``
(ONNX metadata) given the ONNX file's (batch-norm-folded) weights, checked to reproduce
onnxruntime's raw outputs (``TorchDetector.from_onnx``, :mod:`vlink.detector.onnx_twin`).
The INT8 model is made with onnxruntime.quantization (static, QDQ, calibrated on real
frames of DATA/val) and scored beside the float model on DATA/test (COCO mAP through the
same evaluator as ``vlink val``).

    .venv/bin/python benchmarks/bench_detector.py                       # shipped model
    .venv/bin/python benchmarks/bench_detector.py --model m.onnx --data data/balls

Without --data, a small dataset is synthesised with ``vlink synth`` (seed 123, 300 frames)
into a temporary folder. Other jobs on a shared machine load the CPU: read the medians and
the ratios, and expect p99 to wander.
"""

from __future__ import annotations

import argparse
import atexit
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from _args import positive_int

from vlink.errors import run_script
from vlink.jobs import default_path


def timings(fn, x, n: int, warmup: int = 10) -> np.ndarray:
    for _ in range(warmup):
        fn(x)
    out = []
    for _ in range(n):
        t = time.perf_counter()
        fn(x)
        out.append(time.perf_counter() - t)
    return np.asarray(out) * 1e3


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", type=Path, default=default_path("models/yolov2_balls.onnx"))
    p.add_argument("--data", type=Path, help="dataset root with val/ (calibration), test/ (mAP)")
    p.add_argument("--threads", type=positive_int, default=2)
    p.add_argument("--n", type=positive_int, default=300, help="timed calls per detector")
    args = p.parse_args()

    from vlink.data.dataset import DatasetSplit
    from vlink.detector import OnnxDetector, TorchDetector
    from vlink.detector.preprocess import preprocess
    from vlink.detector.quantize import quantize_int8
    from vlink.training.evaluate import evaluate

    torch.set_num_threads(args.threads)
    det_f = OnnxDetector(args.model, threads=args.threads)  # a bad --model fails here, first
    tmp = Path(tempfile.mkdtemp(prefix="vlink-bench-"))
    atexit.register(shutil.rmtree, tmp, True)  # the INT8 model and any synthesised frames
    data = args.data
    if data is None:
        from vlink.data.synth_job import run as synth

        synth(None, tmp / "synth", frames=300, seed=123, workers=1)
        data = tmp / "synth"
    val = DatasetSplit(data / "val").require_images("calibration split")
    test = DatasetSplit(data / "test").require_images("test split")
    calib = [val.read_rgb(i) for i in range(min(32, len(val)))]
    rgb = test.read_rgb(0)
    if rgb.shape != (424, 512, 3):
        raise SystemExit(f"expected 512x424 Kinect frames, got {rgb.shape}")

    int8 = quantize_int8(args.model, tmp / "int8.onnx", calib)
    det_q = OnnxDetector(int8, threads=args.threads)
    det_t = TorchDetector.from_onnx(args.model)
    x = preprocess(rgb, det_f.input_size)[0]
    drift = float(np.abs(det_t.raw(x)[0] - det_f.raw(x)[0]).max())
    if drift > 1e-3:
        raise SystemExit(f"torch twin drifts from onnxruntime by {drift}")

    # torch first: onnxruntime's worker threads spin for a while after each of its runs and
    # would take the cores from torch if it ran right after them
    with torch.inference_mode():
        eager = timings(det_t, rgb, args.n)
    results = {
        "onnxruntime float32": timings(det_f, rgb, args.n),
        "onnxruntime int8 QDQ": timings(det_q, rgb, args.n),
        "torch eager": eager,
    }
    m = det_f.meta
    print(
        f"{args.model.name}: {m.arch} "
        f"{'channels ' + str(list(m.channels)) if m.channels else 'width ' + str(m.width)}, "
        f"stride {m.stride}, input {m.input_size}, "
        f"{args.threads} threads, one 512x424 frame, {args.n} calls "
        f"[ms, preprocessing + network + decode + NMS]"
    )
    ref = float(np.median(results["onnxruntime float32"]))
    for name, t in results.items():
        print(
            f"  {name:<22} median {np.median(t):7.2f}  p99 {np.percentile(t, 99):7.2f}  "
            f"({np.median(t) / ref:4.2f} x float onnxruntime)"
        )
    eager = float(np.median(results["torch eager"]))
    print(
        f"  onnxruntime float32 is {eager / ref:.2f}x faster than torch eager "
        f"(twin max |raw diff| {drift:.1e})"
    )

    print(
        f"COCO mAP on {data / 'test'} ({len(test)} frames; INT8 calibrated on "
        f"{len(calib)} frames of val):"
    )
    for name, path in (("float32", args.model), ("int8", int8)):
        det = OnnxDetector(path, threads=args.threads, conf_threshold=0.001)
        r = evaluate(det, test, m.conf_threshold)
        blue = r.for_class("blue_ball") if "blue_ball" in det.class_names else None
        extra = f"  blue_ball AP50 {blue.ap50:.3f} AP50-95 {blue.ap50_95:.3f}" if blue else ""
        print(
            f"  {name:<8} mAP50 {r.map50:.3f}  mAP50-95 {r.map50_95:.3f}  "
            f"P {r.precision:.3f}  R {r.recall:.3f}{extra}"
        )
    print(
        f"  size: float {args.model.stat().st_size / 1e6:.2f} MB, "
        f"int8 {Path(int8).stat().st_size / 1e6:.2f} MB"
    )


if __name__ == "__main__":
    run_script(main)
