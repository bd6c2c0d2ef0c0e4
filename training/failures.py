"""The errors behind the metrics: each false positive and each missed ball, and its kind.

``vlink val`` reports them beside the mAP table, so that a number such as "AP50 0.978" comes
with what costs it: balls the model never found, or distractors it took for balls.

Matching is the evaluator's (:func:`vlink.training.evaluate.match_class`: greedy, best
first, IoU >= 0.5 at the operating threshold), so the counts here add up to its precision
and recall. Each error then gets a kind, as in the usual taxonomy of detection errors, with
a foreground IoU ``T_FG`` = 0.5 and a background IoU ``T_BG`` = 0.1:

False positive (a detection of class k that matched no true ball of k), the first that holds:
  ``duplicate``     IoU >= T_FG with a ball of k that a better detection already took;
  ``class``         IoU >= T_FG with a ball of another class (right place, wrong colour);
  ``localisation``  T_BG <= IoU < T_FG with a ball of k (a box that is off);
  ``both``          T_BG <= IoU < T_FG with a ball of another class;
  ``background``    IoU < T_BG with every ball, crowd balls of k aside (a distractor, a
                    shadow, the table).

Missed ball (a non-crowd true ball of class k that no detection of k took):
  ``class``         a detection of another class covers it at IoU >= T_FG;
  ``merged``        a detection of k covers it at IoU >= T_FG but took another ball (one
                    box for two balls that overlap in the image);
  ``localisation``  a detection of k overlaps it at T_BG <= IoU < T_FG;
  ``missed``        none of these, at the operating threshold.
Each miss carries ``best_score``, the highest score of any detection of k at IoU >= T_FG
with it: for a ``missed`` ball that detection lies below the operating threshold (found, but
not trusted), and 0 says the model did not find it at all, down to the low threshold the
detections were collected at (``eval_conf``).

Balls marked iscrowd are neither missed nor counted as overlaps of false positives of their
own class (as in the evaluator); they still count as "another class" for a detection.
"""

from __future__ import annotations

import io
import os
from collections import Counter
from dataclasses import asdict, dataclass, field

import numpy as np

from vlink.data.dataset import DatasetSplit
from vlink.detector.detection import Detection
from vlink.detector.postprocess import box_iou_np
from vlink.io import write_bytes
from vlink.training.evaluate import FP, match_class, ranked, true_boxes

T_FG = 0.5  #: IoU of a detection that found a ball
T_BG = 0.1  #: IoU below which a detection lies on no ball

FP_KINDS = ("duplicate", "class", "localisation", "both", "background")
MISS_KINDS = ("class", "merged", "localisation", "missed")


@dataclass(frozen=True)
class FalsePositive:
    image_index: int  #: position in the split
    file_name: str
    class_name: str  #: the class the model said
    score: float
    box_xyxy: tuple[float, float, float, float]  #: [px] of the image
    kind: str  #: one of FP_KINDS
    other: str | None  #: the class of the true ball the kind refers to (None: background)
    iou: float  #: IoU with that ball (background: the largest with any ball, < T_BG)


@dataclass(frozen=True)
class Miss:
    image_index: int
    file_name: str
    class_name: str  #: the true ball's class
    box_xyxy: tuple[float, float, float, float]
    area: float  #: [px^2] the ball's visible pixels (COCO area)
    visible_fraction: float  #: of the ball's disc not hidden by other objects
    kind: str  #: one of MISS_KINDS
    other: str | None  #: the class it was taken for (kind "class"), else None
    best_score: float  #: see the module docstring


@dataclass
class ErrorReport:
    """Counts by class and kind of every error, and the worst of them (``top`` each)."""

    conf_threshold: float
    class_names: list[str]
    fp_counts: dict[str, dict[str, int]]
    miss_counts: dict[str, dict[str, int]]
    false_positives: list[FalsePositive] = field(default_factory=list)  #: highest score first
    misses: list[Miss] = field(default_factory=list)  #: largest visible area first

    def to_dict(self) -> dict:
        return asdict(self)

    def table(self) -> str:
        """Per class: the false positives and the misses at the operating threshold by kind."""
        head = f"{'errors @' + format(self.conf_threshold, 'g'):<14}"
        fps = "".join(f"{k[:6]:>8}" for k in FP_KINDS)
        miss = "".join(f"{k[:6]:>8}" for k in MISS_KINDS)
        rows = [f"{head}| false positives: {fps} | misses: {miss}"]
        for c in self.class_names:
            f = "".join(f"{self.fp_counts[c][k]:>8}" for k in FP_KINDS)
            m = "".join(f"{self.miss_counts[c][k]:>8}" for k in MISS_KINDS)
            rows.append(f"{c:<14}|{'':>18}{f} |{'':>9}{m}")
        return "\n".join(rows)


def _box(b: np.ndarray) -> tuple[float, float, float, float]:
    return tuple(round(float(v), 1) for v in b)  # type: ignore[return-value]


def _boxes(dets: list[Detection]) -> np.ndarray:
    """(N, 4) xyxy boxes of ``dets``."""
    return np.array([d.box_xyxy for d in dets]).reshape(-1, 4)


def _ious(box: np.ndarray, others: np.ndarray) -> np.ndarray:
    """(N,) IoU of ``box`` with each of the (N, 4) ``others``."""
    return box_iou_np(box[None], others)[0] if len(others) else np.zeros(0)


def _best(box: np.ndarray, others: np.ndarray) -> tuple[int, float]:
    """(index, IoU) of the box in (N, 4) ``others`` that overlaps ``box`` most; (-1, 0)."""
    iou = _ious(box, others)
    if not len(iou):
        return -1, 0.0
    j = int(np.argmax(iou))
    return j, float(iou[j])


def image_errors(
    dets: list[Detection], split: DatasetSplit, i: int, conf: float
) -> tuple[list[FalsePositive], list[Miss]]:
    """The false positives and misses of image ``i`` (its detections ``dets``)."""
    labels = split.labels(i)
    name = split.images[i]["file_name"]
    all_boxes = np.array([lb.box_xyxy for lb in labels]).reshape(-1, 4)
    fps: list[FalsePositive] = []
    misses: list[Miss] = []
    for k, cname in enumerate(split.class_names):
        gts, crowd = true_boxes(labels, k)
        mine = ranked(dets, k, conf)
        outcome, used = match_class(mine, gts, crowd)
        other_idx = [n for n, lb in enumerate(labels) if lb.class_id != k]
        for d, o in zip(mine, outcome, strict=True):
            if o != FP:
                continue
            _, iou_same = _best(d.box_xyxy, gts)
            j, iou_other = _best(d.box_xyxy, all_boxes[other_idx])
            other = labels[other_idx[j]].class_name if j >= 0 and iou_other >= T_BG else None
            if iou_same >= T_FG:
                kind, other, iou = "duplicate", cname, iou_same
            elif iou_other >= T_FG:
                kind, iou = "class", iou_other
            elif iou_same >= T_BG:
                kind, other, iou = "localisation", cname, iou_same
            elif iou_other >= T_BG:
                kind, iou = "both", iou_other
            else:
                kind, other, iou = "background", None, max(iou_same, iou_other)
            fps.append(
                FalsePositive(i, name, cname, float(d.score), _box(d.box_xyxy), kind, other, iou)
            )
        ball_labels = [lb for lb in labels if lb.class_id == k and not lb.iscrowd]
        taken = [d for d in dets if d.class_id != k and d.score >= conf]
        same = [d for d in dets if d.class_id == k]
        same_scores = np.array([d.score for d in same])
        for lb, found in zip(ball_labels, used, strict=True):
            if found:
                continue
            j, iou = _best(lb.box_xyxy, _boxes(taken))
            ious = _ious(lb.box_xyxy, _boxes(same))
            at_conf = ious[same_scores >= conf]
            other = None
            if iou >= T_FG:
                kind, other = "class", taken[j].class_name
            elif (at_conf >= T_FG).any():
                kind = "merged"
            elif (at_conf >= T_BG).any():
                kind = "localisation"
            else:
                kind = "missed"
            best = same_scores[ious >= T_FG].max(initial=0.0)
            misses.append(
                Miss(
                    i,
                    name,
                    cname,
                    _box(lb.box_xyxy),
                    lb.area,
                    lb.visible_fraction,
                    kind,
                    other,
                    float(best),
                )
            )
    return fps, misses


def analyse(
    dets: list[list[Detection]], split: DatasetSplit, conf: float, top: int = 16
) -> ErrorReport:
    """Every error of the per-image detections ``dets`` (split order) at threshold ``conf``;
    the report lists the ``top`` highest-scoring false positives and ``top`` largest misses."""
    fps: list[FalsePositive] = []
    misses: list[Miss] = []
    for i, ds in enumerate(dets):
        f, m = image_errors(ds, split, i, conf)
        fps += f
        misses += m
    names = list(split.class_names)
    fc = Counter((e.class_name, e.kind) for e in fps)
    mc = Counter((e.class_name, e.kind) for e in misses)
    return ErrorReport(
        conf,
        names,
        {c: {k: fc[c, k] for k in FP_KINDS} for c in names},
        {c: {k: mc[c, k] for k in MISS_KINDS} for c in names},
        sorted(fps, key=lambda e: (-e.score, e.image_index))[:top],
        sorted(misses, key=lambda e: (-e.area, e.image_index))[:top],
    )


def _crop(rgb: np.ndarray, box, pad: float = 1.0, least: int = 48):
    """The box grown by ``pad`` of its size each side (at least ``least`` px square), and the
    box in the crop's pixels."""
    h, w = rgb.shape[:2]
    x1, y1, x2, y2 = box
    half = max(least / 2, (1 + 2 * pad) * max(x2 - x1, y2 - y1) / 2)
    cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
    u1, v1 = int(max(0, cx - half)), int(max(0, cy - half))
    u2, v2 = int(min(w, cx + half)), int(min(h, cy + half))
    return rgb[v1:v2, u1:u2], (x1 - u1, y1 - v1, x2 - u1, y2 - v1)


def _colour(class_name: str | None) -> str:
    return (class_name or "").removesuffix("_ball")


def caption(e: FalsePositive | Miss, conf_threshold: float) -> str:
    """Two lines that say what an error of :func:`plot_errors` is, in words: what the model
    said or missed, then why it counts (the kind of the module docstring)."""
    if isinstance(e, FalsePositive):
        why = {
            "duplicate": "2nd box on a ball",
            "class": f"on a {_colour(e.other)} ball",
            "localisation": f"box off (IoU {e.iou:.2f})",
            "both": f"off, on a {_colour(e.other)} ball",
            "background": "on no ball",
        }[e.kind]
        return f"false {_colour(e.class_name)}, score {e.score:.2f}\n{why}"
    if e.kind == "missed":
        why = (
            f"found at {e.best_score:.2f} < {conf_threshold:g}"
            if e.best_score > 0
            else "not found at all"
        )
    else:
        why = {
            "class": f"taken for {_colour(e.other)}",
            "merged": "one box for 2 balls",
            "localisation": "box off the ball",
        }[e.kind]
    return f"missed {_colour(e.class_name)} ({e.visible_fraction:.0%} seen)\n{why}"


def plot_errors(
    report: ErrorReport, split: DatasetSplit, png_path: str | os.PathLike[str], cols: int = 8
) -> bool:
    """A contact sheet: a crop round each listed false positive (top rows, highest score
    first) and each listed miss (below, largest first), the box drawn, captioned by
    :func:`caption`.
    Returns False, writing nothing, where the report lists no error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    items = [("FP", e) for e in report.false_positives] + [("miss", e) for e in report.misses]
    if not items:
        return False
    rows = -(-len(report.false_positives) // cols) + -(-len(report.misses) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(1.6 * cols, 2.2 * rows), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    n_fp_rows = -(-len(report.false_positives) // cols)
    cache: dict[int, np.ndarray] = {}
    for n, (what, e) in enumerate(items):
        m = n if what == "FP" else n - len(report.false_positives) + n_fp_rows * cols
        ax = axes.flat[m]
        if e.image_index not in cache:
            cache[e.image_index] = split.read_rgb(e.image_index)
        rgb = cache[e.image_index]
        crop, (a, b, c, d) = _crop(rgb, e.box_xyxy)
        ax.imshow(crop, interpolation="nearest")
        colour = "magenta" if what == "FP" else "cyan"
        ax.add_patch(Rectangle((a, b), c - a, d - b, fill=False, ec=colour, lw=1.2))
        ax.set_title(f"{caption(e, report.conf_threshold)}\n#{e.image_index}", fontsize=7)
    fig.suptitle(
        f"errors at score >= {report.conf_threshold:g}: false positives (magenta), "
        "missed balls (cyan)",
        fontsize=9,
    )
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    write_bytes(png_path, buf.getvalue())
    return True
