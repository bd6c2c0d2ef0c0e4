"""The detector's post-processing, one function at a time, on hand-built boxes.

:mod:`vlink.detector.postprocess`: the IoU of xyxy boxes (overlapping, touching, disjoint,
zero-area and inverted boxes), greedy NMS (the keep list of hand-built boxes, a box exactly
at the IoU threshold, ties in score kept in input order, the ``max_keep`` cap), and
:func:`postprocess` (a score exactly at the threshold, per-class independence, the map back
to the image through the letterbox and its clip to the border, boxes lying on the padding,
both labellings) and the :class:`RawDetector` pipeline. Every expected number is worked by
hand on values floating point represents exactly; no network, the file runs in well under
a second.
"""

from __future__ import annotations

import numpy as np
import pytest

from vlink.detector.detection import Detection
from vlink.detector.postprocess import (
    CLASS_OFFSET,
    RawDetector,
    box_iou_np,
    nms_np,
    postprocess,
)
from vlink.detector.preprocess import LetterboxInfo, letterbox_info

NAMES = ["red", "green", "blue"]
#: the identity letterbox of a 100 x 100 image on a 100 x 100 canvas
IDENT = LetterboxInfo(width=100, height=100, sx=1.0, sy=1.0, pad_x=0, pad_y=0)


def _iou(a, b) -> np.ndarray:
    return box_iou_np(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))


def _disjoint(n: int) -> np.ndarray:
    """``n`` 4 x 4 boxes on a row, 10 px apart, pairwise disjoint (IoU 0)."""
    x = 10.0 * np.arange(n, dtype=np.float64)
    return np.stack([x, np.zeros(n), x + 4.0, np.full(n, 4.0)], axis=1)


# --------------------------------------------------------------------------- box_iou_np


def test_iou_known_answers_overlap_nesting_and_identity():
    a = [[0.0, 0.0, 2.0, 2.0]]
    b = [[1.0, 1.0, 3.0, 3.0], [0.0, 0.0, 2.0, 2.0], [0.0, 0.0, 1.0, 2.0], [1.0, 0.0, 4.0, 2.0]]
    # overlap 1 of union 7; identical; half-nested 2 / 4; 1 x 2 strip of union 4 + 6 - 2
    np.testing.assert_array_equal(_iou(a, b), [[1 / 7, 1.0, 0.5, 2 / 8]])


def test_iou_is_m_by_k_and_symmetric():
    a = np.array([[0.0, 0.0, 2.0, 2.0], [0.0, 0.0, 4.0, 1.0]])
    b = np.array([[1.0, 0.0, 3.0, 2.0], [0.0, 0.0, 1.0, 1.0], [5.0, 5.0, 6.0, 6.0]])
    got = box_iou_np(a, b)
    assert got.shape == (2, 3) and got.dtype == np.float64
    # a0 & b0: 2 / 6; a0 & b1: 1 / 4; a1 & b0: 2 / (4 + 4 - 2); a1 & b1: 1 / 4
    np.testing.assert_array_equal(got, [[2 / 6, 1 / 4, 0.0], [2 / 6, 1 / 4, 0.0]])
    np.testing.assert_array_equal(box_iou_np(b, a), got.T)


def test_iou_of_touching_and_disjoint_boxes_is_zero():
    a = [[0.0, 0.0, 1.0, 1.0]]
    # sharing an edge, a corner; apart in x only (the y extents agree), in y only, in both
    b = [
        [1.0, 0.0, 2.0, 1.0],
        [1.0, 1.0, 2.0, 2.0],
        [2.0, 0.0, 3.0, 1.0],
        [0.0, 3.0, 1.0, 4.0],
        [5.0, 5.0, 6.0, 6.0],
    ]
    np.testing.assert_array_equal(_iou(a, b), np.zeros((1, 5)))


def test_iou_of_zero_area_boxes_is_zero_not_nan():
    point = [[1.0, 1.0, 1.0, 1.0]]
    line = [[0.0, 1.0, 3.0, 1.0]]
    square = [[0.0, 0.0, 2.0, 2.0]]
    for a, b in [(point, point), (line, line), (point, square), (line, square)]:
        got = _iou(a, b)
        assert np.isfinite(got).all() and got[0, 0] == 0.0


def test_iou_clips_an_inverted_box_to_zero_area():
    """A box with x2 < x1 (or y2 < y1) overlaps nothing: its IoU is 0, finite."""
    inverted = [[3.0, 0.0, 2.0, 1.0]]  # width -1, height 1
    square = [[0.0, 0.0, 1.0, 1.0]]
    np.testing.assert_array_equal(_iou(inverted, square), [[0.0]])
    np.testing.assert_array_equal(_iou(square, inverted), [[0.0]])
    # beside a real box in the same call: the real pair keeps its IoU 2 / 4
    pair = np.array([[0.0, 0.0, 2.0, 2.0], [3.0, 3.0, 1.0, 1.0]])  # second: both sides -2
    wide = np.array([[0.0, 0.0, 2.0, 1.0]])
    np.testing.assert_array_equal(box_iou_np(wide, pair), [[0.5, 0.0]])
    np.testing.assert_array_equal(box_iou_np(pair, wide), [[0.5], [0.0]])


def test_iou_of_sub_pixel_boxes():
    """Sides under 1 px are measured as they are (no lower bound of 1 on a side)."""
    a = [[0.0, 0.0, 0.5, 0.5]]
    b = [[0.25, 0.0, 0.75, 0.5]]  # overlap 0.25 x 0.5 of union 0.25 + 0.25 - 0.125
    np.testing.assert_array_equal(_iou(a, b), [[0.125 / 0.375]])
    np.testing.assert_array_equal(_iou(a, a), [[1.0]])


def test_iou_union_floor_is_1e_minus_12():
    """Identical boxes of area 1e-14 px^2 score 1e-14 / 1e-12: the union's floor."""
    tiny = [[0.0, 0.0, 1e-7, 1e-7]]
    area = 1e-7 * 1e-7
    np.testing.assert_allclose(_iou(tiny, tiny), [[area / 1e-12]], rtol=1e-12)


def test_iou_of_empty_sets_has_the_empty_shape():
    none = np.zeros((0, 4))
    one = np.array([[0.0, 0.0, 1.0, 1.0]])
    assert box_iou_np(none, one).shape == (0, 1)
    assert box_iou_np(one, none).shape == (1, 0)


# --------------------------------------------------------------------------- nms_np


def test_nms_drops_the_overlapping_lower_score_and_keeps_score_order():
    boxes = np.array(
        [
            [20.0, 20.0, 30.0, 30.0],  # 0: alone, 0.7
            [0.0, 0.0, 10.0, 10.0],  # 1: 0.9
            [1.0, 0.0, 11.0, 10.0],  # 2: IoU 90 / 110 with 1, 0.8 -> dropped
            [9.0, 0.0, 19.0, 10.0],  # 3: IoU 10 / 190 with 1, 0.6 -> kept
        ]
    )
    scores = np.array([0.7, 0.9, 0.8, 0.6])
    keep = nms_np(boxes, scores, 0.5)
    assert keep.dtype == np.int64
    np.testing.assert_array_equal(keep, [1, 0, 3])


def test_nms_suppression_chains_only_through_kept_boxes():
    """A box dropped by the best one suppresses nothing: its own neighbour stays."""
    boxes = np.array([[0.0, 0.0, 4.0, 1.0], [1.0, 0.0, 5.0, 1.0], [2.0, 0.0, 6.0, 1.0]])
    # IoU(0, 1) = IoU(1, 2) = 3 / 5 > 0.5; IoU(0, 2) = 2 / 6 <= 0.5
    np.testing.assert_array_equal(nms_np(boxes, np.array([0.9, 0.8, 0.7]), 0.5), [0, 2])


def test_nms_keeps_a_box_exactly_at_the_iou_threshold():
    boxes = np.array([[0.0, 0.0, 3.0, 1.0], [1.0, 0.0, 4.0, 1.0]])  # IoU 2 / 4 = 0.5
    scores = np.array([0.9, 0.8])
    np.testing.assert_array_equal(nms_np(boxes, scores, 0.5), [0, 1])
    np.testing.assert_array_equal(nms_np(boxes, scores, 0.4999), [0])


def test_nms_ties_in_score_keep_input_order():
    # identical boxes of equal score: the first in input order survives
    same = np.array([[0.0, 0.0, 2.0, 2.0]] * 3)
    np.testing.assert_array_equal(nms_np(same, np.full(3, 0.5), 0.5), [0])
    np.testing.assert_array_equal(nms_np(same[:2], np.array([0.5, 0.6]), 0.5), [1])
    # many disjoint boxes on three score levels: score descending, input order within a level
    rng = np.random.default_rng(7)
    scores = rng.choice([0.3, 0.6, 0.9], size=64)
    want = np.concatenate([np.flatnonzero(scores == v) for v in (0.9, 0.6, 0.3)])
    np.testing.assert_array_equal(nms_np(_disjoint(64), scores, 0.5), want)


def test_nms_keeps_every_disjoint_box_and_a_lone_box():
    np.testing.assert_array_equal(nms_np(_disjoint(2), np.array([0.2, 0.4]), 0.5), [1, 0])
    np.testing.assert_array_equal(nms_np(_disjoint(1), np.array([0.2]), 0.5), [0])


def test_nms_max_keep_is_the_head_of_the_full_result():
    boxes = _disjoint(5)
    scores = np.array([0.1, 0.5, 0.3, 0.9, 0.7])
    full = nms_np(boxes, scores, 0.5)
    np.testing.assert_array_equal(full, [3, 4, 1, 2, 0])
    for k in range(0, 7):
        np.testing.assert_array_equal(nms_np(boxes, scores, 0.5, max_keep=k), full[:k])
    np.testing.assert_array_equal(nms_np(boxes, scores, 0.5, max_keep=None), full)


def test_nms_of_no_boxes_is_empty_int64():
    keep = nms_np(np.zeros((0, 4)), np.zeros(0), 0.5)
    assert keep.shape == (0,) and keep.dtype == np.int64


# --------------------------------------------------------------------------- postprocess


def test_a_score_exactly_at_the_threshold_is_kept_in_both_labellings():
    boxes = np.array([[10.0, 10.0, 20.0, 20.0], [50.0, 50.0, 60.0, 60.0]])
    scores = np.array([[0.25, 0.0], [0.0, 0.2499]])
    for every in (False, True):
        dets = postprocess(boxes, scores, IDENT, NAMES, 0.25, 0.45, 10, every_class=every)
        assert [(d.score, d.class_id) for d in dets] == [(0.25, 0)]


def test_nothing_over_the_threshold_is_an_empty_list():
    boxes = np.array([[10.0, 10.0, 20.0, 20.0]])
    scores = np.array([[0.1, 0.2]])
    for every in (False, True):
        assert postprocess(boxes, scores, IDENT, NAMES, 0.5, 0.45, 10, every_class=every) == []
    for every in (False, True):
        empty = postprocess(
            np.zeros((0, 4)), np.zeros((0, 2)), IDENT, NAMES, 0.5, 0.45, 10, every_class=every
        )
        assert empty == []


def test_a_single_candidate_is_one_detection_with_its_fields():
    boxes = np.array([[10.0, 20.0, 30.0, 40.0]], dtype=np.float32)
    scores = np.array([[0.1, 0.7, 0.2]], dtype=np.float32)
    (d,) = postprocess(boxes, scores, IDENT, NAMES, 0.5, 0.45, 10)
    assert isinstance(d, Detection)
    assert d.box_xyxy.dtype == np.float64 and d.box_xyxy.shape == (4,)
    np.testing.assert_array_equal(d.box_xyxy, [10.0, 20.0, 30.0, 40.0])
    assert type(d.score) is float and d.score == float(np.float32(0.7))
    assert type(d.class_id) is int and d.class_id == 1 and d.class_name == "green"


def test_best_class_nms_is_per_class():
    """The same box under two best classes is two detections; under one class, one."""
    box = [10.0, 10.0, 20.0, 20.0]
    boxes = np.array([box, box, [11.0, 10.0, 21.0, 20.0]])
    scores = np.array([[0.9, 0.0, 0.0], [0.0, 0.8, 0.0], [0.7, 0.0, 0.0]])
    dets = postprocess(boxes, scores, IDENT, NAMES, 0.25, 0.45, 10)
    assert [(d.class_name, d.score) for d in dets] == [("red", 0.9), ("green", 0.8)]
    # the offsets keep far-apart classes apart at the largest class index too
    assert CLASS_OFFSET > 1e6


def test_best_class_labels_each_box_once_by_its_argmax():
    boxes = np.array([[10.0, 10.0, 20.0, 20.0], [50.0, 50.0, 60.0, 60.0]])
    scores = np.array([[0.3, 0.6, 0.5], [0.4, 0.0, 0.45]])
    dets = postprocess(boxes, scores, IDENT, NAMES, 0.25, 0.45, 10)
    assert [(d.class_id, d.score) for d in dets] == [(1, 0.6), (2, 0.45)]
    np.testing.assert_array_equal(dets[1].box_xyxy, [50.0, 50.0, 60.0, 60.0])


def test_best_class_max_det_caps_the_total():
    boxes = _disjoint(4)
    scores = np.array([[0.5, 0.0], [0.0, 0.9], [0.7, 0.0], [0.0, 0.3]])
    info = LetterboxInfo(width=100, height=10, sx=1.0, sy=1.0, pad_x=0, pad_y=0)
    dets = postprocess(boxes, scores, info, NAMES, 0.25, 0.45, 2)
    assert [d.score for d in dets] == [0.9, 0.7]


def test_every_class_labels_each_pair_over_the_threshold_best_first():
    boxes = np.array([[10.0, 10.0, 20.0, 20.0], [50.0, 50.0, 60.0, 60.0]])
    scores = np.array([[0.3, 0.6, 0.1], [0.5, 0.0, 0.2]])
    dets = postprocess(boxes, scores, IDENT, NAMES, 0.25, 0.45, 10, every_class=True)
    assert [(d.class_id, d.score) for d in dets] == [(1, 0.6), (0, 0.5), (0, 0.3)]
    np.testing.assert_array_equal(dets[2].box_xyxy, [10.0, 10.0, 20.0, 20.0])
    np.testing.assert_array_equal(dets[1].box_xyxy, [50.0, 50.0, 60.0, 60.0])


def test_every_class_nms_suppresses_within_a_class_only():
    a, b = [10.0, 10.0, 20.0, 20.0], [11.0, 10.0, 21.0, 20.0]  # IoU 90 / 110
    boxes = np.array([a, b])
    scores = np.array([[0.9, 0.4], [0.8, 0.6]])
    dets = postprocess(boxes, scores, IDENT, NAMES, 0.25, 0.45, 10, every_class=True)
    # class 0: a (0.9) drops b (0.8); class 1: b (0.6) drops a (0.4)
    got = [(d.class_id, d.score, tuple(d.box_xyxy)) for d in dets]
    assert got == [(0, 0.9, tuple(a)), (1, 0.6, tuple(b))]


def test_every_class_max_det_is_per_class():
    boxes = _disjoint(3)
    scores = np.array([[0.9, 0.3], [0.8, 0.2], [0.7, 0.1]])
    info = LetterboxInfo(width=100, height=10, sx=1.0, sy=1.0, pad_x=0, pad_y=0)
    dets = postprocess(boxes, scores, info, NAMES, 0.05, 0.45, 2, every_class=True)
    assert [(d.class_id, d.score) for d in dets] == [(0, 0.9), (0, 0.8), (1, 0.3), (1, 0.2)]


def test_every_class_ties_across_classes_keep_the_lower_class_first():
    rng = np.random.default_rng(3)
    n = 40
    levels = rng.choice([0.3, 0.6], size=n)
    scores = np.stack([levels, levels], axis=1)  # each box: both classes at one score
    info = LetterboxInfo(width=10 * n, height=10, sx=1.0, sy=1.0, pad_x=0, pad_y=0)
    dets = postprocess(_disjoint(n), scores, info, NAMES, 0.25, 0.45, 100, every_class=True)
    got = [(d.score, d.class_id, d.box_xyxy[0] / 10.0) for d in dets]
    # score descending; within a score, class 0 before class 1; within a class, input order
    want = [
        (v, k, float(i)) for v in (0.6, 0.3) for k in (0, 1) for i in np.flatnonzero(levels == v)
    ]
    assert got == want


def test_best_class_ties_keep_input_order():
    rng = np.random.default_rng(5)
    n = 40
    levels = rng.choice([0.3, 0.6], size=n)
    scores = np.stack([levels, np.zeros(n)], axis=1)
    info = LetterboxInfo(width=10 * n, height=10, sx=1.0, sy=1.0, pad_x=0, pad_y=0)
    dets = postprocess(_disjoint(n), scores, info, NAMES, 0.25, 0.45, 100)
    got = [d.box_xyxy[0] / 10.0 for d in dets]
    assert got == [float(i) for v in (0.6, 0.3) for i in np.flatnonzero(levels == v)]


# the letterbox of a 200 x 100 (W x H) image on a 320 x 256 canvas: scale 1.6, pad_y 48
LB = letterbox_info(100, 200, (320, 256))


def test_the_letterbox_used_is_the_hand_computed_one():
    assert (LB.sx, LB.sy, LB.pad_x, LB.pad_y) == (1.6, 1.6, 0, 48)


def test_boxes_map_back_to_the_image_by_the_letterbox():
    canvas_box = [16.0, 64.0, 48.0, 96.0]  # ((16 - 0) / 1.6, (64 - 48) / 1.6, ...)
    for every in (False, True):
        (d,) = postprocess(
            np.array([canvas_box]), np.array([[0.9]]), LB, NAMES, 0.5, 0.45, 10, every_class=every
        )
        np.testing.assert_allclose(d.box_xyxy, [10.0, 10.0, 30.0, 30.0], rtol=0, atol=1e-12)
        # round trip: the image box maps onto the canvas box
        np.testing.assert_allclose(LB.to_input(d.box_xyxy)[0], canvas_box, rtol=0, atol=1e-12)


def test_boxes_are_clipped_to_the_image_border():
    # x from -16 to 336 on the canvas -> -10 .. 210 in the image -> 0 .. 200; y into the pads
    (d,) = postprocess(
        np.array([[-16.0, 32.0, 336.0, 224.0]]), np.array([[0.9]]), LB, NAMES, 0.5, 0.45, 10
    )
    np.testing.assert_allclose(d.box_xyxy, [0.0, 0.0, 200.0, 100.0], rtol=0, atol=1e-12)


#: a 100 x 50 image scaled by 2, padded by 10 on every side of a 220 x 120 canvas
PAD = LetterboxInfo(width=100, height=50, sx=2.0, sy=2.0, pad_x=10, pad_y=10)


@pytest.mark.parametrize(
    "pad_box",
    [
        [0.0, 40.0, 8.0, 60.0],  # left pad: x -> [0, 0]
        [212.0, 40.0, 220.0, 60.0],  # right pad: x -> [100, 100]
        [40.0, 0.0, 60.0, 8.0],  # top pad: y -> [0, 0]
        [40.0, 112.0, 60.0, 120.0],  # bottom pad: y -> [50, 50]
    ],
)
def test_a_box_entirely_on_the_padding_is_dropped_and_the_rest_kept(pad_box):
    inside = [30.0, 30.0, 50.0, 50.0]  # -> [10, 10, 20, 20]
    boxes = np.array([pad_box, inside])
    scores = np.array([[0.9], [0.8]])  # the padding box ranks first
    for every in (False, True):
        dets = postprocess(boxes, scores, PAD, NAMES, 0.5, 0.45, 10, every_class=every)
        assert [d.score for d in dets] == [0.8]
        np.testing.assert_array_equal(dets[0].box_xyxy, [10.0, 10.0, 20.0, 20.0])


def test_a_box_one_pixel_into_the_image_is_kept():
    # x from 0 to 12 on the canvas -> -5 .. 1 in the image -> 0 .. 1: width 1 (> 0)
    boxes = np.array([[0.0, 30.0, 12.0, 50.0], [11.0, 12.0, 12.0, 14.0]])
    dets = postprocess(boxes, np.array([[0.9], [0.8]]), PAD, NAMES, 0.5, 0.45, 10)
    np.testing.assert_array_equal(dets[0].box_xyxy, [0.0, 10.0, 1.0, 20.0])
    np.testing.assert_array_equal(dets[1].box_xyxy, [0.5, 1.0, 1.0, 2.0])


# --------------------------------------------------------------------------- RawDetector


class _Fixed(RawDetector):
    """A backend whose network returns fixed boxes and scores (batch of one)."""

    def __init__(self, boxes, scores, max_det=10):
        self.input_size = (320, 256)
        self.class_names = ["a", "b"]
        self.conf_threshold, self.nms_iou, self.max_det = 0.25, 0.45, max_det
        self._boxes = np.asarray(boxes, dtype=np.float32)[None]
        self._scores = np.asarray(scores, dtype=np.float32)[None]
        self.seen = []

    def raw(self, x):
        self.seen.append(x.shape)
        return np.zeros((1, 1)), self._boxes, self._scores


def test_raw_detector_base_has_no_network():
    with pytest.raises(NotImplementedError):
        RawDetector().raw(np.zeros((1, 3, 4, 4), np.float32))


def test_raw_detector_runs_preprocess_raw_and_postprocess():
    boxes = [[16.0, 64.0, 48.0, 96.0], [17.0, 64.0, 49.0, 96.0], [160.0, 64.0, 192.0, 96.0]]
    # box 0: a 0.9 / b 0.5; box 1 overlaps it: b 0.6; box 2: b 0.3 / a 0.2 (under 0.25)
    scores = [[0.9, 0.5], [0.1, 0.6], [0.2, 0.3]]
    det = _Fixed(boxes, scores)
    rgb = np.zeros((100, 200, 3), np.uint8)
    got = det(rgb)
    assert det.seen == [(1, 3, 256, 320)]
    assert [(d.class_name, round(d.score, 6)) for d in got] == [("a", 0.9), ("b", 0.6), ("b", 0.3)]
    np.testing.assert_allclose(got[0].box_xyxy, [10.0, 10.0, 30.0, 30.0], atol=1e-5)
    best, every = det.detect_both(rgb)
    assert [(d.class_id, d.score) for d in best] == [(d.class_id, d.score) for d in got]
    # every class: box 0's b (0.5) is dropped by box 1's b (0.6), IoU 31 / 33 > 0.45
    assert [(d.class_name, round(d.score, 6)) for d in every] == [
        ("a", 0.9),
        ("b", 0.6),
        ("b", 0.3),
    ]
    # box 1 under the threshold: box 0's b pair stands beside its a in every class only
    scores2 = [[0.9, 0.5], [0.1, 0.2], [0.2, 0.3]]
    _, every2 = _Fixed(boxes, scores2).detect_both(rgb)
    assert [(d.class_name, round(d.score, 6)) for d in every2] == [
        ("a", 0.9),
        ("b", 0.5),
        ("b", 0.3),
    ]


def test_raw_detector_passes_its_threshold_iou_and_max_det():
    boxes = [[16.0, 64.0, 48.0, 96.0], [24.0, 64.0, 56.0, 96.0], [160.0, 64.0, 192.0, 96.0]]
    scores = [[0.9, 0.0], [0.8, 0.0], [0.7, 0.0]]  # IoU(0, 1) = 24 / 40 = 0.6
    rgb = np.zeros((100, 200, 3), np.uint8)
    det = _Fixed(boxes, scores)
    assert [round(d.score, 6) for d in det(rgb)] == [0.9, 0.7]
    det.nms_iou = 0.6
    assert [round(d.score, 6) for d in det(rgb)] == [0.9, 0.8, 0.7]
    det.max_det = 1
    assert [round(d.score, 6) for d in det(rgb)] == [0.9]
    det.max_det, det.conf_threshold = 10, 0.75
    assert [round(d.score, 6) for d in det(rgb)] == [0.9, 0.8]
    best, every = det.detect_both(rgb)
    assert len(best) == len(every) == 2
