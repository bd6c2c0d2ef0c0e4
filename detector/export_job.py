"""``vlink export``: a checkpoint -> an ONNX model (opset 17, decoded boxes and scores,
metadata), checked against torch on random inputs and real frames.

Without ``--out`` the model is written beside the checkpoint (``runs/tiny/best.pt`` ->
``runs/tiny/best.onnx``). An existing file is never replaced unless ``--force`` is given.

Examples:
    vlink export --checkpoint runs/tiny/best.pt                  # -> runs/tiny/best.onnx
    vlink export --checkpoint runs/tiny/best.pt --out runs/tiny/model.onnx --force
    vlink export --checkpoint runs/tiny/best.pt --out m.onnx --frames-from out/val check_frames=8
"""

from __future__ import annotations

import time
from pathlib import Path

from pydantic import Field, field_validator

from vlink.config import Config
from vlink.errors import ConfigError, DataError
from vlink.jobs import job_parser, path_flags, print_summary, resolve_config


class ExportConfig(Config):
    """Config of ``vlink export``."""

    checkpoint: Path | None = None  #: the checkpoint (best.pt / last.pt) to export
    out: Path | None = None  #: the .onnx file to write (default: :func:`export_path`)
    force: bool = False  #: replace an existing file at ``out`` (else it is refused)
    frames_from: Path | None = None  #: a dataset split whose frames check the export
    check_frames: int = Field(4, ge=0)  #: how many of its frames to check
    seed: int = Field(0, ge=0)  #: seed of the random check inputs

    @field_validator("out")
    @classmethod
    def _onnx_suffix(cls, v: Path | None) -> Path | None:
        # vlink val and OnnxDetector know a model by it
        if v is not None and v.suffix.lower() != ".onnx":
            raise ConfigError("the exported model's file name must end in .onnx")
        return v


def export_path(cfg: ExportConfig) -> Path:
    """Where ``cfg`` writes the model: ``out``, else beside the checkpoint with its stem
    (``best.pt`` -> ``best.onnx``), as Ultralytics writes beside the weights."""
    if cfg.out is not None:
        return cfg.out
    if cfg.checkpoint is None:
        raise ConfigError("no checkpoint given: use --checkpoint PATH")
    return cfg.checkpoint.with_suffix(".onnx")


def check_export_target(cfg: ExportConfig) -> Path:
    """:func:`export_path`, checked before any work: DataError where a file is there and
    ``cfg.force`` is not set (an earlier export would be replaced silently), or where it is
    the checkpoint itself."""
    from vlink.io import check_not_over_inputs, check_output_file

    out = check_output_file(export_path(cfg))
    check_not_over_inputs(out, [("checkpoint", cfg.checkpoint)])
    if out.exists() and not cfg.force:
        raise DataError(
            f"{str(out)!r} exists: give another --out, or --force (force=true) to replace it"
        )
    return out


def run(cfg: ExportConfig) -> dict[str, object]:
    """Export ``cfg.checkpoint`` to :func:`export_path`; return the check's figures."""
    if cfg.checkpoint is None:
        raise ConfigError("no checkpoint given: use --checkpoint PATH")
    out = check_export_target(cfg)
    # torch: imported once the config and the target are checked
    from vlink.detector.checkpoint import checkpoint_scenes, load_checkpoint, model_from_checkpoint
    from vlink.detector.export import export_model

    t0 = time.perf_counter()
    ckpt = load_checkpoint(cfg.checkpoint)
    model, mcfg, pcfg, names = model_from_checkpoint(ckpt)
    frames = []
    if cfg.frames_from is not None and cfg.check_frames:
        from vlink.data.dataset import DatasetSplit

        split = DatasetSplit(cfg.frames_from).require_images("frames_from: split")
        frames = [split.read_rgb(i) for i in range(min(cfg.check_frames, len(split)))]
    check = export_model(
        model,
        names,
        mcfg.input_size,
        pcfg,
        out,
        frames,
        cfg.seed,
        mcfg.arch,
        mcfg.width,
        mcfg.channels,
        checkpoint_scenes(ckpt),
    )
    size_mb = out.stat().st_size / 1e6
    return {
        "max |raw diff|": check.max_abs_raw,
        "max |score diff|": check.max_abs_scores,
        "max rel box diff": check.max_rel_boxes,
        "checked inputs": check.n_inputs,
        "size MB": size_mb,
        "seconds": time.perf_counter() - t0,
    }


def main(argv: list[str] | None = None) -> int:
    p = job_parser("export", __doc__, None)
    p.add_argument("--checkpoint", type=Path, help="checkpoint to export (best.pt or last.pt)")
    p.add_argument(
        "--out", type=Path, help="the .onnx file to write (default: beside the checkpoint)"
    )
    p.add_argument("--force", action="store_true", help="replace an existing --out file")
    p.add_argument("--frames-from", type=Path, help="dataset split whose frames check the export")
    args = p.parse_args(argv)
    extra = path_flags(checkpoint=args.checkpoint, out=args.out, frames_from=args.frames_from)
    if args.force:
        extra.append("force=true")
    cfg = resolve_config(ExportConfig, args, extra)
    headline = run(cfg)
    print_summary("vlink export", {"model": export_path(cfg)}, headline)
    return 0
