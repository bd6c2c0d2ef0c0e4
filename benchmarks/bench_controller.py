"""Benchmark of vlink.controller: the control step and whole episodes (oracle perception).

    .venv/bin/python benchmarks/bench_controller.py [--steps 4000] [--episodes 10]

Prints, for the controller step in free mode (eq. 1) and shared mode (eq. 5, one chain):
median and p99 of the wall time and of the thread's CPU time (the CPU time excludes the
moments the OS gives the core to another process, which dominate p99 on a loaded machine);
then episodes per second of the pybullet teleoperation episode in one process, and the
ratio of simulated to wall time. Aim: p99 <= 0.5 ms per step in Python.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _args import positive_int

from vlink.controller.config import ControllerConfig
from vlink.controller.kinematics import ArmModel
from vlink.controller.perception import ObstacleEstimate
from vlink.controller.shared import SharedController
from vlink.study.config import TeleopConfig
from vlink.study.episode import R_TOOL_DOWN
from vlink.study.experiment import Condition, EpisodeRunner

START, GOAL = np.array([0.41, -0.41, 0.45]), np.array([0.56, 0.15, 0.45])
MID = 0.5 * (START + GOAL)
#: one ball on the path; four: that one, one above the wrist's route, one beside the path
#: towards the base, one beyond the goal side
SCENES = {
    "1 obstacle": [MID + np.array([0.03, 0.0, 0.0])],
    "4 obstacles": [MID + np.array([0.03, 0.0, 0.0]), MID + np.array([-0.05, 0.0, 0.30]),
                    MID + np.array([-0.25, 0.05, 0.05]), GOAL + np.array([0.1, 0.2, 0.15])],
}  # fmt: skip


def bench_steps(
    n: int, centers: list[np.ndarray] | None = None, whole_arm: bool = True
) -> dict[str, dict[str, np.ndarray]]:
    """Drive the tool past the obstacles; time every step, split by mode (``protected``
    where the whole-arm filter changed the command)."""
    arm = ArmModel()
    start, goal = START, GOAL
    centers = SCENES["1 obstacle"] if centers is None else centers
    dt = 1 / 500
    out: dict[str, dict[str, list[float]]] = {}
    done = 0
    while done < n:
        q = arm.solve_ik(start, R_TOOL_DOWN)
        ctl = SharedController(arm, ControllerConfig(whole_arm={"enabled": whole_arm}))
        ctl.reset(q, R_TOOL_DOWN)
        est = [ObstacleEstimate(c, 0.06, 0.0, track_id=i) for i, c in enumerate(centers)]
        for k in range(3000):
            p, _ = arm.tool_pose(q)
            e = goal - p
            dist = np.linalg.norm(e)
            v = np.r_[e / dist * min(0.15, 1.5 * dist), 0, 0, 0]
            c0 = time.thread_time()
            w0 = time.perf_counter()
            res = ctl.step(q, v, k * dt, est, dt)
            w1 = time.perf_counter()
            c1 = time.thread_time()
            mode = res.mode + (" protected" if res.protected else "")
            d = out.setdefault(mode, {"wall": [], "cpu": []})
            d["wall"].append(w1 - w0)
            d["cpu"].append(c1 - c0)
            q = q + res.qdot * dt
            done += 1
            if dist < 0.01 or done >= n:  # exactly n timed steps over whole or part approaches
                break
    return {m: {k: np.array(v) * 1e3 for k, v in d.items()} for m, d in out.items()}


def bench_episodes(n: int) -> dict[str, tuple[float, float]]:
    """Episodes per second and simulated/wall ratio, per condition, in this process."""
    cfg = TeleopConfig(plot=False)
    runner = EpisodeRunner(cfg, "oracle")
    out = {}
    try:
        for cond in (Condition("direct", True), Condition("direct", False)):
            t0, sim = time.perf_counter(), 0.0
            for i in range(n):
                r = runner(cond, 0, i)
                sim += r.completion_time_s or cfg.episode.time_limit_s
            wall = time.perf_counter() - t0
            out[cond.label] = (n / wall, sim / wall)
    finally:
        runner.close()
    return out


def bench_projection(T: float = 12.0) -> dict[str, tuple[float, float, float]]:
    """docs/design.md's prototype: 15 cm/s, 3 cm off the ball's centre, 12 s, per weighting.

    Returns label -> (distance to the goal at the end [m], max orientation error [deg],
    min tool-centre distance [m]).
    """
    arm = ArmModel()
    start, goal = np.array([0.41, -0.41, 0.45]), np.array([0.56, 0.15, 0.45])
    line = (goal - start) / np.linalg.norm(goal - start)
    c = 0.5 * (start + goal) + 0.03 * np.cross([0.0, 0.0, 1.0], line)
    variants = {
        "plain (w_v=1, joint metric, tip only)": dict(
            virtual_weight=1.0, arm_metric="joint", hold_orientation=False, bias_ratio=0.0
        ),
        "plain + orientation stacked": dict(virtual_weight=1.0, arm_metric="joint", bias_ratio=0.0),
        "weighted w_v=1e-3, joint metric, tip only": dict(
            arm_metric="joint", hold_orientation=False, bias_ratio=0.0
        ),
        "weighted w_v=1e-3, joint metric": dict(arm_metric="joint", bias_ratio=0.0),
        "weighted w_v=1e-3, cartesian metric (default)": dict(bias_ratio=0.0),
        "default + head-on bias": {},
    }
    dt, out = 1 / 500, {}
    for label, kw in variants.items():
        q = arm.solve_ik(start, R_TOOL_DOWN)
        ctl = SharedController(arm, ControllerConfig(**kw))
        ctl.reset(q, R_TOOL_DOWN)
        est = [ObstacleEstimate(c, 0.06, 0.0)]
        ori, dmin = 0.0, np.inf
        for k in range(round(T / dt)):
            p, _ = arm.tool_pose(q)
            e = goal - p
            dist = np.linalg.norm(e)
            v = np.r_[e / dist * min(0.15, 1.5 * dist), 0, 0, 0] if dist > 1e-6 else np.zeros(6)
            res = ctl.step(q, v, k * dt, est, dt)
            ori, dmin = max(ori, res.ori_err_rad), min(dmin, np.linalg.norm(p - c))
            q = q + res.qdot * dt
        p, _ = arm.tool_pose(q)
        out[label] = (float(np.linalg.norm(goal - p)), float(np.degrees(ori)), float(dmin))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=positive_int, default=4000)
    ap.add_argument("--episodes", type=positive_int, default=10)
    args = ap.parse_args()
    print("controller step [ms] (machine shared with other jobs: p99 of wall time suffers)")
    medians = {}
    for scene, centers in SCENES.items():
        for whole_arm in (False, True):
            res = bench_steps(args.steps, centers, whole_arm)
            label = f"{scene}, whole-arm {'on' if whole_arm else 'off'}"
            allw = np.concatenate([d["wall"] for d in res.values()])
            allc = np.concatenate([d["cpu"] for d in res.values()])
            medians[label] = np.median(allc)
            print(f"  {label}: all steps n={allw.size} wall median {np.median(allw):.3f} p99 "
                  f"{np.percentile(allw, 99):.3f} | cpu median {np.median(allc):.3f} p99 "
                  f"{np.percentile(allc, 99):.3f}")  # fmt: skip
            for mode, d in sorted(res.items()):
                w, c = d["wall"], d["cpu"]
                print(f"    {mode:<17} n={w.size:5d}  wall median {np.median(w):.3f} p99 "
                      f"{np.percentile(w, 99):.3f} | cpu median {np.median(c):.3f} p99 "
                      f"{np.percentile(c, 99):.3f}")  # fmt: skip
        on, off = medians[f"{scene}, whole-arm on"], medians[f"{scene}, whole-arm off"]
        print(f"  {scene}: whole-arm on / off median cpu ratio: {on / off:.2f}")
    print("projection (docs/design.md prototype: 15 cm/s, 3 cm off centre, 12 s)")
    for label, (miss, ori, dmin) in bench_projection().items():
        print(f"  {label:<46} {miss:.3f} m from the goal, max orientation error "
              f"{ori:.2f} deg, min tool-centre {dmin:.4f} m")  # fmt: skip
    print("episodes (pybullet, 500 Hz, oracle perception, one process)")
    for label, (eps, rt) in bench_episodes(args.episodes).items():
        print(f"  {label:<30} {eps:.2f} episodes/s, {rt:.1f}x real time")


if __name__ == "__main__":
    main()
