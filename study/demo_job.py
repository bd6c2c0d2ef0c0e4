"""``vlink demo``: a short experiment with the shipped detector in the loop (``make demo``).

Both simulated operators (direct, careful) with the avoidance on a few randomised scenes,
the obstacle seen by the deployed perception (Kinect v2 frames rendered from the simulated
world, the ONNX detector, sphere-fit localisation, tracking); the same scenes with the
oracle perception (the true ball) and without the avoidance (the baseline, where the
perception is not consulted). Prints the table and the paths of the plots
(:mod:`vlink.study.detector_study`). ``vlink demo episodes=200`` is the full study.

Examples::

    vlink demo                                    # configs/runtime/demo.yaml, out runs/demo
    vlink demo episodes=5 workers=2 --out runs/demo5
    vlink demo perception.detector.model=models/other.onnx

It needs the shipped model (``perception.detector.model``, default
models/yolov2_balls.onnx); without it, it stops with a one-line error naming the file.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from vlink.errors import ModelError
from vlink.io import not_a_file
from vlink.jobs import default_path, job_parser, print_summary, refuse_overrides, resolve_config
from vlink.runtime.perception import resolve_model, runtime_config
from vlink.study.config import TeleopConfig
from vlink.study.scaling import add_scale_flags, scale_kwargs, shard_note

if TYPE_CHECKING:
    from vlink.study.detector_study import DetectorStudy

DEFAULT_CONFIG = "configs/runtime/demo.yaml"


def check_model(cfg: TeleopConfig) -> Path:
    """The model file the detector perception will load; ModelError naming it if missing."""
    rc = runtime_config(cfg.perception)
    if rc.detector_kind != "onnx":
        return Path(rc.detector_kind)
    path = Path(resolve_model(rc.model))
    if not path.is_file():
        given = Path(rc.model)
        shipped_name = not given.is_absolute() and given.parts[:1] in (("models",), ("configs",))
        where = repr(str(given)) + (
            f" (here or as {str(default_path(rc.model))!r})" if shipped_name else ""
        )
        raise ModelError(
            f"model file {where} {not_a_file(path)}: vlink demo runs the shipped detector "
            "(train and export one, or set perception.detector.model=PATH)"
        )
    return path


def run(
    cfg: TeleopConfig, out: str | Path, show_progress: bool = True, **scale: Any
) -> DetectorStudy:
    """The detector study beside the oracle (:mod:`vlink.study.detector_study`); ``scale``:
    ``shard``, ``backend``, ``address`` (:func:`vlink.study.study.run_study`)."""
    check_model(cfg)  # before pybullet and the controller's stack are imported
    from vlink.study.detector_study import run_detector_study

    return run_detector_study(cfg, out, "vlink demo", show_progress, **scale)


def main(argv: list[str] | None = None) -> int:
    p = job_parser("demo", __doc__, DEFAULT_CONFIG)
    p.add_argument("--out", default="runs/demo", help="output folder (default: runs/demo)")
    add_scale_flags(p)
    args = p.parse_args(argv)
    scale = scale_kwargs(args)
    cfg = resolve_config(TeleopConfig, args)
    refuse_overrides(
        args,
        {"operators", "avoidance", "perception_kind"},
        "vlink demo runs both operators, with the detector and the oracle, and without the "
        "avoidance; vlink run takes these keys to run fewer conditions",
    )
    res = run(cfg, args.out, **scale)
    if res.report:
        print(res.report)
    head: dict[str, object] = {}
    for r in res.detector.rows:
        head[f"{r['condition']} (detector)"] = (
            f"success {100 * r['success_rate']:.1f} %, collisions {r['collisions']}/{r['episodes']}"
        )
    for r in res.oracle.rows:
        if not r["avoidance"]:
            head[r["condition"]] = f"collisions {r['collisions']}/{r['episodes']}"
    for c in res.changes:
        rc = c["relative_change"]
        key = f"time change {c['with'].split('/')[0]} ({c['perception']})"
        head[key] = "n/a" if rc is None else f"{100 * rc:+.2f} %"
    head["wall time detector / oracle [s]"] = (
        f"{res.wall_s['detector']:.0f} / {res.wall_s['oracle']:.0f}"
    )
    outputs = dict(res.outputs)
    if note := shard_note(scale["shard"]):
        outputs["note"] = note
    print_summary("vlink demo", outputs, head)
    return 0
