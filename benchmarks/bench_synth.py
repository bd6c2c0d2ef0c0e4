"""Synthesis throughput at 512x424, and the coarse-vs-fine sphere figure.

    .venv/bin/python benchmarks/bench_synth.py [--frames 60] [--workers 1 2]

Prints, per worker count, frames/s over the whole run (start-up included) and the steady-state
per-frame time (median and p99 over frames, in one process), the renderer used; then the
depth-fit error of pybullet's built-in sphere visual versus vlink's icosphere. Other processes
on the machine slow these numbers; quote them with the machine's load.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from _args import positive_int

from vlink.config import load_config
from vlink.data._bullet import p
from vlink.data.config import SynthConfig
from vlink.data.generate import FrameMaker
from vlink.data.render import KinectCamera, connect
from vlink.data.scene import add_ball
from vlink.data.synth_job import run
from vlink.data.writer import prepare_output
from vlink.geometry import depth_to_points


def steady_state(cfg: SynthConfig, n: int) -> tuple[str, np.ndarray, np.ndarray]:
    """Per-frame wall and CPU seconds (all threads of this process, llvmpipe's included) of one
    process after a warm-up of n frames (radii cached)."""
    out = Path(tempfile.mkdtemp(prefix="vlink-bench-"))
    try:
        prepare_output(out, cfg)
        maker = FrameMaker(cfg)
        for k in range(n):  # warm-up: the renderer caches meshes per radius
            maker.write(out, k)
        wall, cpu = [], []
        for k in range(n, 2 * n):
            t0, c0 = time.perf_counter(), time.process_time()
            maker.write(out, k)
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        maker.close()
        return maker.renderer, np.array(wall), np.array(cpu)
    finally:
        shutil.rmtree(out, ignore_errors=True)


def sphere_fit_error(subdivisions: int | None) -> tuple[float, float]:
    """Centre and radius error [mm] of a noise-free depth sphere fit, 8 cm ball at 1.5 m."""
    client = connect("auto")
    cam = KinectCamera.kinect_v2()
    center, r = np.array([0.07, -0.05, 1.5]), 0.08
    if subdivisions is None:
        vs = p.createVisualShape(p.GEOM_SPHERE, radius=r, physicsClientId=client.id)
        body = p.createMultiBody(0, -1, vs, basePosition=center.tolist(), physicsClientId=client.id)
    else:
        body = add_ball(client, center, r, (1, 0, 0, 1), subdivisions)
    _, depth, seg = cam.render(client, np.eye(4))
    client.disconnect()
    pts, _, _ = depth_to_points(depth, cam.K, seg == body)
    A = np.c_[2 * pts, np.ones(len(pts))]
    sol = np.linalg.lstsq(A, (pts**2).sum(1), rcond=None)[0]
    c, rr = sol[:3], np.sqrt(sol[3] + sol[:3] @ sol[:3])
    return float(np.linalg.norm(c - center) * 1e3), float((rr - r) * 1e3)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=positive_int, default=60)
    ap.add_argument("--workers", type=positive_int, nargs="+", default=[1, os.cpu_count() or 1])
    args = ap.parse_args()
    n_steady = max(10, args.frames // 3)
    cfg = load_config(SynthConfig, None, [f"frames={max(args.frames, n_steady) * 2}"])
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")
    renderer, t, c = steady_state(cfg, n_steady)
    med, p99 = np.median(t), np.percentile(t, 99)
    print(f"steady state, 1 process ({renderer}): median {med * 1e3:.1f} ms/frame, "
          f"p99 {p99 * 1e3:.1f} ms -> {1 / med:.1f} frames/s")  # fmt: skip
    cores = os.cpu_count() or 1
    cmed = np.median(c)
    print(f"  CPU time per frame: median {cmed * 1e3:.1f} ms, p99 {np.percentile(c, 99) * 1e3:.1f}"
          f" ms -> at most {cores / cmed:.1f} frames/s on {cores} idle cores")  # fmt: skip
    fps = {}
    for w in args.workers:
        out = Path(tempfile.mkdtemp(prefix="vlink-bench-"))
        try:
            res = run(load_config(SynthConfig, None, [f"frames={args.frames}"]), out, workers=w)
        finally:
            shutil.rmtree(out, ignore_errors=True)
        fps[w] = res.fps
        print(f"vlink synth, {args.frames} frames, {w} worker(s) ({res.renderer}): "
              f"{res.fps:.2f} frames/s end to end (start-up included)")  # fmt: skip
    if len(fps) > 1:
        w0, w1 = min(fps), max(fps)
        print(f"ratio {w1} vs {w0} workers: {fps[w1] / fps[w0]:.2f}x")
    for s in (None, 3, 4, 5):
        dc, dr = sphere_fit_error(s)
        name = "pybullet GEOM_SPHERE" if s is None else f"icosphere s={s} ({20 * 4**s} faces)"
        print(f"sphere fit, 8 cm ball at 1.5 m, {name}: centre {dc:.3f} mm, radius {dr:+.3f} mm")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
