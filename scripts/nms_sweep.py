"""Does another NMS IoU threshold help the shipped detector? COCO mAP at several thresholds.

    .venv/bin/python scripts/nms_sweep.py --data /tmp/balls4k_v2/val [--model M.onnx]
        [--ious 0.45,0.5,0.55,0.6,0.65,0.7]

The deployed detector suppresses, class by class, the boxes overlapping a better one by
IoU > 0.45 (Darknet's ``nms``). A scene holds 1-6 balls of 4 colours, so two balls of one
colour, one behind the other, are common, and a threshold too low would drop the hidden
one. The network runs once per frame; ``postprocess`` is repeated per threshold at mAP's
score threshold 0.001. Prints blue_ball AP50 / AP50-95, its P / R at the operating
threshold 0.25, and all classes' mAP per threshold (pycocotools, as ``vlink val``). An
experiment for the model card (models/README.md), to be run on the validation split.
"""

from __future__ import annotations

import argparse

from vlink.data.dataset import DatasetSplit
from vlink.detector import OnnxDetector
from vlink.detector.postprocess import postprocess
from vlink.detector.preprocess import preprocess
from vlink.errors import run_script
from vlink.jobs import default_path
from vlink.training.evaluate import score

MAP_CONF = 0.001  #: the score threshold of mAP's candidates (``vlink val``'s eval_conf)


def parse_ious(text: str) -> list[float]:
    """An argparse type: ``"0.45,0.5"`` -> [0.45, 0.5], each in (0, 1]; else argparse's
    one-line usage error."""
    try:
        ious = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give comma-separated numbers") from None
    if not all(0 < v <= 1 for v in ious):
        raise argparse.ArgumentTypeError(f"{text!r}: every threshold must lie in (0, 1]")
    return ious


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, help="dataset split folder (the validation split)")
    ap.add_argument("--model", default=default_path("models/yolov2_balls.onnx"))
    ap.add_argument("--ious", default="0.45,0.5,0.55,0.6,0.65,0.7", type=parse_ious)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    split = DatasetSplit(args.data).require_images()
    det = OnnxDetector(args.model, threads=args.threads)
    raw = []  # per frame: decoded boxes, class scores, letterbox
    for i in range(len(split)):
        x, info = preprocess(split.read_rgb(i), det.input_size)
        _, boxes, scores = det.raw(x)
        raw.append((boxes[0], scores[0], info))
    for iou in args.ious:
        dets = [
            postprocess(b, s, info, det.class_names, MAP_CONF, iou, det.max_det)
            for b, s, info in raw
        ]
        r = score(dets, split, det.conf_threshold)
        b = r.for_class("blue_ball")
        print(
            f"NMS IoU {iou:.2f}: blue_ball {b.ap50:.4f} / {b.ap50_95:.4f} "
            f"(P {b.precision:.3f}, R {b.recall:.3f})   all {r.map50:.4f} / {r.map50_95:.4f}",
            flush=True,
        )


if __name__ == "__main__":
    run_script(main)
