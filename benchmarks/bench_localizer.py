"""Latency of ``vlink.localizer.localize`` per box for each method, and detect + localise per frame.

    .venv/bin/python benchmarks/bench_localizer.py                    # analytic Kinect-like scenes
    .venv/bin/python benchmarks/bench_localizer.py --data /tmp/tiny/test   # rendered, GT boxes
    .venv/bin/python benchmarks/bench_localizer.py --data DIR/test --model models/yolov2_balls.onnx

Prints the median and p99 [ms] per method and the ratio to ``sphere``. Other processes on the
machine (the CPU is shared) move these numbers: read them as an order of magnitude.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
from _args import positive_int

from vlink.errors import run_script
from vlink.geometry import intrinsics
from vlink.jobs import default_path
from vlink.localizer import METHODS, localize
from vlink.localizer.analytic import add_noise, render_depth, sphere_box


def analytic_cases(rng: np.random.Generator, n: int) -> list[tuple]:
    """Balls r = 3..10 cm at 1..3 m in front of a wall, 1.5 mm noise; (depth, box, K)."""
    K = intrinsics(365.0, 365.0, 255.5, 211.5)
    cases = []
    for _ in range(n):
        z = rng.uniform(1.0, 3.0)
        c = np.array([rng.uniform(-0.3, 0.3) * z, rng.uniform(-0.2, 0.2) * z, z])
        r = rng.uniform(0.03, 0.10)
        depth = render_depth(K, (424, 512), [(c, r)], (np.array([0.0, 0.0, 1.0]), z + 0.6))
        cases.append((add_noise(depth, rng, 0.0015), sphere_box(K, (424, 512), c, r), K))
    return cases


def rendered_cases(data: str, n: int) -> list[tuple]:
    from vlink.data.dataset import DatasetSplit

    split = DatasetSplit(data)
    cases = []
    for i in range(len(split)):
        fr = split[i]
        cases += [(fr.depth_m, lb.box_xyxy, fr.K) for lb in fr.labels if not lb.iscrowd]
        if len(cases) >= n:
            break
    return cases[:n]


def timeit(fn, reps: int) -> np.ndarray:
    """(reps, 2) wall and process-CPU milliseconds per call (CPU time is less sensitive to
    other processes competing for the cores; the wall time is what a user waits)."""
    out = np.empty((reps, 2))
    for i in range(reps):
        t, c = time.perf_counter(), time.process_time()
        fn()
        out[i] = time.perf_counter() - t, time.process_time() - c
    return out * 1e3


def _line(t: np.ndarray) -> str:
    w, c = t[:, 0], t[:, 1]
    return (
        f"wall median {np.median(w):7.2f} ms  p99 {np.percentile(w, 99):7.2f} ms   "
        f"cpu median {np.median(c):7.2f} ms  p99 {np.percentile(c, 99):7.2f} ms"
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", help="a dataset split (rendered frames, GT boxes)")
    p.add_argument("--model", default=None, help="ONNX detector (default models/yolov2_balls.onnx)")
    p.add_argument("--boxes", type=positive_int, default=30, help="distinct boxes")
    p.add_argument("--reps", type=positive_int, default=5, help="timed calls per box")
    args = p.parse_args()
    rng = np.random.default_rng(0)
    if args.model:  # a bad --model fails now, not after the timings
        from vlink.detector import OnnxDetector

        OnnxDetector(args.model)
    cases = rendered_cases(args.data, args.boxes) if args.data else analytic_cases(rng, args.boxes)
    where = "rendered " + args.data if args.data else "analytic scenes"
    print(f"localize per box: {len(cases)} boxes x {args.reps} calls ({where}), "
          f"{os.cpu_count()} cores")  # fmt: skip
    med = {}
    for m in METHODS:
        for d, b, K in cases[:3]:  # warm-up (imports, caches)
            localize(d, b, K, m)
        t = np.concatenate(
            [timeit(lambda d=d, b=b, K=K, m=m: localize(d, b, K, m), args.reps)
             for d, b, K in cases]
        )  # fmt: skip
        med[m] = float(np.median(t[:, 0]))
        print(f"  {m:<15} {_line(t)}")
    for m in METHODS:
        print(f"  ratio {m:<15} / sphere  {med[m] / med['sphere']:.2f}")

    model = Path(args.model) if args.model else default_path("models/yolov2_balls.onnx")
    if not args.data or not (args.model or model.is_file()):  # a --model given must load
        why = "no --data split" if not args.data else f"no model at {model}"
        print(f"detect + localise per frame: skipped ({why})")
        return 0
    from vlink.data.dataset import DatasetSplit
    from vlink.detector import OnnxDetector

    det = OnnxDetector(model, threads=2)
    split = DatasetSplit(args.data)
    frames = [split[i] for i in range(min(len(split), 20))]
    det(frames[0].rgb)

    def frame_step(fr, classes: tuple[str, ...] | None) -> None:
        for d in det(fr.rgb):
            if classes is None or d.class_name in classes:
                localize(fr.depth_m, d.box_xyxy, fr.K, "sphere")

    obstacle = ("blue_ball",)  # the runtime's default obstacle class
    dets = [det(fr.rgb) for fr in frames]
    n_all = sum(len(ds) for ds in dets) / len(frames)
    n_obs = sum(d.class_name in obstacle for ds in dets for d in ds) / len(frames)
    t_det = np.concatenate([timeit(lambda fr=fr: det(fr.rgb), 3) for fr in frames])
    t_all = np.concatenate([timeit(lambda fr=fr: frame_step(fr, None), 3) for fr in frames])
    t_obs = np.concatenate([timeit(lambda fr=fr: frame_step(fr, obstacle), 3) for fr in frames])
    print(f"{len(frames)} frames, {n_all:.1f} detections and {n_obs:.1f} blue_ball a frame")
    for name, t in (
        ("detect per frame", t_det),
        ("detect + sphere, every ball", t_all),
        ("detect + sphere, blue_ball", t_obs),
    ):
        print(f"{name:<28} {_line(t)}")
    return 0


if __name__ == "__main__":
    run_script(main)
