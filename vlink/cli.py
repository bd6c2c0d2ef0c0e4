"""The ``vlink`` console command: one subcommand per job.

    vlink synth [CONFIG] --out DIR [--frames N] [--seed S] [--workers W] [key=value ...]
    vlink show DATASET --out sheet.png
    vlink train [CONFIG] --data DIR --out DIR
    vlink val --model PATH --data DIR/test
    vlink export --checkpoint PATH [--out model.onnx] [--force]
    vlink eval-loc --data DIR/test --out REPORT
    vlink run [CONFIG] --out DIR
    vlink experiment [CONFIG] --episodes N --out DIR
    vlink perceive [CONFIG]
    vlink demo
    vlink merge OUT DIR...                      # the shard folders of one study (--shard i/n)
    vlink teleop [CONFIG] [--device keyboard|gamepad|spacemouse|forcedimension] [--out DIR]
    vlink config JOB [CONFIG] [key=value ...]   # the job's resolved config, with comments

Overrides take ``key.sub=value`` or LeRobot's ``--key.sub=value``.
Each job lives in its stage's package and is imported only when called, so
``vlink --help`` stays fast. A :class:`~vlink.errors.VlinkError` (a user's mistake)
prints as one line and exits 2, as does a full or read-only disk; Ctrl-C exits 130.
"""

from __future__ import annotations

import difflib
import errno
import importlib
import sys

from vlink import __version__
from vlink.errors import VlinkError

#: subcommand -> (module with ``main(argv) -> int``, one-line help)
JOBS: dict[str, tuple[str, str]] = {
    "synth": ("vlink.data.synth_job", "synthesise a Kinect v2-style RGB-D dataset of ball scenes"),
    "show": ("vlink.data.show_job", "draw a contact sheet of a dataset (colour, depth, boxes)"),
    "train": ("vlink.training.train_job", "train YOLOv2 on a synthesised dataset"),
    "val": ("vlink.training.val_job", "COCO mAP of a checkpoint or ONNX model on a split"),
    "export": ("vlink.detector.export_job", "export a checkpoint to ONNX and check it"),
    "eval-loc": ("vlink.localizer.eval_job", "compare obstacle localisation methods on a split"),
    "run": ("vlink.study.run_job", "simulate teleoperation episodes with shared control"),
    "experiment": ("vlink.study.experiment_job", "the paper's experiment: all conditions"),
    "perceive": ("vlink.runtime.perceive_job", "stream obstacle estimates over TCP"),
    "demo": ("vlink.study.demo_job", "short experiment with the shipped detector in the loop"),
    "merge": ("vlink.study.merge_job", "combine the shard folders of a study into one"),
    "study": ("vlink.userstudy.study_job", "the user study: setup, sessions, NASA-TLX, analysis"),
    "teleop": ("vlink.teleop.teleop_job", "a live session in the browser: a person drives the arm"),
    "config": ("vlink.config_job", "print a job's resolved config, with the comments of its keys"),
}


#: how a stopped job goes on: the jobs that resume say how; the others write their outputs
#: at the end and start again
_AGAIN = {
    "synth": "finished frames are kept: run the same command again to resume",
    "train": (
        "finished epochs are kept in last.pt: add --resume to the same command to go on "
        "(stopped inside the first epoch: run it again as it was)"
    ),
    "run": (
        "finished episodes are kept: run the same command again to resume (a --record "
        "folder, new or emptied)"
    ),
    "experiment": "finished episodes are kept: run the same command again to resume",
    "demo": "finished episodes are kept: run the same command again to resume",
    "study": "finished trials and NASA-TLX answers are kept: run the same command to resume",
}
_AGAIN_DEFAULT = "this job does not resume: run it again"

#: OSErrors that say the disk is full or read-only: one line, not a traceback
_FULL_OR_READ_ONLY = {errno.ENOSPC, errno.EDQUOT, errno.EROFS}


def _usage() -> str:
    lines = [f"vlink {__version__}: usage: vlink <job> [args]  (vlink <job> --help)", ""]
    lines += [f"  {name:<11} {help_}" for name, (_, help_) in JOBS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv:  # no job: the usage, as an error (a script calling bare vlink is wrong)
        print(_usage(), file=sys.stderr)
        return 2
    if argv[0] in ("-h", "--help"):
        print(_usage())
        return 0
    if argv[0] == "--version":
        print(__version__)
        return 0
    name, rest = argv[0], argv[1:]
    if name not in JOBS:
        near = difflib.get_close_matches(name, JOBS, n=1)
        hint = f"did you mean `{near[0]}`? " if near else ""
        print(f"vlink: error: unknown job {name!r}; {hint}jobs: {', '.join(JOBS)}", file=sys.stderr)
        return 2
    try:
        module = importlib.import_module(JOBS[name][0])
        return int(module.main(rest) or 0)
    except VlinkError as e:
        print(f"vlink {name}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # the machine's, not vlink's: no room, a read-only disk
        if e.errno not in _FULL_OR_READ_ONLY:
            raise
        where = f" ({e.filename})" if e.filename else ""
        fix = "give an --out on a writable disk" if e.errno == errno.EROFS else "make room"
        print(
            f"vlink {name}: error: {e.strerror}{where}; vlink writes its files whole or not "
            f"at all: {fix}; {_again(name)}",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print(f"vlink {name}: interrupted; {_again(name)}", file=sys.stderr)
        return 130


def _again(job: str) -> str:
    return _AGAIN.get(job, _AGAIN_DEFAULT)


if __name__ == "__main__":
    sys.exit(main())
