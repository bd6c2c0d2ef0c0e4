"""``vlink val``: COCO mAP of a checkpoint (.pt) or an ONNX model on a dataset split.

Both kinds are scored through the same Detector interface and the same evaluator, so a
checkpoint and its export can be compared number for number. Beside the metrics it
reports the errors behind them by kind (``vlink.training.failures``), with a PNG of the
worst: ``<report>-errors.png``.

Examples:
    vlink val --model models/yolov2_balls.onnx --data data/balls/test
    vlink val --model runs/tiny/best.pt --data data/balls/val --out runs/tiny/val.json
    vlink val --model runs/tiny/best.pt --data data/balls/val errors=32   # a longer list
    vlink val --model models/yolov2_balls.onnx --data data/balls/test every_class=true
    vlink val --model models/yolov2_balls.onnx --data data/balls/test bootstrap=1000

mAP ranks each predicted box under its best class, the one label the deployed detector
reports; ``every_class=true`` ranks every class of each box, as Darknet's ``detector map``
does. Precision, recall and the error report count the deployed detections either way.
``bootstrap=B`` adds 95 % intervals of each AP over B resamples of the images: how far the
split's AP could move with other frames of the same kind.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from pydantic import Field, field_validator

from vlink.assets import given_or_shipped
from vlink.config import Config
from vlink.errors import ConfigError
from vlink.jobs import job_parser, path_flags, print_summary, resolve_config
from vlink.limits import MAX_THREADS

if TYPE_CHECKING:
    from vlink.training.evaluate import EvalResult
    from vlink.training.failures import ErrorReport


MIN_RESAMPLES = 100  #: fewer bootstrap resamples than this give bands too rough to read


class ValConfig(Config):
    """Config of ``vlink val``."""

    model: Path | None = None  #: checkpoint (.pt) or exported model (.onnx)
    data: Path | None = None  #: a dataset split folder (holding annotations.json)
    out: Path | None = None  #: JSON report (default: :func:`default_report`)
    eval_conf: float = Field(0.001, gt=0, lt=1)  #: threshold of the mAP detections
    conf_threshold: float | None = Field(None, ge=0, le=1)  #: operating point (default: model's)
    limit: int | None = Field(None, ge=1)  #: score the first N images only
    threads: int | None = Field(None, ge=1, le=MAX_THREADS)  #: CPU threads of the runtime
    errors: int = Field(16, ge=0)  #: list the N worst false positives and misses (0: none)
    #: mAP ranks every class of each box (Darknet's map), not only its best (deployed) class
    every_class: bool = False
    #: resamples of the images for 95 % bootstrap intervals of AP (0: none; else >= 100,
    #: 1000 is usual)
    bootstrap: int = Field(0, ge=0)
    bootstrap_seed: int = Field(0, ge=0)  #: seed of the resampling (same seed, same intervals)

    @field_validator("out", mode="before")
    @classmethod
    def _a_file(cls, v: object) -> object:
        # DIR/ and DIR/. lose their ending once the text is a Path: a report named DIR
        if isinstance(v, str) and os.path.basename(v) in ("", ".", ".."):
            raise ConfigError("names a folder: give the report's file name, e.g. DIR/val.json")
        if isinstance(v, str | os.PathLike) and Path(v).suffix.lower() != ".json":
            # a report named model.onnx or best.pt would replace the model
            raise ConfigError("the report is JSON: name it *.json, e.g. DIR/val.json")
        return v

    @field_validator("bootstrap")
    @classmethod
    def _enough_resamples(cls, v: int) -> int:
        if 0 < v < MIN_RESAMPLES:
            raise ConfigError(f"use 0 (no intervals) or at least {MIN_RESAMPLES} resamples")
        return v


def default_report(model: Path, data: Path) -> Path:
    """``runs/val/<model>-<dataset>-<split>.json``, or with ``-2``, ``-3``, ... where that
    exists: a default report never replaces an earlier one (two ``best.pt`` of two runs, or
    one model scored twice); ``--out`` names a file to write whatever is there."""
    split = data.resolve()
    stem = f"{model.stem}-{split.parent.name}-{split.name}"
    path, k = Path("runs/val") / f"{stem}.json", 1
    while path.exists():
        k += 1
        path = path.with_name(f"{stem}-{k}.json")
    return path


def load_detector(path: Path, eval_conf: float, threads: int | None = None):
    """(detector at ``eval_conf``, the model's operating threshold, the scenes it was
    trained on or None) of a .pt or .onnx file."""
    if path.suffix.lower() == ".onnx":
        from vlink.detector.onnx_runtime import OnnxDetector

        det = OnnxDetector(path, threads=threads, conf_threshold=eval_conf)
        return det, det.meta.conf_threshold, det.meta.train_scenes
    from vlink.detector.checkpoint import (
        checkpoint_scenes,
        load_checkpoint,
        model_from_checkpoint,
    )
    from vlink.detector.model import PostConfig
    from vlink.detector.torch_detector import TorchDetector

    if threads:
        import torch

        torch.set_num_threads(threads)
    ckpt = load_checkpoint(path)
    model, mcfg, pcfg, names = model_from_checkpoint(ckpt)
    low = PostConfig(conf_threshold=eval_conf, nms_iou=pcfg.nms_iou, max_det=pcfg.max_det)
    det = TorchDetector(model, names, mcfg.input_size, low)
    return det, pcfg.conf_threshold, checkpoint_scenes(ckpt)


@dataclass(frozen=True)
class ValOutcome:
    result: EvalResult  #: the metrics
    errors: ErrorReport  #: what costs them
    report: Path  #: the JSON report (metrics and errors)
    sheet: Path | None  #: the PNG of the worst errors (None: ``errors=0`` or none to show)
    #: images of the split that are scenes the model trained on (None: cannot be told)
    seen_in_training: int | None = None


def run(cfg: ValConfig, progress: bool = True) -> ValOutcome:
    """Score ``cfg.model`` on ``cfg.data``; write the JSON report and the errors' sheet."""
    from vlink.data.dataset import DatasetSplit
    from vlink.data.scenes import warn_if_trained_on
    from vlink.errors import ConfigError
    from vlink.io import check_not_over_inputs, check_output_file, write_json
    from vlink.training.evaluate import check_classes, detect_split, score
    from vlink.training.failures import analyse, plot_errors

    if cfg.model is None or cfg.data is None:
        raise ConfigError("vlink val needs --model PATH and --data DIR/split")
    model = given_or_shipped(cfg.model, "model")  # models/yolov2_balls.onnx from any folder
    split = DatasetSplit(cfg.data).require_images()
    out = cfg.out or default_report(model, cfg.data)
    for path in (out, errors_sheet(out)):  # refused before the work, not after it
        check_output_file(path)
        check_not_over_inputs(path, [("model", model), ("dataset split", cfg.data)])
    det, op_conf, scenes = load_detector(model, cfg.eval_conf, cfg.threads)
    seen = warn_if_trained_on("vlink val", split, scenes, cfg.limit)
    if cfg.conf_threshold is not None:
        op_conf = cfg.conf_threshold
    if op_conf < cfg.eval_conf:  # P and R would count only the detections kept for mAP
        raise ConfigError(
            f"conf_threshold={op_conf:g} is below eval_conf={cfg.eval_conf:g}, the lowest "
            "score collected for mAP, so P and R there cannot be counted: lower eval_conf "
            "(> 0) or raise conf_threshold"
        )
    check_classes(det, split)
    dets = detect_split(det, split, cfg.limit, progress, cfg.every_class)
    result = score(dets, split, op_conf, cfg.bootstrap, cfg.bootstrap_seed)
    errors = analyse(dets.deployed, split, op_conf, top=cfg.errors)
    out = cfg.out or default_report(model, cfg.data)  # again: another run may have taken it
    write_json(
        out,
        {"model": str(model), "data": str(cfg.data), "seen_in_training": seen}
        | result.to_dict()
        | {"errors": errors.to_dict()},
    )
    sheet = errors_sheet(out)
    sheet.unlink(missing_ok=True)  # an earlier report's sheet would not be this one's
    wrote = cfg.errors > 0 and plot_errors(errors, split, sheet)
    return ValOutcome(result, errors, out, sheet if wrote else None, seen)


def errors_sheet(report: Path) -> Path:
    """The contact sheet of a report's errors: ``<report>-errors.png`` beside it."""
    return report.with_name(f"{report.stem}-errors.png")


def main(argv: list[str] | None = None) -> int:
    p = job_parser("val", __doc__, None)
    p.add_argument("--model", type=Path, help="checkpoint (.pt) or .onnx")
    p.add_argument("--data", type=Path, help="dataset split folder, e.g. data/balls/test")
    p.add_argument("--out", help="JSON report path")
    args = p.parse_args(argv)
    extra = path_flags(model=args.model, data=args.data, out=args.out)
    cfg = resolve_config(ValConfig, args, extra)
    v = run(cfg)
    result = v.result
    print(result.table())
    print()
    print(v.errors.table())
    files = {"report": v.report} | ({"errors": v.sheet} if v.sheet else {})
    print_summary(
        "vlink val",
        files,
        {
            "mAP50": result.map50,
            "mAP50-95": result.map50_95,
            f"P@{result.conf_threshold:g}": result.precision,
            f"R@{result.conf_threshold:g}": result.recall,
            "images": result.n_images,
        }
        | ({"images seen in training": v.seen_in_training} if v.seen_in_training else {}),
    )
    return 0
