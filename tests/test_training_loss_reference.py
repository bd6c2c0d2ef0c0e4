"""The region loss against an independent per-prediction loop (module docstring of loss.py).

Kills: x/y swap of the responsible cell (non-square grid, a box with i != j), the
(2 - w h / (W_in H_in)) scale, the ~resp mask of the no-object term, the ignore threshold
(a prediction at IoU 0.55 with a truth), the prior term's ~resp mask and the rescore target.
"""

from __future__ import annotations

import math

import pytest
import torch
from torchvision.ops import box_iou

from vlink.detector.box_coder import BoxCoder
from vlink.training.loss import LossConfig, RegionLoss

ANCHORS = [[12.0, 12.0], [20.0, 30.0], [40.0, 28.0], [36.0, 60.0], [80.0, 70.0]]
C, S, H, W = 3, 32, 4, 6  # non-square grid: in_w = 192, in_h = 128


def _sig(x):
    return 1.0 / (1.0 + math.exp(-x))


def _iou(a, b):  # cxcywh floats
    ax1, ay1, ax2, ay2 = a[0] - a[2] / 2, a[1] - a[3] / 2, a[0] + a[2] / 2, a[1] + a[3] / 2
    bx1, by1, bx2, by2 = b[0] - b[2] / 2, b[1] - b[3] / 2, b[0] + b[2] / 2, b[1] + b[3] / 2
    iw, ih = max(0.0, min(ax2, bx2) - max(ax1, bx1)), max(0.0, min(ay2, by2) - max(ay1, by1))
    inter = iw * ih
    return inter / (a[2] * a[3] + b[2] * b[3] - inter)


def _shape_iou(wh, an):
    inter = min(wh[0], an[0]) * min(wh[1], an[1])
    return inter / (wh[0] * wh[1] + an[0] * an[1] - inter)


def reference(raw, targets, cfg, seen):
    """Per-image loop written straight from the docstring (no collisions in the targets)."""
    n = raw.shape[0]
    p = raw.view(n, len(ANCHORS), 5 + C, H, W).permute(0, 3, 4, 1, 2)  # (n, h, w, A, 5+C)
    parts = dict(coord=0.0, obj=0.0, noobj=0.0, cls=0.0, prior=0.0)
    for b in range(n):
        boxes = [
            ((x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1, int(c), bool(cr))
            for c, x1, y1, x2, y2, cr in targets[b].tolist()
        ]
        resp = {}
        for cx, cy, bw, bh, c, crowd in boxes:
            if crowd:
                continue
            i, j = int(cy // S), int(cx // S)  # row from y, column from x
            a = max(range(len(ANCHORS)), key=lambda k: _shape_iou((bw, bh), ANCHORS[k]))
            resp[(i, j, a)] = (cx, cy, bw, bh, c)
        for i in range(H):
            for j in range(W):
                for a, (aw, ah) in enumerate(ANCHORS):
                    t = p[b, i, j, a].tolist()
                    sx, sy, so = _sig(t[0]), _sig(t[1]), _sig(t[4])
                    pred = ((j + sx) * S, (i + sy) * S, aw * math.exp(t[2]), ah * math.exp(t[3]))
                    best = max([_iou(pred, bx[:4]) for bx in boxes], default=0.0)
                    if (i, j, a) in resp:
                        cx, cy, bw, bh, c = resp[(i, j, a)]
                        scale = 0.5 * cfg.coord_scale * (2 - bw * bh / (W * S * H * S))
                        err = (
                            (sx - (cx / S - j)) ** 2
                            + (sy - (cy / S - i)) ** 2
                            + (t[2] - math.log(bw / aw)) ** 2
                            + (t[3] - math.log(bh / ah)) ** 2
                        )
                        parts["coord"] += scale * err
                        rescore = _iou(pred, (cx, cy, bw, bh))
                        parts["obj"] += 0.5 * cfg.object_scale * (so - rescore) ** 2
                        logits = t[5:]
                        lse = math.log(sum(math.exp(v) for v in logits))
                        parts["cls"] += cfg.class_scale * (lse - logits[c])
                    else:
                        if best <= cfg.ignore_thresh:
                            parts["noobj"] += 0.5 * cfg.noobject_scale * so**2
                        if seen < cfg.prior_images:
                            dev = (sx - 0.5) ** 2 + (sy - 0.5) ** 2 + t[2] ** 2 + t[3] ** 2
                            parts["prior"] += 0.5 * cfg.prior_scale * dev
    return {k: v / n for k, v in parts.items()}


def _batch():
    g = torch.Generator().manual_seed(7)
    raw = torch.randn(2, len(ANCHORS) * (5 + C), H, W, generator=g, dtype=torch.float64) * 0.7
    # image 0: a box in row 1, column 4 (i != j), one crowd box; image 1: a box in row 3, col 1
    t0 = torch.tensor([[1.0, 131.0, 22.0, 171.0, 50.0, 0.0], [0.0, 10.0, 70.0, 40.0, 100.0, 1.0]])
    t1 = torch.tensor([[2.0, 30.0, 80.0, 66.0, 122.0, 0.0]])
    p = raw.view(2, len(ANCHORS), 5 + C, H, W)
    # a non-responsible prediction (same cell as image 0's box, another anchor) decoding to
    # the truth shrunk to IoU 0.55: inside (0.5, 0.6], so it is a no-object at 0.6
    cx, cy, bw, bh = 151.0, 36.0, 40.0, 28.0
    i, j, a = 1, 4, 0
    s = math.sqrt(0.55)
    p[0, a, 0, i, j] = math.log((cx / S - j) / (1 - (cx / S - j)))
    p[0, a, 1, i, j] = math.log((cy / S - i) / (1 - (cy / S - i)))
    p[0, a, 2, i, j] = math.log(bw * s / ANCHORS[a][0])
    p[0, a, 3, i, j] = math.log(bh * s / ANCHORS[a][1])
    p[0, a, 4, i, j] = 2.0
    return raw, [t0, t1]


@pytest.mark.parametrize("seen", [0, 10**6])
def test_region_loss_matches_the_per_prediction_reference(seen):
    cfg = LossConfig(coord_scale=1.5, object_scale=5.0, prior_images=12800)
    loss = RegionLoss(cfg, BoxCoder(ANCHORS, C, S))
    raw, targets = _batch()
    total, parts = loss(raw, targets, seen)
    ref = reference(raw, targets, cfg, seen)
    for k in ref:
        assert parts[k] == pytest.approx(ref[k], rel=1e-6, abs=1e-10), k  # targets are float32
    assert total.item() == pytest.approx(sum(ref.values()), rel=1e-6)


def test_the_reference_exercises_the_edge_cases():
    """The batch has a responsible prediction with IoU <= 0.6 (where ~resp matters) and a
    prediction whose best IoU lies in (0.5, 0.6] (where the threshold matters)."""
    coder = BoxCoder(ANCHORS, C, S)
    raw, targets = _batch()
    pred = coder.decode_cxcywh(coder.split(raw))
    xyxy = lambda q: torch.cat([q[:, :2] - q[:, 2:] / 2, q[:, :2] + q[:, 2:] / 2], 1)  # noqa: E731
    iou_shrunk = box_iou(xyxy(pred[0, 1, 4, 0][None]), targets[0][:1, 1:5])[0, 0].item()
    assert 0.5 < iou_shrunk <= 0.6
    # image 1's responsible prediction (row 3, column 1, its best-shape anchor) is poor
    resp = pred[1, 3, 1]
    ious = box_iou(xyxy(resp), targets[1][:, 1:5])[:, 0]
    assert ious.max().item() < 0.6
