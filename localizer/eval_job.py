"""``vlink eval-loc``: compare obstacle localisation methods on a labelled split.

For every non-crowd ground-truth ball of the split and three sources of boxes (the
ground-truth box; the ground-truth box with its edges jittered by fractions of its size;
the detector's box matched at IoU 0.5, when a model is given), every method localises the
ball, and the report gives the 3-D centre error (mean, median, p95, max in mm), its signed
part along the viewing ray (negative = in front of the centre), the failure rate, by depth
band. Outputs: report.md, metrics.json, samples.csv, error_cdf.png, error_vs_depth.png,
error_vs_jitter.png and the resolved config.yaml.

    vlink eval-loc --data data/balls/test --out reports/loc
    vlink eval-loc --data data/balls/test --model models/yolov2_balls.onnx --out reports/loc
    vlink eval-loc --data /tmp/tiny/test --jitter 0,0.1,0.2 --methods sphere,kmeans --out /tmp/r
    vlink eval-loc configs/loc/eval.yaml data=/tmp/tiny/test out=/tmp/r max_frames=10

Python::

    from vlink.localizer.eval_job import EvalLocConfig, run
    result = run(EvalLocConfig(data="/tmp/tiny/test", out="/tmp/r"))
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import Field, field_validator, model_validator
from tqdm import tqdm

from vlink.assets import given_or_shipped
from vlink.config import Config
from vlink.data.scenes import warn_if_trained_on
from vlink.errors import ConfigError, DataError
from vlink.io import check_can_create, check_not_over_inputs, ensure_writable_dir
from vlink.jobs import check_job_output, job_parser, path_flags, print_summary, resolve_config
from vlink.limits import MAX_THREADS
from vlink.localizer.eval import Sample, evaluate_frame, summarize
from vlink.localizer.registry import METHODS, check_options, make_options, method_options
from vlink.localizer.report import write_report

DEFAULT_CONFIG = "configs/loc/eval.yaml"


class DetectorSection(Config):
    conf_threshold: float | None = Field(None, gt=0, lt=1)
    threads: int = Field(2, ge=1, le=MAX_THREADS)


class EvalLocConfig(Config):
    """Typed config of ``vlink eval-loc`` (every key commented in configs/loc/eval.yaml)."""

    data: str | None = None
    out: str | None = None
    model: str | None = None
    methods: list[str] = Field(default_factory=lambda: list(METHODS))
    method_options: dict[str, dict] = Field(default_factory=dict)
    jitter: list[float] = Field(default_factory=lambda: [0.05, 0.1, 0.2])
    iou: float = Field(0.5, gt=0, le=1)
    seed: int = Field(0, ge=0)
    max_frames: int | None = Field(None, ge=1)
    min_visible_fraction: float = Field(0.0, ge=0, le=1)
    classes: list[str] | None = Field(None, min_length=1)  #: None: every class
    depth_bands: list[float] = Field(default_factory=lambda: [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.5])
    detector: DetectorSection = DetectorSection()

    @field_validator("methods")
    @classmethod
    def _methods(cls, v: list[str]) -> list[str]:
        bad = [m for m in v if m not in METHODS]
        if bad or not v:
            raise ConfigError(f"unknown method(s) {bad}; methods: {', '.join(METHODS)}")
        return list(dict.fromkeys(v))

    @field_validator("jitter")
    @classmethod
    def _jitter(cls, v: list[float]) -> list[float]:
        if any(not 0 <= f < 1 for f in v):
            raise ConfigError(f"jitter fractions must be in [0, 1), got {v}")
        return sorted({float(f) for f in v if f > 0})

    @field_validator("depth_bands")
    @classmethod
    def _bands(cls, v: list[float]) -> list[float]:
        if len(v) < 2 or any(b <= a for a, b in itertools.pairwise(v)) or v[0] < 0:
            raise ConfigError(f"depth_bands must be >= 2 increasing depths >= 0, got {v}")
        return v

    @model_validator(mode="after")
    def _options(self) -> EvalLocConfig:
        for m, opts in self.method_options.items():
            if m not in self.methods:
                raise ConfigError(f"method_options.{m}: method not in methods {self.methods}")
            unknown = sorted(set(opts) - set(method_options(m)))
            if unknown:
                raise ConfigError(
                    f"method_options.{m}: unknown option(s) {unknown}; "
                    f"accepted: {', '.join(method_options(m))}"
                )
            try:
                check_options(m, opts)
            except ValueError as e:
                raise ConfigError(f"method_options.{m}: {e}") from None
        return self


@dataclass(frozen=True)
class EvalLocResult:
    out: Path
    metrics: dict
    samples: list[Sample]
    frames: int
    balls: int
    missed: int | None
    seconds: float
    outputs: dict[str, Path]


def _detector(cfg: EvalLocConfig, class_names: list[str]):
    if cfg.model is None:
        return None
    from vlink.detector import OnnxDetector

    det = OnnxDetector(
        given_or_shipped(cfg.model, "model"),
        threads=cfg.detector.threads,
        conf_threshold=cfg.detector.conf_threshold,
    )
    if list(det.class_names) != list(class_names):
        print(f"note: model classes {det.class_names} differ from the split's {class_names}")
    return det


def _model_path(cfg: EvalLocConfig) -> Path | None:
    return None if cfg.model is None else given_or_shipped(cfg.model, "model", quiet=True)


def run(cfg: EvalLocConfig, progress: bool = True) -> EvalLocResult:
    """Evaluate every method on ``cfg.data``; write the report into ``cfg.out``."""
    from vlink.data.dataset import DatasetSplit

    if cfg.data is None or cfg.out is None:
        raise ConfigError("eval-loc needs data (--data DIR/test) and out (--out REPORT)")
    if not Path(cfg.data).is_dir():
        raise DataError(f"dataset split {cfg.data!r} not found")
    split = DatasetSplit(cfg.data).require_images()
    if cfg.classes is not None:
        unknown = sorted(set(cfg.classes) - set(split.class_names))
        if unknown:
            raise ConfigError(f"classes: {unknown} not in the split's {split.class_names}")
    check_not_over_inputs(
        cfg.out, [("dataset split", cfg.data), ("model", _model_path(cfg))], folder=True
    )
    check_job_output(cfg.out, EvalLocConfig)
    out = check_can_create(cfg.out)  # made when the report is written: a stopped run leaves none
    det = _detector(cfg, split.class_names)
    n_frames = len(split) if cfg.max_frames is None else min(cfg.max_frames, len(split))
    seen = (
        None
        if det is None
        else warn_if_trained_on("vlink eval-loc", split, det.meta.train_scenes, n_frames)
    )
    # each method's options validated once, passed to every localisation as one object
    methods = {
        m: {"method": m, "options": make_options(m, cfg.method_options.get(m, {}))}
        for m in cfg.methods
    }
    rng = np.random.default_rng(cfg.seed)
    samples: list[Sample] = []
    balls = missed = 0
    t0 = time.perf_counter()
    for i in tqdm(range(n_frames), desc="eval-loc", unit="frame", disable=not progress):
        frame = split[i]
        if cfg.classes is not None:
            keep = [lb for lb in frame.labels if lb.class_name in cfg.classes]
            frame = type(frame)(**{**frame.__dict__, "labels": keep})
        dets = det(frame.rgb) if det is not None else None
        s, n, mi = evaluate_frame(
            frame, methods, cfg.jitter, rng, dets, cfg.iou, cfg.min_visible_fraction
        )
        samples += s
        balls += n
        missed += mi
    seconds = time.perf_counter() - t0
    metrics = summarize(samples, cfg.depth_bands)
    notes = [
        f"split `{cfg.data}`: {n_frames} frames, {balls} non-crowd ground-truth balls"
        + (
            f" with visible fraction >= {cfg.min_visible_fraction:g}"
            if cfg.min_visible_fraction
            else ""
        )
        + (f" of classes {cfg.classes}" if cfg.classes else "")
        + " (crowd labels, the dataset's too-small or too-hidden balls, are left out)",
        "error = ||estimate - true centre|| in the world frame (via T_world_cam); along-ray = "
        "signed part along the camera's viewing ray, negative = in front of the centre",
        f"jitter f: each box edge moved by U(-f, f) x the box width/height (seed {cfg.seed})",
        (
            f"detector `{cfg.model}`: boxes matched class-agnostically at IoU >= {cfg.iou:g}; "
            f"{missed} of {balls} balls unmatched (recall {1 - missed / max(balls, 1):.3f}), "
            "left out of the localisation figures"
            + (
                f"; {seen} of the {n_frames} frames are scenes the model was trained on, so its "
                "boxes there are better than on unseen frames"
                if seen
                else ""
            )
            if det is not None
            else "no --model: ground-truth and jittered boxes only (no detector boxes)"
        ),
        "a failure is a box for which the method gives no estimate (None with a reason)",
    ]
    if outside := outside_bands(samples, cfg.depth_bands):
        print(f"note: {outside}")
        notes.append(outside)
    best_src = "detector" if det is not None else "gt"
    headline = headline_best(metrics, best_src)
    for src in metrics:
        for m, v in metrics[src].items():
            if m == "sphere" or src == best_src:
                headline[f"{src} / {m}"] = _line(v)
    extra = {
        "data": cfg.data,
        "model": cfg.model,
        "frames": n_frames,
        "balls": balls,
        "detector_missed": missed if det is not None else None,
        "seconds": seconds,
    }
    outputs = write_report(
        ensure_writable_dir(out), samples, metrics, cfg.jitter, notes, headline, extra
    )
    cfg.save(out / "config.yaml")
    outputs["config"] = out / "config.yaml"
    return EvalLocResult(
        out,
        metrics,
        samples,
        n_frames,
        balls,
        missed if det is not None else None,
        seconds,
        outputs,
    )


def outside_bands(samples: list, bands: list[float]) -> str | None:
    """A note where balls lie outside ``depth_bands`` (each ball counted once): they are in
    the overall figures but in no row of the by-depth table, so that table's counts fall
    short of them."""
    depth = {(s.image_id, s.ann_id): s.depth_m for s in samples}
    lo, hi = bands[0], bands[-1]
    out = sum(not lo <= d < hi for d in depth.values())
    if not out:
        return None
    return (
        f"{out} of {len(depth)} balls lie outside depth_bands [{lo:g}, {hi:g}) m: in the "
        "overall figures, in no row of the by-depth table"
        + (" (which is empty)" if out == len(depth) else "")
    )


def headline_best(metrics: dict, src: str) -> dict[str, str]:
    """The method of the lowest median error on ``src``'s boxes. The median is over the
    estimates a method gave, so its share of boxes without one is named beside it."""
    ranked = sorted(
        (v["median_mm"], m) for m, v in metrics.get(src, {}).items() if v["median_mm"] is not None
    )
    if not ranked:
        return {}
    median, method = ranked[0]
    failed = 100 * (metrics[src][method]["failure_rate"] or 0)
    return {
        f"most accurate (median, {src} boxes)": (
            f"{method} ({median:.1f} mm; no estimate for {failed:.1f} % of the boxes)"
        )
    }


def _line(v: dict) -> str:
    """One metrics group as ``median / p95 mm, along-ray median, failures``."""

    def mm(key: str, sign: str = "") -> str:
        return "n/a" if v[key] is None else f"{v[key]:{sign}.1f} mm"

    return (
        f"median {mm('median_mm')}, p95 {mm('p95_mm')}, "
        f"along-ray median {mm('along_median_mm', '+')}, "
        f"failed {100 * (v['failure_rate'] or 0):.1f} %"
    )


def _list(flag: str, text: str | None) -> str | None:
    if text is None:
        return None
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise ConfigError(f"{flag} needs a comma-separated list, got {text!r}")
    return "[" + ", ".join(items) + "]"


def main(argv: list[str] | None = None) -> int:
    p = job_parser("eval-loc", __doc__, DEFAULT_CONFIG)
    p.add_argument("--data", help="dataset split folder, e.g. data/balls/test (key: data)")
    p.add_argument("--out", help="report folder (key: out)")
    p.add_argument("--model", help="ONNX detector for the detector-box source (key: model)")
    p.add_argument("--jitter", help="comma-separated jitter fractions, e.g. 0,0.05,0.1,0.2")
    p.add_argument("--methods", help=f"comma-separated methods of {', '.join(METHODS)}")
    p.add_argument("--max-frames", type=int, help="evaluate the first N frames (key: max_frames)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    extra = path_flags(data=args.data, out=args.out, model=args.model)
    if (j := _list("--jitter", args.jitter)) is not None:
        extra.append(f"jitter={j}")
    if (m := _list("--methods", args.methods)) is not None:
        extra.append(f"methods={m}")
    if args.max_frames is not None:
        extra.append(f"max_frames={args.max_frames}")
    cfg = resolve_config(EvalLocConfig, args, extra)
    res = run(cfg, progress=not args.quiet)
    headline: dict[str, object] = {"frames": res.frames, "balls": res.balls}
    if res.missed is not None:
        headline["detector missed"] = res.missed
    src = "detector" if res.missed is not None else "gt"
    for m, v in res.metrics.get(src, {}).items():
        headline[f"{src}: {m}"] = _line(v)
    headline["seconds"] = round(res.seconds, 1)
    print_summary("vlink eval-loc", {k: str(v) for k, v in res.outputs.items()}, headline)
    return 0
