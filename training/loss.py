"""The YOLOv2 region loss as Darknet's ``region_layer.c`` computes it.

Per image, with predictions p = (t_x, t_y, t_w, t_h, t_o, class logits) for every cell
(i, j) and anchor a (:class:`~vlink.detector.box_coder.BoxCoder` for the decode):

- no-object:  noobject_scale * sigmoid(t_o)^2 for predictions whose best IoU with any true
  box (crowd boxes included) is <= ignore_thresh (0.6) and that are not responsible;
- prior matching (first ``prior_images`` images seen): prior_scale * [(s(t_x) - .5)^2
  + (s(t_y) - .5)^2 + t_w^2 + t_h^2] for the non-responsible predictions;
- each non-crowd true box is assigned to the cell holding its centre and the anchor of
  best shape IoU; that prediction gets
    coord:  coord_scale (2 - w h) [(s(t_x) - t_x*)^2 + (s(t_y) - t_y*)^2
            + (t_w - t_w*)^2 + (t_h - t_h*)^2]   (w, h relative to the input size)
    object: object_scale (sigmoid(t_o) - IoU(pred, truth))^2   (rescore)
    class:  class_scale * cross-entropy(softmax)  (Darknet's delta = onehot - softmax).

The total is summed over predictions and divided by the batch size N (Darknet divides the
update by the batch).
"""

from __future__ import annotations

import torch
from pydantic import Field
from torchvision.ops import box_convert, box_iou

from vlink.config import Config
from vlink.detector.box_coder import BoxCoder


class LossConfig(Config):
    """Scales of the region loss (Darknet's names and yolov2-tiny defaults)."""

    coord_scale: float = Field(1.0, ge=0)
    object_scale: float = Field(5.0, ge=0)
    noobject_scale: float = Field(1.0, ge=0)
    class_scale: float = Field(1.0, ge=0)
    ignore_thresh: float = Field(0.6, ge=0, le=1)
    prior_scale: float = Field(0.01, ge=0)
    prior_images: int = Field(12800, ge=0)


def wh_iou_t(wh: torch.Tensor, anchors: torch.Tensor) -> torch.Tensor:
    """Shape IoU (M, 2) x (A, 2) -> (M, A)."""
    inter = torch.minimum(wh[:, None, 0], anchors[None, :, 0]) * torch.minimum(
        wh[:, None, 1], anchors[None, :, 1]
    )
    return inter / (wh.prod(-1)[:, None] + anchors.prod(-1)[None] - inter)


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
        p = self.coder.split(raw)  # (N, h, w, A, 5+C)
        if p.dtype in (torch.float16, torch.bfloat16):
            p = p.float()
        n, h, w, A = p.shape[:4]
        stride = self.coder.stride
        in_w, in_h = w * stride, h * stride
        anchors = self.coder.anchors.to(p.device)
        pred = self.coder.decode_cxcywh(p)  # (N, h, w, A, 4) cxcywh pixels
        pred_xyxy = box_convert(pred.detach().reshape(n, -1, 4), "cxcywh", "xyxy")
        sxy = torch.sigmoid(p[..., 0:2])
        obj = torch.sigmoid(p[..., 4])

        resp = torch.zeros(n, h, w, A, dtype=torch.bool, device=p.device)
        noobj = torch.ones(n, h * w * A, dtype=torch.bool, device=p.device)
        coord = p.new_zeros(())
        objl = p.new_zeros(())
        clsl = p.new_zeros(())
        for b, t in enumerate(targets):
            if t.numel() == 0:
                continue
            t = t.to(p.device).float()
            iou = box_iou(pred_xyxy[b], t[:, 1:5])  # (h*w*A, M)
            noobj[b] = iou.max(dim=1).values <= cfg.ignore_thresh
            t = t[t[:, 5] < 0.5]  # crowd boxes only silence the no-object loss
            if len(t) == 0:
                continue
            cxcywh = box_convert(t[:, 1:5], "xyxy", "cxcywh")
            j = (cxcywh[:, 0] / stride).floor().clamp(0, w - 1).long()
            i = (cxcywh[:, 1] / stride).floor().clamp(0, h - 1).long()
            a = wh_iou_t(cxcywh[:, 2:4], anchors).argmax(dim=1)
            # two boxes on one (cell, anchor): the later one wins, as in Darknet
            key = (i * w + j) * A + a
            last = torch.zeros_like(key, dtype=torch.bool)
            _, inv = torch.unique(key, return_inverse=True)
            for u in inv.unique():
                last[(inv == u).nonzero()[-1]] = True
            i, j, a, cxcywh, cls = i[last], j[last], a[last], cxcywh[last], t[last, 0].long()
            resp[b, i, j, a] = True
            tgt = self.coder.encode(cxcywh, torch.stack([i, j], -1), a)
            scale = cfg.coord_scale * (2 - cxcywh[:, 2] * cxcywh[:, 3] / (in_w * in_h))
            pa = p[b, i, j, a]  # (M, 5+C)
            err = (sxy[b, i, j, a] - tgt[:, 0:2]).pow(2).sum(-1) + (pa[:, 2:4] - tgt[:, 2:4]).pow(
                2
            ).sum(-1)
            coord = coord + (scale * err).sum()
            pb = box_convert(pred[b, i, j, a].detach(), "cxcywh", "xyxy")
            tb = box_convert(cxcywh, "cxcywh", "xyxy")
            rescore = box_iou(pb, tb).diagonal()
            objl = objl + cfg.object_scale * (obj[b, i, j, a] - rescore).pow(2).sum()
            clsl = clsl + cfg.class_scale * torch.nn.functional.cross_entropy(
                pa[:, 5:], cls, reduction="sum"
            )
        resp_flat = resp.reshape(n, -1)
        neg = noobj & ~resp_flat
        noobjl = cfg.noobject_scale * (obj.reshape(n, -1)[neg]).pow(2).sum()
        prior = p.new_zeros(())
        if seen_images < cfg.prior_images and cfg.prior_scale > 0:
            m = ~resp
            prior = cfg.prior_scale * ((sxy[m] - 0.5).pow(2).sum() + p[..., 2:4][m].pow(2).sum())
        total = (coord + objl + noobjl + clsl + prior) / n
        parts = {
            "coord": float(coord.detach()) / n,
            "obj": float(objl.detach()) / n,
            "noobj": float(noobjl.detach()) / n,
            "cls": float(clsl.detach()) / n,
            "prior": float(prior.detach()) / n,
        }
        return total, parts
