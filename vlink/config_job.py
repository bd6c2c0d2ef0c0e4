"""``vlink config``: print a job's fully resolved config, every key under its comment.

    vlink config train                          # the default config of vlink train
    vlink config train configs/train/yolov2.yaml epochs=60
    vlink config run --episodes=3               # LeRobot's --key=value form works too

The text is YAML that the job reads back as the same config (``vlink train CONFIG``).
"""

from __future__ import annotations

import argparse
import difflib
import importlib

from vlink.config_doc import commented_yaml
from vlink.errors import ConfigError
from vlink.jobs import job_parser, resolve_config

#: job -> (its config class as "module:Class", its default config or None)
CONFIGS: dict[str, tuple[str, str | None]] = {
    "synth": ("vlink.data.config:SynthConfig", "configs/data/kinect2_balls.yaml"),
    "train": ("vlink.training.config:TrainConfig", "configs/train/yolov2_tiny.yaml"),
    "val": ("vlink.training.val_job:ValConfig", None),
    "export": ("vlink.detector.export_job:ExportConfig", None),
    "eval-loc": ("vlink.localizer.eval_job:EvalLocConfig", "configs/loc/eval.yaml"),
    "run": ("vlink.study.config:TeleopConfig", "configs/sim/teleop.yaml"),
    "experiment": ("vlink.study.config:TeleopConfig", "configs/sim/teleop.yaml"),
    "perceive": ("vlink.runtime.perceive_job:PerceiveConfig", "configs/runtime/perceive.yaml"),
    "demo": ("vlink.study.config:TeleopConfig", "configs/runtime/demo.yaml"),
    "study": ("vlink.userstudy.config:UserStudyConfig", "configs/study/userstudy.yaml"),
}


def config_class(job: str) -> type:
    """The config class of ``job``; ConfigError naming the nearest job for another name."""
    if job not in CONFIGS:
        near = difflib.get_close_matches(job, CONFIGS, n=1)
        hint = f"did you mean `{near[0]}`? " if near else ""
        raise ConfigError(f"no job {job!r} has a config; {hint}jobs: {', '.join(CONFIGS)}")
    module, _, name = CONFIGS[job][0].partition(":")
    return getattr(importlib.import_module(module), name)


def main(argv: list[str] | None = None) -> int:
    argv = list(argv or [])
    if not argv or argv[0].startswith("-"):
        p = argparse.ArgumentParser(
            prog="vlink config",
            description=(__doc__ or "").strip().split("\n\n")[0],
            epilog=(__doc__ or "").strip().partition("\n\n")[2],
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        p.add_argument(
            "job",
            choices=list(CONFIGS),
            help="the job whose config to print, then its [CONFIG] [key.sub=value ...]",
        )
        p.parse_args(argv)  # --help, or argparse's one-line usage error
        return 2
    job, rest = argv[0], argv[1:]
    cls = config_class(job)
    p = job_parser(f"config {job}", __doc__, CONFIGS[job][1])
    args = p.parse_args(rest)
    print(commented_yaml(resolve_config(cls, args)), end="")
    return 0
