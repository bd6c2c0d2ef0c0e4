"""Start-up cost: a fresh interpreter's import of what each job needs, and each job's time
to a one-line config error.

    .venv/bin/python benchmarks/bench_startup.py [--repeats 5] [--cases imports|config|all]

Each case runs in a new interpreter (``python -c``), timed from spawn to exit, so a worker
process of ``vlink experiment`` pays it once. The deployed path (the runtime's perception
and ``OnnxDetector``) imports no torch; the torch side is timed beside it for the ratio.
Prints the median and the minimum [s] per case, and each case's median over the
interpreter's own. The first repeat warms the OS file cache and is not counted.

The config cases run ``vlink JOB ... epochz=1`` (a mistyped key) and time it from spawn to
its exit with status 2; each says which of torch and pybullet the job had imported by then
(a config error is meant to come before either, in under 1 s).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time

from _args import positive_int

from vlink.errors import run_script

BARE, DEPLOYED, TORCH_SIDE = (
    "python (nothing imported)",
    "runtime perception + OnnxDetector",
    "torch side (vlink.detector.model)",
)
IMPORT_CASES = {
    BARE: "pass",
    DEPLOYED: "import vlink.runtime.perception\nfrom vlink.detector import OnnxDetector",
    "controller episode runner": "import vlink.study.experiment",
    TORCH_SIDE: "import vlink.detector.model",
}


#: job -> its arguments before the mistyped key (the flags it requires)
CONFIG_CASES = {
    "synth": ["--out", "{tmp}/synth"],
    "train": ["--data", "{tmp}/d", "--out", "{tmp}/train"],
    "val": ["--model", "models/yolov2_balls.onnx", "--data", "{tmp}/d"],
    "export": ["--checkpoint", "{tmp}/best.pt"],
    "eval-loc": ["--data", "{tmp}/d", "--out", "{tmp}/loc"],
    "run": ["--out", "{tmp}/run"],
    "experiment": ["--out", "{tmp}/exp"],
    "perceive": [],
    "demo": ["--out", "{tmp}/demo"],
}
HEAVY = ("torch", "pybullet")
_CONFIG_ERROR = """\
import sys
from vlink.cli import main
rc = main({argv!r})
print(",".join(m for m in {heavy!r} if m in sys.modules), file=sys.stderr)
sys.exit(rc)
"""


def time_case(code: str, repeats: int, rc: int = 0) -> tuple[list[float], str]:
    """Times of ``repeats`` runs of ``code`` after a warm-up one, and the last one's stderr;
    RuntimeError where it exits with another status than ``rc``."""
    times, err = [], ""
    for k in range(repeats + 1):
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        if k:
            times.append(time.perf_counter() - t0)
        if r.returncode != rc:
            raise RuntimeError(f"exit {r.returncode}, not {rc}: {r.stderr.strip()[-300:]}")
        err = r.stderr
    return times, err


def config_errors(repeats: int) -> None:
    """Each job's time to the one-line error of a mistyped key, and what it had imported."""
    with tempfile.TemporaryDirectory() as tmp:
        for job, args in CONFIG_CASES.items():
            argv = [job, *(a.format(tmp=tmp) for a in args), "epochz=1"]
            code = _CONFIG_ERROR.format(argv=argv, heavy=HEAVY)
            t, err = time_case(code, repeats, rc=2)
            *lines, heavy = err.splitlines()  # the last line: what it had imported
            if not any("epochz" in line for line in lines):
                raise RuntimeError(f"vlink {job}: not the config error: {err.strip()[-300:]}")
            print(
                f"config error: vlink {job:<11} median {statistics.median(t):6.2f} s  "
                f"min {min(t):6.2f} s  imported: {heavy or 'neither torch nor pybullet'}",
                flush=True,
            )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=positive_int, default=5)
    p.add_argument("--cases", choices=["imports", "config", "all"], default="all")
    args = p.parse_args()
    if args.cases in ("config", "all"):
        config_errors(args.repeats)
    if args.cases == "config":
        return 0
    medians = {}
    for name, code in IMPORT_CASES.items():
        t, _ = time_case(code, args.repeats)
        medians[name] = statistics.median(t)
        base = medians[BARE]
        print(
            f"{name:36s} median {medians[name]:6.2f} s  min {min(t):6.2f} s  "
            f"({medians[name] / base:5.1f}x bare python)",
            flush=True,
        )
    print(f"torch side / deployed path: {medians[TORCH_SIDE] / medians[DEPLOYED]:.2f}x")
    return 0


if __name__ == "__main__":
    run_script(main)
