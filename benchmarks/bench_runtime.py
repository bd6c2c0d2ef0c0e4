"""Benchmark of the deployed perception runtime: per-frame cost and closed-loop real-time factor.

    .venv/bin/python benchmarks/bench_runtime.py [--frames 60] [--episodes 2] [--no-tcp]
        [--threads 1] [--shadows]

1. Perception per frame (render, Kinect noise in the boxes, detect, localise, track),
   on the Fig. 7 scene with the arm moving: median and p99 [ms] per stage.
2. Closed loop with the detector in the loop, in process and over TCP (``vlink perceive``
   in a second process, pipelined), versus the oracle perception: real-time factor
   RTF = simulated time / wall time (1 = real time; higher is faster).

The detector is the shipped models/yolov2_balls.onnx with ``--threads`` onnxruntime threads
(default 1, as the runtime config); ``--shadows`` renders the colour image with cast shadows
(the source's ``shadows`` key, off by default: the EGL shadow pass is more than half a
frame). Without the shipped model the learning-free colour detector stands in and the
output says so. The machine is shared: other jobs load the CPU, so figures vary from run
to run.
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import time

import numpy as np
from _args import positive_int

from vlink.controller.kinematics import ArmModel
from vlink.controller.perception import BallState, WorldState
from vlink.jobs import default_path
from vlink.runtime.perception import DetectorPerception, RemotePerception, RuntimePerceptionConfig
from vlink.study.config import TeleopConfig
from vlink.study.episode import run_episode
from vlink.study.perception import OraclePerception
from vlink.study.scene import sample_scene
from vlink.study.sim import SimWorld

MODEL = default_path("models/yolov2_balls.onnx")
KIND = "onnx" if MODEL.is_file() else "color"


def stats_ms(x: list[float]) -> str:
    a = 1e3 * np.asarray(x)
    return f"median {np.median(a):7.2f} ms   p99 {np.percentile(a, 99):7.2f} ms   (n={a.size})"


def bench_frames(n: int, threads: int, shadows: bool) -> float:
    cfg = TeleopConfig()
    scene = sample_scene(cfg.scene, np.random.default_rng(0), 0)
    rc = _perception_config(threads, shadows)
    perc = DetectorPerception(rc, np.random.default_rng(0))
    arm = ArmModel()
    q0 = arm.q_home if hasattr(arm, "q_home") else np.zeros(7)
    walls = []
    for k in range(n + 5):
        q = np.asarray(q0) + 0.2 * np.sin(0.1 * k)
        world = WorldState(k / 30, q, scene.obstacles, scene.others)
        t0 = time.perf_counter()
        frame, t_read = perc.read_frame(k / 30, world.q, _balls(scene.obstacles + scene.others))
        perc.analyse_frame(frame, t_read)
        if k >= 5:  # warm-up frames excluded
            walls.append(time.perf_counter() - t0)
    print(f"\n[1] perception per frame, detector={KIND}, 512x424 Kinect v2 frame")
    for key, v in perc.stats.timings.items():
        print(f"    {key:<9} {stats_ms(v[5:])}")
    print(f"    {'total':<9} {stats_ms(walls)}")
    return float(np.median(walls))


def _perception_config(threads: int, shadows: bool) -> RuntimePerceptionConfig:
    """The in-process detector perception on the simulated Kinect v2 (shadows or not)."""
    return RuntimePerceptionConfig.model_validate(
        {"detector_kind": KIND, "threads": threads, "source": {"shadows": shadows}}
    )


def _balls(balls: tuple[BallState, ...]):
    from vlink.runtime.perception import world_balls

    return world_balls(WorldState(0.0, np.zeros(7), balls))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bench_loop(episodes: int, tcp: bool, threads: int, shadows: bool) -> None:
    cfg = TeleopConfig()
    arm, world = ArmModel(), SimWorld(cfg.arm.tool_offset, cfg.arm.tool_radius_m)
    rc = _perception_config(threads, shadows)
    runs: dict[str, object] = {
        "oracle": lambda: OraclePerception(0.0, 0.05, 30.0, np.random.default_rng(0)),
        "detector, in process": lambda: DetectorPerception(rc, np.random.default_rng(0)),
    }
    proc = None
    if tcp:
        port = _free_port()
        cmd = [sys.executable, "-m", "vlink.cli", "perceive", f"transport.port={port}",
               f"perception.detector_kind={KIND}", f"perception.threads={threads}",
               f"perception.source.shadows={str(shadows).lower()}", "progress=false"]  # fmt: skip
        log = tempfile.TemporaryFile(mode="w+")
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log)
        rt = RuntimePerceptionConfig.model_validate(
            {"detector_kind": KIND, "mode": "tcp", "transport": {"port": port}}
        )
        remote = RemotePerception(rt)
        if not remote.client.wait_connected(60):  # no server: no TCP figure at all
            proc.kill()
            proc.wait()
            log.seek(0)
            tail = log.read().strip().splitlines()[-3:]
            raise SystemExit(f"vlink perceive did not answer in 60 s: {' | '.join(tail)}")
        runs["detector, TCP (2 processes)"] = lambda: remote
    print(f"\n[2] closed loop, direct operator with avoidance, {episodes} episode(s), "
          f"control 500 Hz, perception 30 Hz")  # fmt: skip
    rtf = {}
    try:
        for name, make in runs.items():
            sim_t = wall = 0.0
            outcomes, lost = [], 0
            for i in range(episodes):
                scene = sample_scene(cfg.scene, np.random.default_rng(i), i)
                perc = make()
                t0 = time.perf_counter()
                res = run_episode(cfg, scene, "direct", True, perc, name,
                                  np.random.default_rng(100 + i), world, arm, seed=i)  # fmt: skip
                wall += time.perf_counter() - t0
                sim_t += res.completion_time_s or cfg.episode.time_limit_s
                outcomes.append(res.outcome)
                lost += res.perception_dropouts or 0
            rtf[name] = sim_t / wall
            # a lost frame costs the loop nothing: an RTF with losses flatters the detector
            note = f"; {lost} frames lost: RTF not comparable" if lost else ""
            print(f"    {name:<28} RTF {rtf[name]:6.2f}x   ({sim_t:.1f} s simulated in "
                  f"{wall:.1f} s; {', '.join(outcomes)}{note})")  # fmt: skip
    finally:
        if proc is not None:
            proc.kill()
            proc.wait()
        world.close()
    base = rtf["oracle"]
    for name, v in rtf.items():
        if name != "oracle":
            print(f"    ratio oracle / {name}: {base / v:.1f}x slower with the detector")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=positive_int, default=60)
    ap.add_argument("--episodes", type=positive_int, default=2)
    ap.add_argument("--no-tcp", action="store_true")
    ap.add_argument("--no-loop", action="store_true", help="the per-frame figures only")
    ap.add_argument(
        "--threads", type=positive_int, default=1, help="onnxruntime threads of the detector"
    )
    ap.add_argument("--shadows", action="store_true", help="cast shadows in the colour image")
    args = ap.parse_args()
    note = "" if KIND == "onnx" else " (no shipped model: colour detector stands in)"
    shadows = "on" if args.shadows else "off"
    print(f"vlink runtime benchmark: {os.cpu_count()} CPUs (shared), detector={KIND}{note}, "
          f"{args.threads} onnxruntime thread(s), shadows {shadows}")  # fmt: skip
    bench_frames(args.frames, args.threads, args.shadows)
    if not args.no_loop:
        bench_loop(args.episodes, not args.no_tcp, args.threads, args.shadows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
