"""Typed config of ``vlink train`` (every key documented in configs/train/yolov2_tiny.yaml)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator, model_validator

from vlink.config import Config
from vlink.detector.model_config import ModelConfig, PostConfig
from vlink.errors import ConfigError
from vlink.limits import MAX_THREADS
from vlink.training.augment_config import AugmentConfig
from vlink.training.loss_config import LossConfig


class OptimConfig(Config):
    """Optimiser and learning-rate schedule (linear warm-up, then cosine decay)."""

    name: Literal["sgd", "adamw"] = "adamw"
    lr: float = Field(2e-3, gt=0)
    momentum: float = Field(0.9, ge=0, lt=1)  #: SGD momentum / AdamW beta1
    weight_decay: float = Field(5e-4, ge=0)  #: on conv weights only (not BN, not biases)
    warmup_epochs: float = Field(1.0, ge=0)
    final_lr_fraction: float = Field(0.05, gt=0, le=1)  #: cosine ends at lr * this
    grad_clip: float = Field(10.0, gt=0)  #: max grad norm


class TrainConfig(Config):
    """Everything that decides a training run.

    The defaults here are Darknet's (tiny YOLOv2 at width 0.25 and output stride 32, 416x352,
    30 epochs of batch 16, the affine augmentation on, no compile), not those of the shipped
    default config: a CONFIG file is read over these, so a config of one's own that names
    only a few keys gets these for the others. Start one from a copy of
    ``configs/train/yolov2_tiny.yaml`` (every key given), or override that file's keys on
    the command line.
    """

    data: Path | None = None  #: dataset root (holds train/ and val/)
    #: more training splits (folders holding annotations.json, e.g. another seed's DIR/train),
    #: joined after data/train; none may share a scene with another or with data's val/test
    extra_train: tuple[Path, ...] = ()
    out: Path = Path("runs/train")  #: output folder (checkpoints, log, curves)
    seed: int = Field(0, ge=0, lt=2**63)  #: below 2**63, so every torch generator takes it
    epochs: int = Field(30, ge=1)
    #: wall-clock limit [min]: train as many of ``epochs`` as fit (training/budget.py); None: off
    time_limit: float | None = Field(None, gt=0)
    batch_size: int = Field(16, ge=1)  #: global batch (split over torchrun processes)
    multiscale: int = Field(0, ge=0, le=4)  #: +-steps of 32 px around input_size per batch
    ema_decay: float = Field(0.999, ge=0, lt=1)  #: 0 switches the EMA off
    device: Literal["auto", "cpu", "cuda"] = "auto"
    amp: bool = True  #: mixed precision: float16 on CUDA, bfloat16 on a CPU with AMX/AVX512-BF16
    #: torch.compile the network's forward and backward (eager where it cannot compile); off
    #: unless a config asks, as configs/train/yolov2_tiny.yaml does
    compile: bool = False
    #: train in channels-last (NHWC) memory, the same network summed in another order; off
    #: unless a config asks: the tiny model's eager step is 1.19x faster on an AVX2 CPU (its
    #: compiled step the same), Darknet-19's 0.93x (benchmarks/bench_train_step.py)
    channels_last: bool = False
    threads: int | None = Field(None, ge=1, le=MAX_THREADS)  #: torch CPU threads (None: default)
    workers: int = Field(0, ge=0)  #: DataLoader worker processes
    cache_images: bool = True  #: keep decoded training images in memory
    limit_train: int | None = Field(None, ge=1)  #: use only the first N training images
    limit_val: int | None = Field(None, ge=1)  #: validate on the first N images only
    val_every: int = Field(1, ge=1)  #: validate every N epochs (and after the last)
    eval_conf: float = Field(0.001, gt=0, lt=1)  #: threshold of the mAP detections
    #: validation mAP ranks every class of each box (Darknet's map), not only its best class
    eval_every_class: bool = False
    anchor_seed: int = Field(0, ge=0)  #: seed of the anchor k-means
    model: ModelConfig = ModelConfig()
    post: PostConfig = PostConfig()
    augment: AugmentConfig = AugmentConfig()
    optim: OptimConfig = OptimConfig()
    loss: LossConfig = LossConfig()

    def val_images(self, n_split: int) -> int:
        """How many of a validation split's ``n_split`` images a validation scores."""
        return n_split if self.limit_val is None else min(self.limit_val, n_split)

    @field_validator("extra_train", mode="before")
    @classmethod
    def _one_path_is_a_list(cls, v):
        return (v,) if isinstance(v, str | Path) else v

    @model_validator(mode="after")
    def _operating_point_is_scored(self) -> TrainConfig:
        if self.post.conf_threshold < self.eval_conf:
            raise ConfigError(
                f"post.conf_threshold={self.post.conf_threshold:g} is below "
                f"eval_conf={self.eval_conf:g}, the lowest score validation collects, so P "
                "and R there cannot be counted"
            )
        return self

    @model_validator(mode="after")
    def _multiscale_fits(self) -> TrainConfig:
        if min(self.model.input_size) - 32 * self.multiscale < 64:
            raise ConfigError(f"multiscale={self.multiscale} shrinks the input below 64 px")
        return self
