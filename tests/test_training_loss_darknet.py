"""The region loss's gradient is Darknet's: a port of ``forward_region_layer`` (region_layer.c:
bias_match, rescore, thresh 0.6, the prior term of the first 12800 images) and of the
backward pass's logistic derivative, against autograd of :class:`RegionLoss`.

Darknet's delta of a squared term is ``scale (target - s)`` (times ``s (1 - s)`` for the
logistic outputs x, y and objectness), the gradient of ``½ scale (target - s)²``; its class
delta is ``class_scale (onehot - softmax)``. A loss without the ½ weighed every squared term
twice against the classes, which this test catches (a ratio of 2 on x, y, w, h and
objectness, 1 on the classes).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from vlink.detector.box_coder import BoxCoder
from vlink.training.loss import LossConfig, RegionLoss

ANCHORS = [[12.0, 12.0], [20.0, 30.0], [40.0, 28.0], [36.0, 60.0], [80.0, 70.0]]
C, S, H, W = 3, 32, 4, 6  # a non-square grid: rows and columns cannot be swapped unseen


def _sig(x):
    return 1.0 / (1.0 + np.exp(-x))


def _iou(a, b) -> float:
    """IoU of two centre boxes (x, y, w, h), as Darknet's box_iou."""

    def overlap(x1, w1, x2, w2):
        return min(x1 + w1 / 2, x2 + w2 / 2) - max(x1 - w1 / 2, x2 - w2 / 2)

    w, h = overlap(a[0], a[2], b[0], b[2]), overlap(a[1], a[3], b[1], b[3])
    if w < 0 or h < 0:
        return 0.0
    return w * h / (a[2] * a[3] + b[2] * b[3] - w * h)


def darknet_gradient(raw: np.ndarray, truths, biases, cfg: LossConfig, seen: int) -> np.ndarray:
    """d(cost)/d(raw) as Darknet applies it, per image (raw (N, A (5 + C), H, W); truths per
    image: (x, y, w, h, class) relative to the image; biases: anchors in cells)."""
    n, _, hh, ww = raw.shape
    a_n, k = len(biases), 5 + C
    x = raw.reshape(n, a_n, k, hh, ww)
    out = x.copy()
    out[:, :, 0:2], out[:, :, 4] = _sig(x[:, :, 0:2]), _sig(x[:, :, 4])
    e = np.exp(x[:, :, 5:] - x[:, :, 5:].max(2, keepdims=True))
    out[:, :, 5:] = e / e.sum(2, keepdims=True)
    d = np.zeros_like(out)

    def pred_box(b, a, j, i):
        o = out[b, a]
        bw, bh = biases[a]
        return (
            (i + o[0, j, i]) / ww,
            (j + o[1, j, i]) / hh,
            math.exp(o[2, j, i]) * bw / ww,
            math.exp(o[3, j, i]) * bh / hh,
        )

    def delta_box(truth, b, a, j, i, scale):  # delta_region_box
        o = out[b, a]
        tx, ty = truth[0] * ww - i, truth[1] * hh - j
        tw, th = math.log(truth[2] * ww / biases[a][0]), math.log(truth[3] * hh / biases[a][1])
        for c, t in enumerate((tx, ty, tw, th)):
            d[b, a, c, j, i] = scale * (t - o[c, j, i])
        return _iou(pred_box(b, a, j, i), truth)

    for b in range(n):
        for j in range(hh):
            for i in range(ww):
                for a in range(a_n):
                    best = max((_iou(pred_box(b, a, j, i), t[:4]) for t in truths[b]), default=0.0)
                    ignored = best > cfg.ignore_thresh  # no no-object delta
                    d[b, a, 4, j, i] = 0.0 if ignored else -cfg.noobject_scale * out[b, a, 4, j, i]
                    if seen < cfg.prior_images:
                        bw, bh = biases[a]
                        prior = ((i + 0.5) / ww, (j + 0.5) / hh, bw / ww, bh / hh)
                        delta_box(prior, b, a, j, i, cfg.prior_scale)
        for t in truths[b]:
            i, j = int(t[0] * ww), int(t[1] * hh)
            shape = [_iou((0, 0, bw / ww, bh / hh), (0, 0, t[2], t[3])) for bw, bh in biases]
            a = int(np.argmax(shape))  # bias_match
            iou = delta_box(t, b, a, j, i, cfg.coord_scale * (2 - t[2] * t[3]))
            d[b, a, 4, j, i] = cfg.object_scale * (iou - out[b, a, 4, j, i])  # rescore
            onehot = np.eye(C)[int(t[4])]
            d[b, a, 5:, j, i] = cfg.class_scale * (onehot - out[b, a, 5:, j, i])
    d[:, :, 0:2] *= out[:, :, 0:2] * (1 - out[:, :, 0:2])  # backward: logistic gradients
    d[:, :, 4] *= out[:, :, 4] * (1 - out[:, :, 4])
    return -d.reshape(raw.shape)  # Darknet's delta is minus the cost's gradient


@pytest.mark.parametrize("seen", [0, 10**6])  # with and without the prior term
def test_the_loss_gradient_is_darknet_s_delta(seen) -> None:
    g = torch.Generator().manual_seed(0)
    raw = torch.randn(2, len(ANCHORS) * (5 + C), H, W, generator=g, dtype=torch.float64) * 0.7
    targets = [  # [class, x1, y1, x2, y2, crowd], input pixels
        torch.tensor([[1.0, 131.0, 22.0, 171.0, 50.0, 0.0], [0.0, 10.0, 70.0, 40.0, 100.0, 0.0]]),
        torch.tensor([[2.0, 30.0, 80.0, 66.0, 122.0, 0.0]]),
    ]
    cfg = LossConfig()  # Darknet's yolov2-tiny scales
    r = raw.clone().requires_grad_(True)
    total, _ = RegionLoss(cfg, BoxCoder(ANCHORS, C, S))(r, targets, seen)
    total.backward()
    ours = r.grad.numpy() * len(targets)  # vlink averages over the batch; Darknet sums
    in_w, in_h = W * S, H * S
    truths = [
        [((x1 + x2) / 2 / in_w, (y1 + y2) / 2 / in_h, (x2 - x1) / in_w, (y2 - y1) / in_h, c)
         for c, x1, y1, x2, y2, _ in t.tolist()]
        for t in targets
    ]  # fmt: skip
    theirs = darknet_gradient(raw.numpy(), truths, [[w / S, h / S] for w, h in ANCHORS], cfg, seen)
    assert np.abs(theirs).max() > 0.1  # the case has gradients to compare
    np.testing.assert_allclose(ours, theirs, atol=1e-6)  # float32 targets inside the loss
