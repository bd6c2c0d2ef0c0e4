"""COCO mAP of any :class:`~vlink.detector.detection.Detector` on a dataset split.

mAP50 and mAP50-95 come from pycocotools' COCOeval on the split's annotations.json
(iscrowd balls are ignored by COCO's matching). Detections are collected with a low
threshold (``eval_conf``, 0.001 by default, as for any mAP). Precision and recall at the
detector's *operating* threshold are computed beside them: per image and class, detections
at or above the threshold, best first, are matched greedily to the unmatched non-crowd true
box of highest IoU >= 0.5; a detection matching nothing but a crowd box is neither a true
nor a false positive.

By default mAP ranks each predicted box under its *best class*, the one label per box that
the deployed detector reports (``det(rgb)``): a blue ball the model calls white is a miss,
as it is for the controller. ``every_class=True`` ranks *every class* of each box instead:
each (box, class) pair over ``eval_conf`` is a candidate, as Darknet's ``detector map`` and
Ultralytics-style YOLO evaluation choose them (vlink.detector.postprocess); AP itself stays
COCOeval's (101 recall points, ``eval_conf`` 0.001), not Darknet's own. Precision, recall
and the error report count the deployed detections either way; both lists come from one
forward pass. models/README.md gives the shipped model's figures both ways.
"""

from __future__ import annotations

import contextlib
import io
import math
import warnings
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from tqdm import tqdm

from vlink.data.dataset import DatasetSplit
from vlink.detector.detection import Detection, Detector
from vlink.detector.postprocess import RawDetector, box_iou_np
from vlink.errors import DataError
from vlink.training.ap_bootstrap import ap_from_precision, bootstrap_ap

if TYPE_CHECKING:
    from pycocotools.cocoeval import COCOeval


@dataclass
class ClassMetrics:
    name: str
    n_true: int
    ap50: float
    ap50_95: float
    precision: float
    recall: float


@dataclass
class EvalResult:
    map50: float
    map50_95: float
    precision: float
    recall: float
    conf_threshold: float
    n_images: int
    per_class: list[ClassMetrics] = field(default_factory=list)
    every_class: bool = False  #: mAP ranked every class of each box (module docstring)
    #: bootstrap intervals of AP (``APIntervals.to_dict``), None where not asked for
    intervals: dict | None = None

    def to_dict(self) -> dict:
        return asdict(self)

    def for_class(self, name: str) -> ClassMetrics:
        for c in self.per_class:
            if c.name == name:
                return c
        raise KeyError(name)

    def table(self) -> str:
        rows = [f"{'class':<14}{'boxes':>7}{'AP50':>8}{'AP50-95':>9}{'P':>7}{'R':>7}"]
        for c in self.per_class:
            rows.append(
                f"{c.name:<14}{c.n_true:>7}{_f(c.ap50):>8}{_f(c.ap50_95):>9}"
                f"{_f(c.precision):>7}{_f(c.recall):>7}"
            )
        rows.append(
            f"{'all':<14}{sum(c.n_true for c in self.per_class):>7}{_f(self.map50):>8}"
            f"{_f(self.map50_95):>9}{_f(self.precision):>7}{_f(self.recall):>7}"
        )
        ranked = "every class of each box" if self.every_class else "each box's best class"
        rows.append(f"AP ranks {ranked}; P, R: detections at score >= {self.conf_threshold:g}")
        if self.intervals:
            rows.append(self.intervals_table())
        return "\n".join(rows)

    def intervals_table(self) -> str:
        """The bootstrap intervals of AP, a row per class ("" where none were asked for)."""
        iv = self.intervals
        if not iv:
            return ""
        if "skipped" in iv:
            return f"no bootstrap intervals: {iv['skipped']}"
        pct = round(100 * iv["level"])
        rows = [
            f"{pct} % intervals (bias-corrected bootstrap) over {iv['resamples']} resamples "
            f"of the {self.n_images} images",
            f"{'class':<14}{'AP50':>17}{'AP50-95':>17}",
        ]
        for name, c in [*iv["per_class"].items(), ("all", iv["all"])]:
            a, b = (c["ap50"], c["ap50_95"]) if name != "all" else (c["map50"], c["map50_95"])
            rows.append(f"{name:<14}{_band(a):>17}{_band(b):>17}")
        return "\n".join(rows)


def _f(x: float) -> str:
    return "  n/a" if x is None or math.isnan(x) else f"{x:.3f}"


def _band(lo_hi: list[float | None]) -> str:
    lo, hi = lo_hi
    return "n/a" if lo is None or hi is None else f"{lo:.3f} - {hi:.3f}"


@dataclass(frozen=True)
class SplitDetections:
    """Per-image detections of a split (split order), from one forward pass per image."""

    deployed: list[list[Detection]]  #: what ``det(rgb)`` returns: P, R and the error report
    ranked: list[list[Detection]]  #: mAP's candidates: every class of each box, else deployed
    every_class: bool  #: ``ranked`` holds every class of each box

    def __len__(self) -> int:
        return len(self.deployed)


def detect_split(
    detector: Detector,
    split: DatasetSplit,
    limit: int | None = None,
    progress: bool = False,
    every_class: bool = False,
) -> SplitDetections:
    """Run ``detector`` on the first ``limit`` images of ``split``.

    ``every_class`` needs a backend that exposes the class scores of each box (a
    :class:`~vlink.detector.postprocess.RawDetector`: torch or onnxruntime); any other
    :class:`Detector` is ranked on what it returns, with a warning, and the result says so
    (``every_class`` False).
    """
    n = len(split) if limit is None else min(limit, len(split))
    it = tqdm(range(n), desc="val", leave=False, disable=not progress)
    if every_class and not isinstance(detector, RawDetector):
        warnings.warn(
            f"{type(detector).__name__} gives no class scores per box: mAP ranks its "
            "detections as they are (each box's best class)",
            stacklevel=2,
        )
        every_class = False
    if not every_class:
        dets = [detector(split.read_rgb(i)) for i in it]
        return SplitDetections(dets, dets, False)
    pairs = [detector.detect_both(split.read_rgb(i)) for i in it]
    return SplitDetections([p[0] for p in pairs], [p[1] for p in pairs], True)


def check_classes(detector: Detector, split: DatasetSplit) -> None:
    """Raise DataError unless the detector's classes are the split's, in the same order."""
    if list(detector.class_names) != list(split.class_names):
        raise DataError(
            f"model classes {detector.class_names} differ from the split's {split.class_names}"
        )


def evaluate(
    detector: Detector,
    split: DatasetSplit,
    operating_conf: float,
    limit: int | None = None,
    progress: bool = False,
    every_class: bool = False,
) -> EvalResult:
    """Score ``detector`` (set to a low threshold by the caller) on ``split``."""
    check_classes(detector, split)
    dets = detect_split(detector, split, limit, progress, every_class)
    return score(dets, split, operating_conf)


TP, FP, CROWD = "tp", "fp", "crowd"  #: outcomes of a detection in :func:`match_class`


def ranked(dets: list[Detection], class_id: int, conf: float) -> list[Detection]:
    """The detections of class ``class_id`` with score >= ``conf``, best first."""
    return sorted(
        (d for d in dets if d.class_id == class_id and d.score >= conf), key=lambda d: -d.score
    )


def match_class(
    mine: list[Detection], gts: np.ndarray, crowd: np.ndarray
) -> tuple[list[str], np.ndarray]:
    """Greedy matching of one image's detections of one class, best first (``ranked``).

    ``gts``/``crowd``: (G, 4)/(Q, 4) xyxy true boxes of that class, non-crowd and crowd.
    Each detection takes the unmatched non-crowd box of highest IoU if that IoU >= 0.5
    (``TP``); otherwise it is ``CROWD`` where it overlaps a crowd box at IoU >= 0.5 (neither
    a true nor a false positive), else ``FP``. Returns the outcomes (one per detection) and
    the (G,) bool mask of the matched true boxes.
    """
    gts, crowd = gts.reshape(-1, 4), crowd.reshape(-1, 4)
    used = np.zeros(len(gts), dtype=bool)
    outcome = []
    for d in mine:
        if len(gts):
            iou = box_iou_np(d.box_xyxy[None], gts)[0]
            iou[used] = -1
            j = int(np.argmax(iou))
            if iou[j] >= 0.5:
                used[j] = True
                outcome.append(TP)
                continue
        hit_crowd = len(crowd) and box_iou_np(d.box_xyxy[None], crowd).max() >= 0.5
        outcome.append(CROWD if hit_crowd else FP)
    return outcome, used


def true_boxes(labels, class_id: int) -> tuple[np.ndarray, np.ndarray]:
    """(G, 4) non-crowd and (Q, 4) crowd xyxy boxes of class ``class_id`` in ``labels``."""
    gts = [lb.box_xyxy for lb in labels if lb.class_id == class_id and not lb.iscrowd]
    crowd = [lb.box_xyxy for lb in labels if lb.class_id == class_id and lb.iscrowd]
    return np.array(gts).reshape(-1, 4), np.array(crowd).reshape(-1, 4)


def coco_eval(ranked: list[list[Detection]], split: DatasetSplit) -> COCOeval | None:
    """pycocotools' COCOeval of per-image detections (split order: the first ``len(ranked)``
    images), evaluated, accumulated and summarised; None where there is no detection."""
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    img_ids = [split.images[i]["id"] for i in range(len(ranked))]
    results = []
    for i, ds in enumerate(ranked):
        for d in ds:
            x1, y1, x2, y2 = (float(v) for v in d.box_xyxy)
            results.append(
                {
                    "image_id": img_ids[i],
                    "category_id": split.category_ids[d.class_id],
                    "bbox": [x1, y1, x2 - x1, y2 - y1],
                    "score": float(d.score),
                }
            )
    if not results:
        return None
    with contextlib.redirect_stdout(io.StringIO()):
        gt = COCO(str(split.annotation_file))
        ev = COCOeval(gt, gt.loadRes(results), "bbox")
        ev.params.imgIds = img_ids
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    return ev


def score(
    dets: SplitDetections | list[list[Detection]],
    split: DatasetSplit,
    operating_conf: float,
    bootstrap: int = 0,
    bootstrap_seed: int = 0,
) -> EvalResult:
    """COCOeval + operating-point precision/recall of per-image detections (split order).

    A plain list is both mAP's candidates and the deployed detections. ``bootstrap``: that
    many resamples of the images for 95 % intervals of AP (vlink.training.ap_bootstrap).
    """
    if not isinstance(dets, SplitDetections):
        dets = SplitDetections(dets, dets, False)
    n = len(dets)
    C = len(split.class_names)
    ap50 = np.full(C, np.nan)
    ap = np.full(C, np.nan)
    map50 = map5095 = 0.0
    intervals = None
    ev = coco_eval(dets.ranked, split)
    if ev is not None:
        map5095, map50 = float(ev.stats[0]), float(ev.stats[1])
        ap50, ap, _, _ = ap_from_precision(ev.eval["precision"])
        if bootstrap:
            intervals = bootstrap_ap(ev, bootstrap, bootstrap_seed).to_dict(split.class_names)
    elif bootstrap:
        intervals = {"resamples": bootstrap, "skipped": "no detection: AP is 0 in any resample"}
    tp = np.zeros(C)
    fp = np.zeros(C)
    n_true = np.zeros(C, dtype=int)
    for i, ds in enumerate(dets.deployed):
        labels = split.labels(i)
        for k in range(C):
            gts, crowd = true_boxes(labels, k)
            n_true[k] += len(gts)
            mine = ranked(ds, k, operating_conf)
            outcome, _ = match_class(mine, gts, crowd)
            tp[k] += outcome.count(TP)
            fp[k] += outcome.count(FP)
    with np.errstate(invalid="ignore", divide="ignore"):
        prec_k = np.where(tp + fp > 0, tp / (tp + fp), np.nan)
        rec_k = np.where(n_true > 0, tp / np.maximum(n_true, 1), np.nan)
    per = [
        ClassMetrics(
            split.class_names[k],
            int(n_true[k]),
            float(ap50[k]),
            float(ap[k]),
            float(prec_k[k]),
            float(rec_k[k]),
        )
        for k in range(C)
    ]
    P = float(tp.sum() / (tp.sum() + fp.sum())) if tp.sum() + fp.sum() else float("nan")
    R = float(tp.sum() / n_true.sum()) if n_true.sum() else float("nan")
    if n_true.sum():  # no detection at all: 0
        map50, map5095 = max(map50, 0.0), max(map5095, 0.0)
    else:  # no ball to find: undefined (COCOeval's -1), not 0
        map50 = map5095 = float("nan")
    return EvalResult(
        map50,
        map5095,
        P,
        R,
        operating_conf,
        n,
        per,
        dets.every_class,
        intervals,
    )
