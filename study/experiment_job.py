"""vlink experiment: the paper's experiment, both operators with and without the avoidance.

    vlink experiment --episodes 200 --out runs/experiment
    vlink experiment --episodes 200 --out runs/noisy perception.noise_sigma_m=0.003 \\
        perception.delay_s=0.033
    vlink experiment --episodes 20 --perception detector --out runs/exp-detector

The same N randomised scenes (and operator noise) in all four conditions: direct and
careful operators, avoidance on and off. Prints the table of success, collisions and
completion time (mean, 95 % interval) per condition and the relative change of completion
time with vs without the avoidance (the paper: 8.64 % faster, no collisions); writes
DIR/summary.json, report.md, config.yaml and plots (vlink.study.study).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from vlink.jobs import job_parser, print_summary, refuse_overrides, resolve_config
from vlink.runtime.viewer import FLAG_HELP, parse_viewer, show_study
from vlink.study.config import TeleopConfig
from vlink.study.preflight import check_study_perception, refuse_detector_keys
from vlink.study.registry import PERCEPTIONS
from vlink.study.scaling import add_scale_flags, scale_kwargs, shard_note

DEFAULT_CONFIG = "configs/sim/teleop.yaml"
if TYPE_CHECKING:  # the study's modules load pybullet: imported once the config is valid
    from vlink.study.study import StudyResult

#: the paper's four conditions, (operator, avoidance)
CONDITIONS = [(o, a) for o in ("direct", "careful") for a in (True, False)]


def run(
    cfg: TeleopConfig, out: str | Path, show_progress: bool = True, **scale: Any
) -> StudyResult:
    """All four conditions on ``cfg.episodes`` scenes; ``scale``: ``shard``, ``backend``,
    ``address`` (:func:`vlink.study.study.run_study`)."""
    check_study_perception(cfg)
    from vlink.study.experiment import Condition
    from vlink.study.study import run_study

    conds = [Condition(o, a) for o, a in CONDITIONS]
    return run_study(cfg, conds, out, "vlink experiment", show_progress, **scale)


def main(argv: list[str] | None = None) -> int:
    p = job_parser("experiment", __doc__, DEFAULT_CONFIG)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--episodes", type=int, help="number of randomised scenes per condition")
    p.add_argument("--seed", type=int, help="seed of the scenes and the noise")
    p.add_argument("--perception", choices=PERCEPTIONS.names(), help="obstacle perception")
    p.add_argument("--workers", type=int, help="processes (0: one per core)")
    p.add_argument("--viewer", metavar="rerun[:FILE.rrd]", help=FLAG_HELP)
    add_scale_flags(p)
    args = p.parse_args(argv)
    scale = scale_kwargs(args)
    extra = [f"{k}={getattr(args, k)}" for k in ("episodes", "seed", "workers")
             if getattr(args, k) is not None]  # fmt: skip
    if args.perception:
        extra.append(f"perception_kind={args.perception}")
    cfg = resolve_config(TeleopConfig, args, extra)
    refuse_detector_keys(args, cfg)
    refuse_overrides(
        args,
        {"operators", "avoidance"},
        "vlink experiment runs both operators with and without the avoidance; vlink run "
        "takes these keys to run fewer conditions",
    )
    viewer = parse_viewer(args.viewer)  # before the study, not after it
    result = run(cfg, args.out, **scale)
    if result.complete:
        print(result.report)
    show_study(viewer, result.episodes, "vlink experiment")
    from vlink.study.study import headline

    outputs = dict(result.outputs)
    if viewer is not None and viewer.path is not None:
        outputs["rerun recording"] = viewer.path
    if note := shard_note(scale["shard"]):
        outputs["note"] = note
    print_summary("vlink experiment", outputs, headline(result))
    return 0
