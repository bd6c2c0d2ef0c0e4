"""vlink run: simulated teleoperation episodes with the shared controller (pybullet, no GUI).

    vlink run --out runs/teleop
    vlink run --operator careful --no-avoidance --episodes 20 --seed 3 --out runs/careful
    vlink run --out runs/noisy perception.noise_sigma_m=0.003 perception.delay_s=0.033
    vlink run configs/sim/teleop.yaml --perception detector --out runs/detector
    vlink run --perception detector --episodes 2 --record runs/rec --out runs/det
    vlink run --scenes my_scenes.yaml --operator careful --out runs/mine
    vlink run configs/sim/clutter.yaml --episodes 500 --out runs/clutter

``--record DIR`` also writes the episodes of the first (operator, avoidance) condition as a
LeRobotDataset (v3): Kinect colour, depth (float32 metres), joint state, master twist,
joint command, obstacle estimates, feedback force, active flag and the task text, one
frame per Kinect frame; ``LeRobotDataset(repo_id, root=DIR)`` reads it offline. The
recording needs the detector perception (it stores the frames the detector saw).

Each episode: a randomised Fig. 7 scene, a simulated operator on the master, the
perception (oracle: the true obstacle, optionally noisy and late), the shared controller
at 500 Hz and exact link-to-ball distances. Writes DIR/summary.json, report.md,
config.yaml, top_view.png (Fig. 9a) and completion_times.png (vlink.study.study).
With one condition, the top view runs one more episode of the other on the first scene,
for the comparison (not counted; plot=false skips it).
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vlink.errors import ConfigError
from vlink.jobs import job_parser, print_summary, resolve_config
from vlink.runtime.viewer import FLAG_HELP, parse_viewer, show_study
from vlink.study.config import TeleopConfig
from vlink.study.preflight import check_study_perception, refuse_detector_keys
from vlink.study.registry import OPERATORS, PERCEPTIONS
from vlink.study.scaling import add_scale_flags, scale_kwargs, shard_note

if TYPE_CHECKING:  # the study's modules load pybullet: imported once the config is valid
    from vlink.study.study import StudyResult

DEFAULT_CONFIG = "configs/sim/teleop.yaml"


def run(
    cfg: TeleopConfig, out: str | Path, show_progress: bool = True, **scale: Any
) -> StudyResult:
    """Every (operator, avoidance) pair of ``cfg`` on ``cfg.episodes`` scenes; ``scale``:
    ``shard``, ``backend``, ``address`` (:func:`vlink.study.study.run_study`)."""
    from vlink.study.experiment import Condition
    from vlink.study.study import run_study

    conds = [Condition(o, a) for o, a in itertools.product(cfg.operators, cfg.avoidance)]
    check_study_perception(cfg)
    return run_study(cfg, conds, out, "vlink run", show_progress, **scale)


def main(argv: list[str] | None = None) -> int:
    p = job_parser("run", __doc__, DEFAULT_CONFIG)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--perception", choices=PERCEPTIONS.names(), help="obstacle perception")
    p.add_argument("--operator", choices=OPERATORS.names(), help="simulated operator")
    p.add_argument("--no-avoidance", action="store_true", help="eq. (1) only, no virtual link")
    p.add_argument("--episodes", type=int, help="number of randomised scenes")
    p.add_argument("--seed", type=int, help="seed of the scenes and the noise")
    p.add_argument("--workers", type=int, help="processes (0: one per core)")
    p.add_argument("--record", metavar="DIR", help="also write a LeRobotDataset of the episodes")
    p.add_argument("--scenes", metavar="FILE", help="JSON or YAML scenes: one episode each")
    p.add_argument("--viewer", metavar="rerun[:FILE.rrd]", help=FLAG_HELP)
    add_scale_flags(p)
    args = p.parse_args(argv)
    scale = scale_kwargs(args)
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
    if args.scenes:
        if args.episodes is not None:
            raise ConfigError("--scenes runs one episode per scene: leave out --episodes")
        from vlink.study.scenes_file import with_scenes

        cfg = with_scenes(cfg, args.scenes)
    refuse_detector_keys(args, cfg)
    if args.record and cfg.perception_kind != "detector":
        raise ConfigError("--record needs --perception detector (it records the Kinect frames)")
    if args.record:
        from vlink.study.recorder import check_recording

        check_recording(cfg, args.record, args.out)  # before the study, not after it
    viewer = parse_viewer(args.viewer)  # before the study, not after it
    if args.record and scale["shard"][1] > 1:
        raise ConfigError("--record writes every episode's frames: run it without --shard")
    result = run(cfg, args.out, **scale)
    outputs = dict(result.outputs)
    if note := shard_note(scale["shard"]):
        outputs["note"] = note
    show_study(viewer, result.episodes, "vlink run")
    if viewer is not None and viewer.path is not None:
        outputs["rerun recording"] = viewer.path
    if args.record:
        from vlink.study.recorder import record_episodes

        rec = record_episodes(
            cfg, args.record, cfg.episodes, cfg.operators[0], cfg.avoidance[0], cfg.seed
        )
        outputs["lerobot_dataset"] = f"{args.record} ({rec.n_frames} frames)"
    from vlink.study.study import headline

    print_summary("vlink run", outputs, headline(result))
    return 0
