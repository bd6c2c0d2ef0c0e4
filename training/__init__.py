"""vlink.training: YOLOv2 region loss, augmentation, training loop, COCO evaluation.

Imports vlink.detector (the model and the checkpoint format), never the other way round.
The public names are imported on first use (:mod:`vlink.lazy`), so ``vlink val`` and
``vlink train`` validate their configs before torch is imported.
"""

from __future__ import annotations

from vlink.lazy import lazy_exports

_EXPORTS = {
    "EvalResult": "vlink.training.evaluate",
    "LossConfig": "vlink.training.loss_config",
    "RegionLoss": "vlink.training.loss",
    "TrainConfig": "vlink.training.config",
    "TrainResult": "vlink.training.loop",
    "evaluate": "vlink.training.evaluate",
    "kmeans_anchors": "vlink.training.anchors",
    "train": "vlink.training.loop",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
