"""vlink run: simulated teleoperation episodes with the shared controller (pybullet, no GUI).

    vlink run --out runs/teleop
    vlink run --operator careful --no-avoidance --episodes 20 --seed 3 --out runs/careful
    vlink run --out runs/noisy perception.noise_sigma_m=0.003 perception.delay_s=0.033
    vlink run configs/sim/teleop.yaml --perception detector --out runs/detector

Each episode: a randomised Fig. 7 scene, a simulated operator on the master, the
perception (oracle: the true obstacle, optionally noisy and late), the shared controller
at 500 Hz and exact link-to-ball distances. Writes DIR/summary.json, report.md,
config.yaml, top_view.png (Fig. 9a) and completion_times.png (vlink.controller.study).
"""

from __future__ import annotations

import itertools
from pathlib import Path

from vlink.controller.config import TeleopConfig
from vlink.controller.experiment import Condition
from vlink.controller.study import StudyResult, headline, run_study
from vlink.jobs import job_parser, print_summary, resolve_config

DEFAULT_CONFIG = "configs/sim/teleop.yaml"


def run(cfg: TeleopConfig, out: str | Path, show_progress: bool = True) -> StudyResult:
    """Every (operator, avoidance) pair of ``cfg`` on ``cfg.episodes`` scenes."""
    conds = [Condition(o, a) for o, a in itertools.product(cfg.operators, cfg.avoidance)]
    return run_study(cfg, conds, out, "vlink run", show_progress)


def main(argv: list[str] | None = None) -> int:
    p = job_parser("run", __doc__, DEFAULT_CONFIG)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--perception", choices=["oracle", "detector"], help="obstacle perception")
    p.add_argument("--operator", choices=["direct", "careful"], help="simulated operator")
    p.add_argument("--no-avoidance", action="store_true", help="eq. (1) only, no virtual link")
    p.add_argument("--episodes", type=int, help="number of randomised scenes")
    p.add_argument("--seed", type=int, help="seed of the scenes and the noise")
    p.add_argument("--workers", type=int, help="processes (0: one per core)")
    args = p.parse_intermixed_args(argv)
    extra = []
    if args.perception:
        extra.append(f"perception_kind={args.perception}")
    if args.operator:
        extra.append(f"operators=[{args.operator}]")
    if args.no_avoidance:
        extra.append("avoidance=[false]")
    for key in ("episodes", "seed", "workers"):
        if getattr(args, key) is not None:
            extra.append(f"{key}={getattr(args, key)}")
    cfg = resolve_config(TeleopConfig, args, extra)
    result = run(cfg, args.out)
    print_summary("vlink run", result.outputs, headline(result))
    return 0
