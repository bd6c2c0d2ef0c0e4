"""Does a test-time flip help the shipped detector? COCO mAP of one pass against two views.

    .venv/bin/python scripts/flip_tta.py --data /tmp/balls_dev3/test [--model M.onnx]

Runs ``OnnxDetector`` on each frame and on its left-right mirror, maps the mirror's boxes
back and fuses the two views per class: NMS at IoU 0.45 keeps the leaders, and (``fuse``)
each leader's box becomes the score-weighted mean of the boxes at IoU > 0.55 with it, its
score the mean of the two views' (a box one view alone found counts half). Prints blue_ball
and all-class AP50 / AP50-95 (pycocotools, as ``vlink val``) for one pass, NMS over both
views, and the fusion. An accuracy experiment for the model card (models/README.md), run
on a set that chose nothing: not on the test split.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
import torchvision

from vlink.data.dataset import DatasetSplit
from vlink.detector import OnnxDetector
from vlink.detector.detection import Detection
from vlink.errors import run_script
from vlink.jobs import default_path
from vlink.training.evaluate import detect_split, score

NMS_IOU, FUSE_IOU = 0.45, 0.55


class FlipTTA:
    """``det`` on a frame and its mirror, fused (module docstring); a :class:`Detector`."""

    def __init__(self, det: OnnxDetector, fuse: bool) -> None:
        self.det, self.fuse, self.class_names = det, fuse, det.class_names

    def __call__(self, rgb: np.ndarray) -> list[Detection]:
        w = rgb.shape[1]
        mirrored = [
            Detection(np.array([w - d.box_xyxy[2], d.box_xyxy[1], w - d.box_xyxy[0],
                                d.box_xyxy[3]]), d.score, d.class_id, d.class_name)
            for d in self.det(np.ascontiguousarray(rgb[:, ::-1]))
        ]  # fmt: skip
        both = self.det(rgb) + mirrored
        if not both:
            return []
        boxes = torch.tensor(np.array([d.box_xyxy for d in both]), dtype=torch.float64)
        scores = torch.tensor([d.score for d in both], dtype=torch.float64)
        cls = torch.tensor([d.class_id for d in both])
        keep = torchvision.ops.batched_nms(boxes, scores, cls, NMS_IOU).tolist()
        if not self.fuse:
            return [both[k] for k in keep]
        iou = torchvision.ops.box_iou(boxes, boxes)
        out = []
        for k in keep:
            near = (iou[k] > FUSE_IOU) & (cls == cls[k])
            wts = scores[near]
            box = (boxes[near] * wts[:, None]).sum(0) / wts.sum()
            s = min(1.0, float(wts.sum()) / 2)
            out.append(Detection(box.numpy(), s, both[k].class_id, both[k].class_name))
        return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, help="dataset split folder (not the test split)")
    ap.add_argument("--model", default=default_path("models/yolov2_balls.onnx"))
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    split = DatasetSplit(args.data).require_images()
    det = OnnxDetector(args.model, threads=args.threads, conf_threshold=0.001)
    op = 0.25
    for name, d in (("one pass", det), ("NMS over both views", FlipTTA(det, False)),
                    ("fused views", FlipTTA(det, True))):  # fmt: skip
        r = score(detect_split(d, split), split, op)
        b = r.for_class("blue_ball")
        print(f"{name:<20} blue_ball {b.ap50:.4f} / {b.ap50_95:.4f}   "
              f"all {r.map50:.4f} / {r.map50_95:.4f}", flush=True)  # fmt: skip


if __name__ == "__main__":
    run_script(main)
