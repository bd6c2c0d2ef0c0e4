"""Localisation error of each method on a labelled split: box sources, matching, metrics.

Box sources, for every non-crowd ground-truth ball (``iscrowd = 0``; crowd labels are the
dataset's too-small or too-occluded balls):

- ``gt``: the ground-truth box;
- ``jitter<f>``: the ground-truth box with each of its four edges moved by ``U(-f, f)``
  times the box's width (x edges) or height (y edges), from a seeded generator;
- ``detector``: the detector's box matched to the ball at IoU >= ``iou`` (greedy by score,
  class-agnostic: a box that finds the ball localises it whatever its label); unmatched
  balls count as ``missed`` (detection recall), not as localisation failures.

Errors, with ``c`` the true centre and ``ĉ`` the estimate (world frame, through
:func:`~vlink.localizer.types.to_world` and the frame's ``T_world_cam``): the 3-D error
``||ĉ - c||``, its signed part along the viewing ray ``(ĉ - c)·c_cam/||c_cam||`` (camera
frame; negative = in front of the centre, towards the camera), and the lateral rest.
"""

from __future__ import annotations

import itertools
import re
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from vlink.detector.postprocess import box_iou_np
from vlink.localizer.api import localize_ex
from vlink.localizer.types import to_world


@dataclass(frozen=True)
class Sample:
    """One (ball, box source, method) outcome. Lengths in metres; NaN where it failed."""

    source: str
    jitter: float
    method: str
    image_id: int
    ann_id: int
    class_name: str
    depth_m: float  # z of the true centre, camera frame
    radius_m: float
    visible_fraction: float
    ok: bool
    reason: str
    err_m: float = float("nan")
    along_m: float = float("nan")
    lateral_m: float = float("nan")

    def to_dict(self) -> dict:
        return asdict(self)


def match_boxes(
    det_boxes: np.ndarray, det_scores: np.ndarray, gt_boxes: np.ndarray, iou: float = 0.5
) -> dict[int, int]:
    """Greedy matching, highest score first: ``{gt index: detection index}`` at IoU >= iou."""
    out: dict[int, int] = {}
    if len(det_boxes) == 0 or len(gt_boxes) == 0:
        return out
    M = box_iou_np(  # (G, D)
        np.asarray(gt_boxes, np.float64).reshape(-1, 4),
        np.asarray(det_boxes, np.float64).reshape(-1, 4),
    )
    for d in np.argsort(-np.asarray(det_scores), kind="stable"):
        cand = [(M[g, d], g) for g in range(len(gt_boxes)) if g not in out and M[g, d] >= iou]
        if cand:
            out[max(cand)[1]] = int(d)
    return out


def jitter_box(box: np.ndarray, frac: float, rng: np.random.Generator) -> np.ndarray:
    """Each edge moved by ``U(-frac, frac)`` x the box's width (x) or height (y); kept ordered."""
    w, h = box[2] - box[0], box[3] - box[1]
    b = box + rng.uniform(-frac, frac, size=4) * np.array([w, h, w, h])
    return np.array([min(b[0], b[2]), min(b[1], b[3]), max(b[0], b[2]), max(b[1], b[3])])


def score_estimate(est, c_cam: np.ndarray, c_world: np.ndarray, T_world_cam: np.ndarray):
    """(3-D error, along-ray error, lateral error) [m] of an estimate."""
    ray = c_cam / np.linalg.norm(c_cam)
    d_cam = est.center - c_cam
    along = float(d_cam @ ray)
    err = float(np.linalg.norm(to_world(est, T_world_cam).center - c_world))
    lateral = float(np.sqrt(max(err * err - along * along, 0.0)))
    return err, along, lateral


def evaluate_frame(
    frame,
    methods: dict[str, dict],
    jitters: Sequence[float],
    rng: np.random.Generator,
    detections: list | None = None,
    iou: float = 0.5,
    min_visible_fraction: float = 0.0,
) -> tuple[list[Sample], int, int]:
    """Samples of one :class:`~vlink.data.dataset.Frame`; also (balls, detector-missed balls).

    Args:
        methods: ``{label: {"method": name, **options}}``, the options as keywords or as
            ``"options"``: one object (:func:`~vlink.localizer.registry.make_options`).
        jitters: corner-jitter fractions (> 0) for the ``jitter<f>`` sources.
        detections: the detector's output for this frame, or None (no ``detector`` source).
    """
    labels = [
        lb for lb in frame.labels if not lb.iscrowd and lb.visible_fraction >= min_visible_fraction
    ]
    sources: list[tuple[str, float, list[np.ndarray | None]]] = [
        ("gt", 0.0, [lb.box_xyxy for lb in labels])
    ]
    for f in jitters:
        sources.append(
            (f"jitter{f:g}", float(f), [jitter_box(lb.box_xyxy, f, rng) for lb in labels])
        )
    missed = 0
    if detections is not None:
        boxes = np.array([d.box_xyxy for d in detections]).reshape(-1, 4)
        scores = np.array([d.score for d in detections])
        gt = np.array([lb.box_xyxy for lb in labels]).reshape(-1, 4)
        m = match_boxes(boxes, scores, gt, iou)
        missed = len(labels) - len(m)
        sources.append(
            ("detector", 0.0, [boxes[m[i]] if i in m else None for i in range(len(labels))])
        )
    T = frame.T_world_cam
    out: list[Sample] = []
    for src, f, boxes_src in sources:
        for lb, box in zip(labels, boxes_src, strict=True):
            if box is None:
                continue
            for label, spec in methods.items():
                opts = {k: v for k, v in spec.items() if k != "method"}
                res = localize_ex(frame.depth_m, box, frame.K, spec["method"], **opts)
                base = dict(
                    source=src,
                    jitter=f,
                    method=label,
                    image_id=frame.image_id,
                    ann_id=lb.id,
                    class_name=lb.class_name,
                    depth_m=float(lb.center_cam[2]),
                    radius_m=lb.radius,
                    visible_fraction=lb.visible_fraction,
                )
                if res.estimate is None:
                    out.append(Sample(**base, ok=False, reason=res.reason))
                    continue
                err, along, lat = score_estimate(res.estimate, lb.center_cam, lb.center_world, T)
                out.append(
                    Sample(**base, ok=True, reason="", err_m=err, along_m=along, lateral_m=lat)
                )
    return out, len(labels), missed


def _stats_mm(x: np.ndarray) -> dict[str, float | None]:
    if len(x) == 0:
        return {"mean_mm": None, "median_mm": None, "p95_mm": None, "max_mm": None}
    x = x * 1e3
    return {
        "mean_mm": float(np.mean(x)),
        "median_mm": float(np.median(x)),
        "p95_mm": float(np.percentile(x, 95)),
        "max_mm": float(np.max(x)),
    }


_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?")


def reason_kind(reason: str) -> str:
    """A failure reason without its figures, so that reasons of one kind count together:
    ``"fitted ball explains 149 of the 323 box pixels ... (needs 50%)"`` ->
    ``"fitted ball explains # of the # box pixels ..."``. The first clause only (a fallback
    appends its own after ``;``), without the parenthesised threshold or a ``: detail``."""
    head = reason.split(";")[0].split(":")[0].split("(")[0]
    return _NUMBER.sub("#", head).strip()


def summarize_group(samples: Sequence[Sample]) -> dict:
    """Metrics of one (source, method) group: failures and error statistics in mm."""
    ok = [s for s in samples if s.ok]
    err = np.array([s.err_m for s in ok])
    along = np.array([s.along_m for s in ok])
    lat = np.array([s.lateral_m for s in ok])
    n = len(samples)
    reasons = Counter(reason_kind(s.reason) for s in samples if not s.ok)
    top = dict(reasons.most_common(5))
    if len(reasons) > len(top):  # the counts still add up to n_failed
        top["other reasons"] = sum(reasons.values()) - sum(top.values())
    return {
        "n": n,
        "n_failed": n - len(ok),
        "failure_rate": (n - len(ok)) / n if n else None,
        **_stats_mm(err),
        "along_mean_mm": float(np.mean(along) * 1e3) if len(ok) else None,
        "along_median_mm": float(np.median(along) * 1e3) if len(ok) else None,
        "lateral_median_mm": float(np.median(lat) * 1e3) if len(ok) else None,
        "failure_reasons": top,
    }


def summarize(samples: Iterable[Sample], bands: Sequence[float]) -> dict:
    """``{source: {method: metrics + "by_depth": [band metrics]}}`` (bands: edges in m)."""
    samples = list(samples)
    out: dict[str, dict] = {}
    for src in dict.fromkeys(s.source for s in samples):
        out[src] = {}
        for m in dict.fromkeys(s.method for s in samples):
            group = [s for s in samples if s.source == src and s.method == m]
            met = summarize_group(group)
            met["by_depth"] = []
            for lo, hi in itertools.pairwise(bands):
                g = [s for s in group if lo <= s.depth_m < hi]
                if g:
                    met["by_depth"].append({"band_m": [lo, hi], **summarize_group(g)})
            out[src][m] = met
    return out
