"""vlink.training: YOLOv2 region loss, augmentation, training loop, COCO evaluation.

Imports vlink.detector (the model and the checkpoint format), never the other way round.
"""

from vlink.training.anchors import kmeans_anchors
from vlink.training.config import TrainConfig
from vlink.training.evaluate import EvalResult, evaluate
from vlink.training.loop import TrainResult, train
from vlink.training.loss import LossConfig, RegionLoss

__all__ = [
    "EvalResult",
    "LossConfig",
    "RegionLoss",
    "TrainConfig",
    "TrainResult",
    "evaluate",
    "kmeans_anchors",
    "train",
]
