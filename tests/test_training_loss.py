"""Region loss identities, anchor k-means and the COCO evaluator on oracle detections."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from vlink.detector.box_coder import STRIDE, BoxCoder
from vlink.detector.detection import Detection
from vlink.detector.postprocess import RawDetector
from vlink.detector.preprocess import letterbox_info
from vlink.training.anchors import kmeans_anchors, mean_best_iou
from vlink.training.loss import LossConfig, RegionLoss

torch.set_num_threads(1)
ANCHORS = [[12.0, 12.0], [20.0, 20.0], [28.0, 28.0], [36.0, 36.0], [48.0, 48.0]]
C = 3


def _perfect_raw(coder, target, h=4, w=5, big=12.0):
    """A raw grid whose responsible prediction decodes exactly to ``target`` (class, xyxy)."""
    raw = torch.full((1, 5 * (5 + C), h, w), 0.0, dtype=torch.float64)
    p = coder.split(raw)
    p[..., 4] = -big  # every objectness ~ 0
    cls, x1, y1, x2, y2 = target[:5]
    cx, cy, bw, bh = (x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1
    i, j = int(cy // STRIDE), int(cx // STRIDE)
    wh = torch.tensor([[bw, bh]])
    from vlink.training.loss import wh_iou_t

    a = int(wh_iou_t(wh, coder.anchors.double()).argmax())
    t = coder.encode(
        torch.tensor([[cx, cy, bw, bh]], dtype=torch.float64),
        torch.tensor([[i, j]]),
        torch.tensor([a]),
    )[0]
    p[0, i, j, a, 0:2] = torch.logit(t[0:2])
    p[0, i, j, a, 2:4] = t[2:4]
    p[0, i, j, a, 4] = big
    p[0, i, j, a, 5 + int(cls)] = big
    return raw


def test_perfect_prediction_has_near_zero_loss_and_errors_cost():
    coder = BoxCoder(ANCHORS, C)
    loss = RegionLoss(LossConfig(prior_images=0), coder)
    target = torch.tensor([[1.0, 40.0, 30.0, 66.0, 58.0, 0.0]])
    raw = _perfect_raw(coder, target[0])
    total, parts = loss(raw, [target])
    assert total.item() < 1e-4, parts
    # moving the box costs coordinate loss, a wrong class costs class loss
    bad = raw.clone()
    coder.split(bad)[..., 0:2] += 0.5
    assert loss(bad, [target])[1]["coord"] > 1e-3
    t2 = target.clone()
    t2[0, 0] = 2
    assert loss(raw, [t2])[1]["cls"] > 5


def test_empty_image_costs_only_no_object_and_crowd_is_ignored():
    coder = BoxCoder(ANCHORS, C)
    loss = RegionLoss(LossConfig(prior_images=0), coder)
    raw = torch.zeros(2, 5 * (5 + C), 4, 5)
    total, parts = loss(raw, [torch.zeros(0, 6), torch.zeros(0, 6)])
    # every prediction has objectness 0.5: ½ 0.5^2 x (4*5*5) per image
    assert total.item() == pytest.approx(0.5 * 0.25 * 100, rel=1e-6)
    assert parts["coord"] == parts["cls"] == parts["obj"] == 0.0
    crowd = torch.tensor([[0.0, 40.0, 30.0, 66.0, 58.0, 1.0]])
    _, pc = loss(raw[:1], [crowd])
    assert pc["coord"] == pc["obj"] == pc["cls"] == 0.0  # a crowd box has no positive


def test_loss_gradient_matches_finite_differences():
    coder = BoxCoder(ANCHORS, C)
    # object_scale=0: the rescore target IoU(pred, truth) is detached (as in Darknet), so
    # finite differences of that term would see the target move; every other term is exact
    loss = RegionLoss(LossConfig(prior_images=10, object_scale=0.0), coder)
    g = torch.Generator().manual_seed(0)
    raw = torch.randn(1, 5 * (5 + C), 3, 4, generator=g, dtype=torch.float64) * 0.5
    raw.requires_grad_(True)
    target = [torch.tensor([[0.0, 20.0, 20.0, 50.0, 46.0, 0.0], [2.0, 70.0, 10.0, 90.0, 34.0, 0]])]
    total, _ = loss(raw, target)
    (grad,) = torch.autograd.grad(total, raw)
    # directional derivative along a random direction (the ignore mask is piecewise
    # constant and does not change over a step of 1e-6)
    d = torch.randn(raw.shape, generator=g, dtype=torch.float64)
    eps = 1e-6
    with torch.no_grad():
        lp = loss(raw + eps * d, target)[0]
        lm = loss(raw - eps * d, target)[0]
    fd = (lp - lm) / (2 * eps)
    analytic = (grad * d).sum()
    assert math.isfinite(fd.item()) and abs(analytic.item()) > 1e-3
    assert fd.item() == pytest.approx(analytic.item(), rel=1e-6, abs=1e-8)


def test_kmeans_anchors_recover_clusters():
    rng = np.random.default_rng(0)
    centres = np.array([[12, 12], [20, 21], [30, 30], [42, 40], [56, 58]], float)
    wh = np.concatenate([c + rng.normal(0, 0.6, (200, 2)) for c in centres])
    a = kmeans_anchors(wh, 5, np.random.default_rng(1))
    assert np.allclose(a, centres, atol=1.5)
    assert mean_best_iou(wh, a) > 0.93
    few = kmeans_anchors(np.array([[10.0, 10.0], [20.0, 20.0]]), 5, rng)
    assert few.shape == (5, 2) and np.all(np.diff(few.prod(1)) > 0)
    with pytest.raises(ValueError):
        kmeans_anchors(np.zeros((0, 2)), 5, rng)


class _Oracle:
    """A detector that returns the split's true boxes, optionally shifted."""

    def __init__(self, split, shift=0.0):
        self.split = split
        self.shift = shift
        self.class_names = split.class_names
        self._i = 0

    def __call__(self, rgb):
        labels = self.split.labels(self._i)
        self._i += 1
        return [
            Detection(lb.box_xyxy + self.shift, 0.9, lb.class_id, lb.class_name) for lb in labels
        ]


def test_evaluator_scores_oracle_one_and_counts_crowd_as_neither(tmp_path):
    from vlink.data.dataset import DatasetSplit
    from vlink.training.evaluate import evaluate
    from vlink.training.toy_data import write_toy_split

    root = write_toy_split(tmp_path / "val", 15, np.random.default_rng(0), crowd_every=4)
    split = DatasetSplit(root)
    assert any(lb.iscrowd for i in range(len(split)) for lb in split.labels(i))
    assert any(not split.labels(i) for i in range(len(split)))  # an empty image
    r = evaluate(_Oracle(split), split, 0.25)
    assert r.map50 == pytest.approx(1.0) and r.map50_95 == pytest.approx(1.0)
    assert r.precision == 1.0 and r.recall == 1.0
    shifted = evaluate(_Oracle(split, shift=4.0), split, 0.25)
    assert shifted.map50_95 < 0.9 and shifted.map50 > 0.5
    assert "blue_ball" in r.table()


def test_a_split_without_balls_has_an_undefined_map_not_zero(tmp_path):
    """COCOeval's -1 (no ground truth) is reported as NaN (JSON null, "n/a"), while a split
    with balls and no detection scores 0."""
    from vlink.data.dataset import DatasetSplit
    from vlink.training.evaluate import evaluate, score
    from vlink.training.toy_data import write_toy_split

    empty = DatasetSplit(
        write_toy_split(tmp_path / "e", 4, np.random.default_rng(0), empty_every=1)
    )
    assert not any(empty.labels(i) for i in range(len(empty)))
    r = evaluate(_Oracle(empty), empty, 0.25)
    assert math.isnan(r.map50) and math.isnan(r.map50_95) and math.isnan(r.recall)
    assert "  n/a" in r.table().splitlines()[-2]  # the "all" row
    balls = DatasetSplit(write_toy_split(tmp_path / "b", 4, np.random.default_rng(0)))
    none = score([[] for _ in range(len(balls))], balls, 0.25)
    assert none.map50 == 0.0 and none.map50_95 == 0.0


class _RawOracle(RawDetector):
    """A backend whose class scores put every other true ball's class second (0.3, under a
    wrong first at 0.6): its boxes are right, its best class is not always."""

    def __init__(self, split):
        self.split = split
        self.class_names = split.class_names
        self.input_size = (256, 224)
        self.conf_threshold, self.nms_iou, self.max_det = 0.001, 0.45, 100
        self._i = 0

    def raw(self, x):
        labels = self.split.labels(self._i)
        h, w = self.split.images[self._i]["height"], self.split.images[self._i]["width"]
        self._i += 1
        info = letterbox_info(h, w, self.input_size)
        boxes = info.to_input(np.array([lb.box_xyxy for lb in labels]).reshape(-1, 4))
        scores = np.zeros((len(labels), len(self.class_names)), np.float32)
        for j, lb in enumerate(labels):
            if j % 2:
                scores[j, (lb.class_id + 1) % len(self.class_names)] = 0.6
                scores[j, lb.class_id] = 0.3
            else:
                scores[j, lb.class_id] = 0.9
        return None, boxes[None].astype(np.float32), scores[None]


def test_every_class_map_ranks_the_second_class_and_leaves_p_r_to_the_deployed(tmp_path):
    from vlink.data.dataset import DatasetSplit
    from vlink.training.evaluate import evaluate
    from vlink.training.toy_data import write_toy_split

    split = DatasetSplit(write_toy_split(tmp_path / "val", 30, np.random.default_rng(2)))
    every = evaluate(_RawOracle(split), split, 0.25, every_class=True)
    best = evaluate(_RawOracle(split), split, 0.25)
    assert every.every_class and not best.every_class
    assert "every class of each box" in every.table()
    for e, b in zip(every.per_class, best.per_class, strict=True):
        # the swapped balls rank in their class at 0.3, under the wrong-class 0.6 boxes of
        # other images, so every-class AP is higher but short of 1; best-class never finds them
        assert b.ap50 < e.ap50 < 1.0
        assert (e.precision, e.recall) == (b.precision, b.recall)  # deployed: best class
    assert best.recall == pytest.approx(every.recall) and 0.4 < best.recall < 0.8
    with pytest.warns(UserWarning, match="no class scores"):  # a Detector, not a RawDetector
        plain = evaluate(_Oracle(split), split, 0.25, every_class=True)
    assert not plain.every_class and plain.map50 == pytest.approx(1.0)


def test_vlink_val_reports_the_deployed_errors_under_either_ranking(tmp_path, monkeypatch):
    from vlink.data.dataset import DatasetSplit
    from vlink.training import val_job
    from vlink.training.toy_data import write_toy_split

    split = DatasetSplit(write_toy_split(tmp_path / "val", 30, np.random.default_rng(2)))
    outcomes = {}
    for every in (False, True):
        monkeypatch.setattr(val_job, "load_detector", lambda *a: (_RawOracle(split), 0.25, None))
        cfg = val_job.ValConfig(
            model=tmp_path / "m.onnx",
            data=split.root,
            out=tmp_path / f"{every}.json",
            every_class=every,
        )
        outcomes[every] = val_job.run(cfg, progress=False)
    best, every = outcomes[False], outcomes[True]
    assert every.result.every_class and every.result.map50 > best.result.map50
    # the swapped balls are class errors at 0.25 whichever list mAP ranks
    assert best.errors.miss_counts == every.errors.miss_counts
    assert best.errors.fp_counts == every.errors.fp_counts
    assert sum(best.errors.miss_counts["blue_ball"].values()) > 0
    assert (best.result.precision, best.result.recall) == (
        every.result.precision,
        every.result.recall,
    )


def _random_batch(g: torch.Generator, n: int = 6, h: int = 6, w: int = 7):
    """Raw grid (n, A*(5+C), h, w) and per-image targets: some empty, some crowd."""
    raw = torch.randn(n, 5 * (5 + C), h, w, generator=g, dtype=torch.float64)
    targets = []
    for b in range(n):
        m = 0 if b == 2 else int(torch.randint(1, 6, (1,), generator=g))
        xy = torch.rand(m, 2, generator=g) * torch.tensor([w * STRIDE, h * STRIDE])
        wh = 6 + torch.rand(m, 2, generator=g) * 50
        cls = torch.randint(0, C, (m, 1), generator=g).float()
        crowd = (torch.rand(m, 1, generator=g) < 0.2).float()
        targets.append(torch.cat([cls, xy - wh / 2, xy + wh / 2, crowd], 1))
    return raw, targets


@pytest.mark.parametrize("seen", [0, 10**6])  # with and without the prior term
@pytest.mark.parametrize("padded", [True, False])  # one padded IoU, or image by image
def test_batch_loss_is_the_sum_of_the_images_losses(seen, padded, monkeypatch):
    """The loss handles the batch at once; image b must see only its own boxes."""
    from vlink.training import loss as loss_module

    if not padded:
        monkeypatch.setattr(loss_module, "PADDED_IOU_LIMIT", 0)
    loss = RegionLoss(LossConfig(coord_scale=4.0, prior_images=12800), BoxCoder(ANCHORS, C))
    raw, targets = _random_batch(torch.Generator().manual_seed(seen))
    total, parts = loss(raw, targets, seen)
    singles = [loss(raw[b : b + 1], [t], seen) for b, t in enumerate(targets)]
    n = len(targets)
    assert total.item() * n == pytest.approx(sum(s[0].item() for s in singles), rel=1e-9)
    for k in parts:
        assert parts[k] * n == pytest.approx(sum(s[1][k] for s in singles), rel=1e-6, abs=1e-9)


def test_two_boxes_on_one_cell_and_anchor_the_later_one_wins():
    coder = BoxCoder(ANCHORS, C)
    loss = RegionLoss(LossConfig(prior_images=0), coder)
    raw = torch.randn(1, 5 * (5 + C), 4, 5, generator=torch.Generator().manual_seed(4))
    first = torch.tensor([[0.0, 40.0, 30.0, 62.0, 54.0, 0.0]])
    later = torch.tensor([[2.0, 42.0, 31.0, 63.0, 53.0, 0.0]])  # same cell, same anchor
    _, both = loss(raw, [torch.cat([first, later])])
    _, alone = loss(raw, [later])
    _, other = loss(raw, [first])
    for k in ("coord", "obj", "cls"):
        assert both[k] == pytest.approx(alone[k], rel=1e-6)
    assert both["cls"] != pytest.approx(other["cls"], rel=1e-3)


def test_one_anchor_is_the_median_size():
    rng = np.random.default_rng(0)
    wh = np.exp(rng.normal(3.0, 0.6, (401, 2)))  # log-normal: mean well above median
    a = kmeans_anchors(wh, 1, np.random.default_rng(1))
    assert a.shape == (1, 2)
    assert np.allclose(a[0], np.median(wh, axis=0))
    assert not np.allclose(a[0], wh.mean(axis=0), rtol=0.05)
