"""The error report of ``vlink val``: each kind of error from a detection built to make it,
and the counts add up to the evaluator's precision and recall on any detections."""

from __future__ import annotations

import numpy as np
import pytest

from vlink.data.dataset import DatasetSplit
from vlink.detector.detection import Detection
from vlink.training.evaluate import score
from vlink.training.failures import FP_KINDS, MISS_KINDS, analyse, image_errors, plot_errors
from vlink.training.toy_data import write_toy_split

CONF = 0.25


@pytest.fixture(scope="module")
def split(tmp_path_factory):
    root = tmp_path_factory.mktemp("failures") / "val"
    return DatasetSplit(write_toy_split(root, 24, np.random.default_rng(3), crowd_every=4))


def _det(box, cls: int, split: DatasetSplit, s: float = 0.9) -> Detection:
    return Detection(np.asarray(box, dtype=np.float64), s, cls, split.class_names[cls])


def _oracle(split: DatasetSplit, i: int) -> list[Detection]:
    return [_det(lb.box_xyxy, lb.class_id, split) for lb in split.labels(i)]


def _ball_image(split: DatasetSplit) -> tuple[int, object]:
    """An image and one of its non-crowd balls."""
    for i in range(len(split)):
        for lb in split.labels(i):
            if not lb.iscrowd:
                return i, lb
    raise AssertionError("the toy split has no ball")


def _empty_corner(split: DatasetSplit, i: int, size: float = 12.0) -> np.ndarray:
    """A box overlapping no ball of image ``i``."""
    from vlink.detector.postprocess import box_iou_np

    boxes = np.array([lb.box_xyxy for lb in split.labels(i)]).reshape(-1, 4)
    for x in range(0, 240, 8):
        for y in range(0, 200, 8):
            b = np.array([x, y, x + size, y + size], dtype=np.float64)
            if not len(boxes) or box_iou_np(b[None], boxes).max() == 0:
                return b
    raise AssertionError("no empty corner")


def test_an_oracle_makes_no_error(split):
    r = analyse([_oracle(split, i) for i in range(len(split))], split, CONF)
    assert all(n == 0 for c in r.fp_counts.values() for n in c.values())
    assert all(n == 0 for c in r.miss_counts.values() for n in c.values())
    assert r.false_positives == [] and r.misses == []


def test_each_kind_from_the_detection_that_makes_it(split):
    i, ball = _ball_image(split)
    k = ball.class_id
    other = (k + 1) % len(split.class_names)
    rest = [d for d in _oracle(split, i) if not np.array_equal(d.box_xyxy, ball.box_xyxy)]
    x1, y1, x2, y2 = ball.box_xyxy
    w = x2 - x1
    shifted = [x1 + 0.6 * w, y1, x2 + 0.6 * w, y2]  # IoU 0.25 with the ball
    near = [x1 + 0.15 * w, y1, x2 + 0.15 * w, y2]  # IoU 0.74

    def kinds(extra):
        fps, misses = image_errors(rest + extra, split, i, CONF)
        return [(e.kind, e.other) for e in fps], [(e.kind, e.other, e.best_score) for e in misses]

    name, oname = split.class_names[k], split.class_names[other]
    # found, and found again with a lower score
    dup = [_det(ball.box_xyxy, k, split), _det(ball.box_xyxy, k, split, 0.5)]
    assert kinds(dup) == ([("duplicate", name)], [])
    # right place, wrong class: a false positive of the other class and a miss of this one
    assert kinds([_det(near, other, split)]) == (
        [("class", name)],
        [("class", oname, 0.0)],
    )
    assert kinds([_det(shifted, k, split)]) == (
        [("localisation", name)],
        [("localisation", None, 0.0)],
    )
    assert kinds([_det(shifted, other, split)]) == ([("both", name)], [("missed", None, 0.0)])
    far = _empty_corner(split, i)
    assert kinds([_det(ball.box_xyxy, k, split), _det(far, k, split)]) == (
        [("background", None)],
        [],
    )
    # not found at all, or found under the operating threshold
    assert kinds([]) == ([], [("missed", None, 0.0)])
    assert kinds([_det(ball.box_xyxy, k, split, 0.1)]) == ([], [("missed", None, 0.1)])


def _two_ball_split(root, boxes_xywh: list[list[float]]) -> DatasetSplit:
    """One image holding blue balls at ``boxes_xywh`` (no pixels: labels only)."""
    from vlink.data.workspace import BALL_COLORS
    from vlink.io import write_json

    anns = [
        {"id": n + 1, "image_id": 1, "category_id": 1, "bbox": b, "area": b[2] * b[3],
         "iscrowd": 0, "center_cam": [0, 0, 1], "center_world": [0, 0, 1], "radius": 0.04}
        for n, b in enumerate(boxes_xywh)
    ]  # fmt: skip
    cats = [{"id": n + 1, "name": c} for n, c in enumerate(BALL_COLORS)]
    images = [{"id": 1, "file_name": "rgb/000000.png", "depth_file": "depth/000000.png",
               "width": 64, "height": 64, "K": np.eye(3).tolist(),
               "T_world_cam": np.eye(4).tolist()}]  # fmt: skip
    write_json(
        root / "annotations.json", {"images": images, "annotations": anns, "categories": cats}
    )
    return DatasetSplit(root)


def test_one_box_over_two_balls_finds_one_and_merges_the_other(tmp_path):
    two = _two_ball_split(tmp_path, [[10, 10, 20, 20], [12, 10, 20, 20]])  # IoU 0.82
    over_both = _det([11, 10, 31, 30], 0, two)
    clutter = _det([40, 40, 50, 50], 0, two, 0.5)
    fps, misses = image_errors([over_both, clutter], two, 0, CONF)
    assert [(e.kind, e.score) for e in fps] == [("background", 0.5)]
    assert [(e.kind, e.best_score) for e in misses] == [("merged", 0.9)]
    r = score([[over_both, clutter]], two, CONF).for_class("blue_ball")
    assert (r.precision, r.recall) == (0.5, 0.5)  # one of two found, one of two boxes right


def test_counts_add_up_to_the_evaluators_precision_and_recall(split, tmp_path):
    rng = np.random.default_rng(0)
    dets = []
    for i in range(len(split)):
        ds = []
        for lb in split.labels(i):
            if rng.random() < 0.2:
                continue  # missed
            cls = lb.class_id if rng.random() < 0.8 else int(rng.integers(0, 4))
            box = lb.box_xyxy + rng.normal(0, 3, 4)
            ds.append(_det(box, cls, split, float(rng.uniform(0.05, 1))))
        for _ in range(int(rng.integers(0, 3))):  # clutter
            c = rng.uniform(10, 200, 2)
            ds.append(
                _det(
                    [*c, *(c + rng.uniform(5, 30, 2))],
                    int(rng.integers(0, 4)),
                    split,
                    float(rng.uniform(0, 1)),
                )
            )
        dets.append(ds)
    r = score(dets, split, CONF)
    e = analyse(dets, split, CONF, top=5)
    assert len(e.false_positives) == 5 and len(e.misses) == 5
    assert [f.score for f in e.false_positives] == sorted(
        (f.score for f in e.false_positives), reverse=True
    )
    assert all(c.n_true > 0 and not np.isnan(c.precision) for c in r.per_class)
    for c in r.per_class:
        fp = sum(e.fp_counts[c.name][k] for k in FP_KINDS)
        miss = sum(e.miss_counts[c.name][k] for k in MISS_KINDS)
        tp = round(c.recall * c.n_true)
        assert miss == c.n_true - tp
        assert c.precision == pytest.approx(tp / (tp + fp))
    plot_errors(e, split, tmp_path / "errors.png")
    assert (tmp_path / "errors.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
