"""Start-up cost of the runtime: a fresh interpreter's import of what each job needs.

    .venv/bin/python benchmarks/bench_startup.py [--repeats 5]

Each case runs in a new interpreter (``python -c``), timed from spawn to exit, so a worker
process of ``vlink experiment`` pays it once. The deployed path (the runtime's perception
and ``OnnxDetector``) imports no torch; the torch side is timed beside it for the ratio.
Prints the median and the minimum [s] per case, and each case's median over the
interpreter's own. The first repeat warms the OS file cache and is not counted.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

from _args import positive_int

from vlink.errors import run_script

BARE, DEPLOYED, TORCH_SIDE = (
    "python (nothing imported)",
    "runtime perception + OnnxDetector",
    "torch side (vlink.detector.model)",
)
CASES = {
    BARE: "pass",
    DEPLOYED: "import vlink.runtime.perception\nfrom vlink.detector import OnnxDetector",
    "controller episode runner": "import vlink.controller.experiment",
    TORCH_SIDE: "import vlink.detector.model",
}


def time_case(code: str, repeats: int) -> list[float]:
    times = []
    for k in range(repeats + 1):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True)
        if k:
            times.append(time.perf_counter() - t0)
    return times


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=positive_int, default=5)
    args = p.parse_args()
    medians = {}
    for name, code in CASES.items():
        t = time_case(code, args.repeats)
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
