"""Does another test-time input size help the shipped detector? COCO mAP per network input.

    .venv/bin/python scripts/input_sizes.py --data /tmp/balls4k_v2/val [--sizes 448x384 512x448]

The network is fully convolutional, so it runs at any input that is a multiple of 32 (as
YOLOv2's paper runs one network from 288 to 544 px). For each size the model's torch twin
(:mod:`vlink.detector.onnx_twin`: the file's folded weights) is exported again with
``input_size`` changed in the metadata, so that OnnxDetector letterboxes the 512x424 frame
at that size's scale (448x384: 0.875; 512x448: 1.0, no resampling, rows padded), and is
scored by pycocotools as ``vlink val`` scores it. Prints blue_ball and all-class AP50 /
AP50-95, then each size's median latency of one call on the split's first frame. An
accuracy experiment for the model card (models/README.md): choose on the validation split.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from vlink.data.dataset import DatasetSplit
from vlink.detector import OnnxDetector, TorchDetector
from vlink.detector.export import to_onnx_bytes
from vlink.errors import run_script
from vlink.jobs import default_path
from vlink.training.evaluate import detect_split, score


def size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH, e.g. 512x448, got {text!r}") from None
    if w <= 0 or h <= 0 or w % 32 or h % 32:
        raise argparse.ArgumentTypeError(f"W and H must be positive multiples of 32: {text!r}")
    return w, h


def median_ms(paths: list[Path], rgb: np.ndarray, threads: int, rounds: int = 5) -> list[float]:
    """Median latency of one call ``det(rgb)`` per model, timed in turns (a slow spell of
    a shared machine then weighs on every size alike)."""
    dets = [OnnxDetector(p, threads=threads) for p in paths]
    times: list[list[float]] = [[] for _ in dets]
    for d in dets:
        for _ in range(10):
            d(rgb)
    for _ in range(rounds):
        for d, t in zip(dets, times, strict=True):
            for _ in range(30):
                t0 = time.perf_counter()
                d(rgb)
                t.append(time.perf_counter() - t0)
    return [float(np.median(t)) * 1e3 for t in times]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, help="dataset split folder (not the test split)")
    ap.add_argument("--model", default=default_path("models/yolov2_balls.onnx"))
    ap.add_argument("--sizes", type=size, nargs="+", default=[(448, 384), (480, 416),
                    (512, 448), (544, 480)])  # fmt: skip
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    split = DatasetSplit(args.data).require_images()
    src = OnnxDetector(args.model, threads=args.threads)
    twin = TorchDetector.from_onnx(args.model)
    rows, paths = [], []
    with tempfile.TemporaryDirectory(prefix="vlink-sizes-") as tmp:
        for w, h in args.sizes:
            path = Path(tmp) / f"{w}x{h}.onnx"
            meta = dataclasses.replace(src.meta, input_size=(w, h))
            path.write_bytes(to_onnx_bytes(twin.model, (w, h), meta))
            det = OnnxDetector(path, threads=args.threads, conf_threshold=0.001)
            r = score(detect_split(det, split), split, src.meta.conf_threshold)
            b = r.for_class("blue_ball")
            rows.append(f"{w}x{h}  blue_ball {b.ap50:.4f} / {b.ap50_95:.4f}   "
                        f"all {r.map50:.4f} / {r.map50_95:.4f}")  # fmt: skip
            print(rows[-1], flush=True)
            paths.append(path)
        del det
        print(f"latency of one call on {split.root}'s first frame, {args.threads} threads:")
        for row, ms in zip(rows, median_ms(paths, split.read_rgb(0), args.threads), strict=True):
            print(f"{row.split()[0]:>9}  median {ms:5.2f} ms")


if __name__ == "__main__":
    run_script(main)
