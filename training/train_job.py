"""``vlink train``: train YOLOv2 on a dataset made by ``vlink synth``.

Examples:
    vlink train --data data/balls --out runs/tiny                  # configs/train/yolov2_tiny.yaml
    vlink train configs/train/yolov2.yaml --data data/balls --out runs/full epochs=60
    vlink train --data data/balls --out runs/tiny --resume         # continue from last.pt
    torchrun --nproc_per_node=2 -m vlink.cli train --data data/balls --out runs/ddp

Writes OUT/best.pt, OUT/last.pt (checkpoints loadable with torch.load(weights_only=True)),
OUT/results.csv, OUT/curves.png and OUT/config.yaml.
"""

from __future__ import annotations

import os
from pathlib import Path

from vlink.jobs import job_parser, path_flags, print_summary, resolve_config
from vlink.training.config import TrainConfig

DEFAULT_CONFIG = "configs/train/yolov2_tiny.yaml"


def run(cfg: TrainConfig, resume: bool = False, progress: bool = True):
    """Train (see :func:`vlink.training.loop.train`); save the config; return its TrainResult."""
    from vlink.training.distributed import DistInfo, shutdown
    from vlink.training.loop import train

    result = train(cfg, resume=resume, progress=progress)
    if int(os.environ.get("RANK", "0")) == 0:
        cfg.save(Path(cfg.out) / "config.yaml")
    shutdown(DistInfo(world_size=int(os.environ.get("WORLD_SIZE", "1"))))
    return result


def main(argv: list[str] | None = None) -> int:
    p = job_parser("train", __doc__, DEFAULT_CONFIG)
    p.add_argument("--data", type=Path, help="dataset root with train/ and val/")
    p.add_argument("--out", type=Path, help="output folder")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    args = p.parse_args(argv)
    extra = path_flags(data=args.data, out=args.out)
    cfg = resolve_config(TrainConfig, args, extra)
    r = run(cfg, resume=args.resume)
    if int(os.environ.get("RANK", "0")) == 0:
        ev = r.last_eval
        headline: dict[str, object] = {
            "epochs run": r.epochs_run,
            "wall time [s]": round(r.wall_s, 1),
            "steps": r.step_mode,
            "final train loss": r.last_loss,
            "best val mAP50-95": r.best_map50_95,
        }
        if r.epochs_run == 0:  # a --resume of a finished run: no loss of this session
            headline["final train loss"] = "- (the run had finished: nothing left to train)"
        if r.plan is not None:
            headline["time limit"] = (
                f"{r.plan.limit_s / 60:g} min: {r.plan.epochs} of {r.plan.requested} epochs fit"
            )
        if r.stopped_early:
            headline["stopped early"] = "to keep the time limit (the epochs: results.csv)"
        if ev is not None:
            headline["last val mAP50"] = ev.map50
            headline["last val mAP50-95"] = ev.map50_95
        print_summary(
            "vlink train",
            {
                "best": r.best,
                "last": r.last,
                "log": r.out / "results.csv",
                "curves": r.out / "curves.png",
                "config": r.out / "config.yaml",
            },
            headline,
        )
    return 0
