"""One box IoU: the localiser's evaluation and its box-fill check use the detector's
``box_iou_np``, which gives the numbers of the IoU the localiser kept before."""

from __future__ import annotations

import numpy as np

import vlink.localizer.crop as crop
from vlink.detector.postprocess import box_iou_np
from vlink.localizer.eval import match_boxes


def _iou_reference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The localiser's own IoU (edge xyxy), as it was."""
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(rb - lt, 0, None), axis=2)
    area_a = np.prod(a[:, 2:] - a[:, :2], axis=1)
    area_b = np.prod(b[:, 2:] - b[:, :2], axis=1)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def _boxes(rng: np.random.Generator, n: int) -> np.ndarray:
    xy = rng.uniform(0, 400, (n, 2))
    return np.c_[xy, xy + rng.uniform(0, 80, (n, 2))]  # zero-area boxes included (w or h 0)


def test_the_detectors_iou_gives_the_localisers_numbers_on_valid_boxes():
    rng = np.random.default_rng(0)
    for _ in range(50):
        a, b = _boxes(rng, 7), _boxes(rng, 5)
        a[0, 2:] = a[0, :2]  # a point box: IoU 0 either way
        np.testing.assert_allclose(box_iou_np(a, b), _iou_reference(a, b), rtol=1e-12, atol=0)
    assert not hasattr(crop, "iou_matrix")  # the second IoU is gone


def test_matching_takes_lists_as_before():
    gt = [[0, 0, 10, 10], [20, 20, 30, 30]]
    det = [[21, 21, 31, 31], [0, 0, 10, 9]]
    assert match_boxes(np.asarray(det), np.array([0.9, 0.8]), np.asarray(gt)) == {1: 0, 0: 1}
