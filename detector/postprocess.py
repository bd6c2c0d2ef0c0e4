"""Post-processing shared by every detector: threshold, per-class NMS, map back to the image.

Pure numpy (no torch, no torchvision), so the onnxruntime path needs nothing else and the
torch path is scored by exactly the same code. Greedy NMS per class: the highest-scoring
box is kept, boxes of the same class overlapping it by IoU > ``iou_threshold`` are dropped.

Two ways to label a predicted box (P boxes, C class scores each):

- **best class** (the deployed detector, and vlink's mAP by default): each box is a
  candidate of its argmax class only, so a ball is reported once, under one name;
- **every class** (mAP as Darknet's ``detector map`` and Ultralytics' ``val`` rank it):
  each (box, class) pair with a score over the threshold is a candidate. A ball whose best
  class is wrong still ranks in its true class, at its lower score, instead of leaving that
  class's recall curve short (vlink.training.evaluate).
"""

from __future__ import annotations

import numpy as np

from vlink.detector.detection import Detection
from vlink.detector.preprocess import LetterboxInfo, preprocess

CLASS_OFFSET = 1e7


def box_iou_np(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of (M, 4) and (K, 4) xyxy boxes -> (M, K)."""
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(rb - lt, 0, None), axis=-1)
    area_a = np.prod(np.clip(a[:, 2:] - a[:, :2], 0, None), axis=-1)
    area_b = np.prod(np.clip(b[:, 2:] - b[:, :2], 0, None), axis=-1)
    return inter / np.maximum(area_a[:, None] + area_b[None, :] - inter, 1e-12)


def nms_np(
    boxes: np.ndarray, scores: np.ndarray, iou_threshold: float, max_keep: int | None = None
) -> np.ndarray:
    """Indices kept by greedy NMS of (M, 4) boxes, highest score first.

    ``max_keep``: stop once that many are kept. Greedy NMS keeps boxes in score order, so
    this is the first ``max_keep`` of the full result, in O(max_keep M) instead of O(M^2)
    where many low-scoring boxes survive (an untrained network at a threshold of 0.001).
    """
    order = np.argsort(-scores, kind="stable")
    keep = []
    while order.size and (max_keep is None or len(keep) < max_keep):
        i = order[0]
        keep.append(i)
        if order.size == 1:
            break
        iou = box_iou_np(boxes[i : i + 1], boxes[order[1:]])[0]
        order = order[1:][iou <= iou_threshold]
    return np.asarray(keep, dtype=np.int64)


def postprocess(
    boxes: np.ndarray,
    scores: np.ndarray,
    info: LetterboxInfo,
    class_names: list[str],
    conf_threshold: float,
    iou_threshold: float,
    max_det: int,
    every_class: bool = False,
) -> list[Detection]:
    """Decoded predictions of one image -> its detections, best first.

    Args:
        boxes: (P, 4) xyxy network-input pixels; scores: (P, C) per-class scores.
        info: the letterbox of the image, to map boxes back to its pixels.
        every_class: candidates are every (box, class) pair with a score over
            ``conf_threshold`` instead of each box's best class (module docstring).
        max_det: detections kept in all; with ``every_class``, kept per class (COCOeval's
            ``maxDets`` counts per image and class), so no class's candidates are cut for
            another's.
    """
    if every_class:
        sel, cls = np.nonzero(scores >= conf_threshold)
        best = scores[sel, cls]
    else:
        cls = np.argmax(scores, axis=1)
        best = scores[np.arange(len(cls)), cls]
        sel = np.nonzero(best >= conf_threshold)[0]
        best, cls = best[sel], cls[sel]
    if sel.size == 0:
        return []
    b, s, c = boxes[sel].astype(np.float64), best.astype(np.float64), cls
    if every_class:  # NMS class by class, each capped at max_det, then best first
        per_class = [np.nonzero(c == k)[0] for k in np.unique(c)]
        keep = np.concatenate(
            [i[nms_np(b[i], s[i], iou_threshold, max_keep=max_det)] for i in per_class]
        )
        keep = keep[np.argsort(-s[keep], kind="stable")]
    else:  # per-class NMS in one pass: shift each class's boxes far apart (decoded boxes
        # are bounded by exp(MAX_LOG_SCALE) x the anchors, well under the shift)
        offset = c[:, None].astype(np.float64) * CLASS_OFFSET
        keep = nms_np(b + offset, s, iou_threshold, max_keep=max_det)
    img_boxes = info.to_image(b[keep])
    out = []
    for k, box in zip(keep, img_boxes, strict=True):
        if box[2] - box[0] <= 0 or box[3] - box[1] <= 0:
            continue  # entirely on the padding
        out.append(Detection(box, float(s[k]), int(c[k]), class_names[int(c[k])]))
    return out


class RawDetector:
    """The one ``__call__`` of every detector backend: preprocess -> ``raw`` -> postprocess.

    A backend (onnxruntime, torch) provides ``raw(x) -> (raw, boxes, scores)`` on the
    preprocessed (1, 3, H, W) float32 batch, and the attributes ``input_size``,
    ``class_names``, ``conf_threshold``, ``nms_iou`` and ``max_det``.
    """

    input_size: tuple[int, int]
    class_names: list[str]
    conf_threshold: float
    nms_iou: float
    max_det: int

    def raw(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError

    def __call__(self, rgb: np.ndarray) -> list[Detection]:
        """Detections in ``rgb`` (H, W, 3) uint8 RGB; boxes in its edge-coordinate pixels."""
        x, info = preprocess(rgb, self.input_size)
        _, boxes, scores = self.raw(x)
        return postprocess(boxes[0], scores[0], info, *self._post_args())

    def detect_both(self, rgb: np.ndarray) -> tuple[list[Detection], list[Detection]]:
        """(best-class, every-class) detections of ``rgb`` from one forward pass.

        The first is what ``__call__`` returns; the second labels each box with every class
        over the threshold, up to ``max_det`` per class (module docstring).
        """
        x, info = preprocess(rgb, self.input_size)
        _, boxes, scores = self.raw(x)
        args = (info, *self._post_args())
        best = postprocess(boxes[0], scores[0], *args)
        return best, postprocess(boxes[0], scores[0], *args, every_class=True)

    def _post_args(self) -> tuple[list[str], float, float, int]:
        return self.class_names, self.conf_threshold, self.nms_iou, self.max_det
