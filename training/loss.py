"""The YOLOv2 region loss as Darknet's ``region_layer.c`` computes it.

Per image, with predictions p = (t_x, t_y, t_w, t_h, t_o, class logits) for every cell
(i, j) and anchor a (:class:`~vlink.detector.box_coder.BoxCoder` for the decode):

- no-object:  ½ noobject_scale * sigmoid(t_o)^2 for predictions whose best IoU with any true
  box (crowd boxes included) is <= ignore_thresh (0.6) and that are not responsible;
- prior matching (first ``prior_images`` images seen): ½ prior_scale * [(s(t_x) - .5)^2
  + (s(t_y) - .5)^2 + t_w^2 + t_h^2] for the non-responsible predictions;
- each non-crowd true box is assigned to the cell holding its centre and the anchor of
  best shape IoU; that prediction gets
    coord:  ½ coord_scale (2 - w h) [(s(t_x) - t_x*)^2 + (s(t_y) - t_y*)^2
            + (t_w - t_w*)^2 + (t_h - t_h*)^2]   (w, h relative to the input size)
    object: ½ object_scale (sigmoid(t_o) - IoU(pred, truth))^2   (rescore)
    class:  class_scale * cross-entropy(softmax)  (Darknet's delta = onehot - softmax).

The ½ makes each term's gradient Darknet's delta: ``scale (target - s) s'`` for a squared
term (``delta_region_box`` and the objectness deltas, times the logistic's derivative in
the backward pass), ``class_scale (onehot - softmax)`` for the classes, so a scale here
weighs what it weighs in a Darknet cfg (tests/test_training_loss_darknet.py compares the
gradients with a port of ``forward_region_layer``). The shipped config's squared-term
scales are set for this ½ (configs/train/yolov2_tiny.yaml; docs/decisions.md, "The
region loss's ½").

The total is summed over predictions and divided by the batch size N (Darknet divides the
update by the batch). The batch is handled at once: the true boxes are packed with their
image's index, the flat key ``image * (h w A) + (i w + j) A + a`` picks the responsible
predictions, and the no-object IoU is one (N, h w A, M) tensor over the boxes padded to the
largest count M (docs/decisions.md, "One batched region loss").
"""

from __future__ import annotations

import torch
from torchvision.ops import box_convert, box_iou

from vlink.detector.box_coder import BoxCoder
from vlink.training.loss_config import LossConfig


def wh_iou_t(wh: torch.Tensor, anchors: torch.Tensor) -> torch.Tensor:
    """Shape IoU (M, 2) x (A, 2) -> (M, A)."""
    inter = torch.minimum(wh[:, None, 0], anchors[None, :, 0]) * torch.minimum(
        wh[:, None, 1], anchors[None, :, 1]
    )
    return inter / (wh.prod(-1)[:, None] + anchors.prod(-1)[None] - inter)


def pack_targets(targets: list[torch.Tensor], device: torch.device) -> torch.Tensor:
    """Per-image (M_b, 6) targets -> one (K, 7) tensor ``[image, class, x1, y1, x2, y2, crowd]``."""
    rows = [
        torch.cat([torch.full((len(t), 1), float(b)), t.reshape(-1, 6).float().cpu()], dim=1)
        for b, t in enumerate(targets)
    ]
    return torch.cat(rows).to(device) if rows else torch.zeros(0, 7, device=device)


#: above this many (prediction, padded box) pairs, :func:`best_iou` goes image by image
PADDED_IOU_LIMIT = 1 << 22


def best_iou(pred_xyxy: torch.Tensor, t: torch.Tensor, n: int) -> torch.Tensor:
    """(N, P) best IoU of each prediction with the true boxes of its own image; 0 where none.

    ``pred_xyxy`` (N, P, 4); ``t`` packed targets (K, 7) (:func:`pack_targets`). The images'
    boxes are padded to the largest count M, so this is one (N, P, M) IoU; where one crowded
    image would make that large (N P M over :data:`PADDED_IOU_LIMIT`), one IoU per image.
    """
    if len(t) == 0:
        return pred_xyxy.new_zeros(pred_xyxy.shape[:2])
    img = t[:, 0].long()
    counts = torch.bincount(img, minlength=n)
    if n * pred_xyxy.shape[1] * int(counts.max()) > PADDED_IOU_LIMIT:
        out = pred_xyxy.new_zeros(pred_xyxy.shape[:2])
        for b in torch.nonzero(counts).flatten().tolist():
            boxes = t[img == b, 2:6].to(pred_xyxy.dtype)
            out[b] = box_iou(pred_xyxy[b], boxes).amax(dim=1)
        return out
    slot = torch.arange(len(t), device=t.device) - (torch.cumsum(counts, 0) - counts)[img]
    boxes = pred_xyxy.new_zeros(n, int(counts.max()), 4)
    valid = torch.zeros(n, boxes.shape[1], dtype=torch.bool, device=t.device)
    boxes[img, slot] = t[:, 2:6].to(boxes.dtype)
    valid[img, slot] = True
    iou = box_iou(pred_xyxy, boxes)  # (N, P, M), torchvision's IoU is batched
    return iou.masked_fill(~valid[:, None, :], 0.0).amax(dim=2)


class RegionLoss:
    """``loss(raw, targets, seen_images) -> (total, parts)``.

    ``targets``: per image a (M, 6) tensor ``[class, x1, y1, x2, y2, crowd]`` with boxes in
    network-input pixels (M may be 0).
    """

    def __init__(self, cfg: LossConfig, coder: BoxCoder) -> None:
        self.cfg = cfg
        self.coder = coder

    def __call__(
        self, raw: torch.Tensor, targets: list[torch.Tensor], seen_images: int = 0
    ) -> tuple[torch.Tensor, dict[str, float]]:
        cfg = self.cfg
        # (N, h, w, A, 5+C), made contiguous once: on the strided view of the raw grid every
        # elementwise op below runs several times slower
        p = self.coder.split(raw).contiguous()
        if p.dtype in (torch.float16, torch.bfloat16):
            p = p.float()
        n, h, w, A = p.shape[:4]
        P = h * w * A  # predictions per image, flat index (i * w + j) * A + a
        stride = self.coder.stride
        in_w, in_h = w * stride, h * stride
        anchors = self.coder.anchors.to(p.device)
        pred = self.coder.decode_cxcywh(p)  # (N, h, w, A, 4) cxcywh pixels
        sxy = torch.sigmoid(p[..., 0:2]).reshape(n * P, 2)
        obj = torch.sigmoid(p[..., 4]).reshape(n * P)
        t = pack_targets(targets, p.device)  # (K, 7) [image, class, x1, y1, x2, y2, crowd]

        # no-object: best IoU of each prediction with its image's true boxes (crowd too)
        best = best_iou(box_convert(pred.detach().reshape(n, P, 4), "cxcywh", "xyxy"), t, n)
        noobj = (best <= cfg.ignore_thresh).reshape(n * P)

        # responsible predictions: the centre's cell and the anchor of best shape IoU
        t = t[t[:, 6] < 0.5]  # crowd boxes only silence the no-object loss
        img = t[:, 0].long()
        cxcywh = box_convert(t[:, 2:6], "xyxy", "cxcywh")
        j = (cxcywh[:, 0] / stride).floor().clamp(0, w - 1).long()
        i = (cxcywh[:, 1] / stride).floor().clamp(0, h - 1).long()
        a = wh_iou_t(cxcywh[:, 2:4], anchors).argmax(dim=1)
        key = img * P + (i * w + j) * A + a
        # two boxes on one (image, cell, anchor): the later one wins, as in Darknet
        order = torch.arange(len(key), device=p.device)
        winner = torch.full((n * P,), -1, dtype=torch.long, device=p.device)
        winner.scatter_reduce_(0, key, order, reduce="amax")
        last = winner[key] == order
        i, j, a, key, cxcywh = i[last], j[last], a[last], key[last], cxcywh[last]
        cls = t[last, 1].long()
        resp = torch.zeros(n * P, dtype=torch.bool, device=p.device)
        resp[key] = True

        tgt = self.coder.encode(cxcywh, torch.stack([i, j], -1), a)
        scale = 0.5 * cfg.coord_scale * (2 - cxcywh[:, 2] * cxcywh[:, 3] / (in_w * in_h))
        pa = p.reshape(n * P, -1)[key]  # (M, 5+C)
        err = (sxy[key] - tgt[:, 0:2]).pow(2).sum(-1) + (pa[:, 2:4] - tgt[:, 2:4]).pow(2).sum(-1)
        coord = (scale * err).sum()
        # IoU of each responsible prediction with its own box: a batch of 1 x 1 IoUs
        pb = box_convert(pred.detach().reshape(n * P, 4)[key], "cxcywh", "xyxy")
        rescore = box_iou(pb[:, None], box_convert(cxcywh, "cxcywh", "xyxy")[:, None])[:, 0, 0]
        objl = (0.5 * cfg.object_scale) * (obj[key] - rescore).pow(2).sum()
        clsl = cfg.class_scale * torch.nn.functional.cross_entropy(pa[:, 5:], cls, reduction="sum")
        # masked by where(), not by indexing: boolean indexing costs a nonzero() and a scatter
        zero = p.new_zeros(())
        noobjl = (0.5 * cfg.noobject_scale) * torch.where(noobj & ~resp, obj.pow(2), zero).sum()
        prior = p.new_zeros(())
        if seen_images < cfg.prior_images and cfg.prior_scale > 0:
            twh = p[..., 2:4].reshape(n * P, 2)
            dev = (sxy - 0.5).pow(2).sum(-1) + twh.pow(2).sum(-1)
            prior = (0.5 * cfg.prior_scale) * torch.where(resp, zero, dev).sum()
        total = (coord + objl + noobjl + clsl + prior) / n
        parts = {
            "coord": float(coord.detach()) / n,
            "obj": float(objl.detach()) / n,
            "noobj": float(noobjl.detach()) / n,
            "cls": float(clsl.detach()) / n,
            "prior": float(prior.detach()) / n,
        }
        return total, parts
