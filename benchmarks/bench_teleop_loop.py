"""Benchmark of teleop_loop on the wall clock: the schedule a live session holds.

    .venv/bin/python benchmarks/bench_teleop_loop.py [--ticks 10000] [--rate 500]

Runs :func:`vlink.study.loop.teleop_loop` at ``--rate`` Hz on :class:`WallClock` with the
kinematic iiwa, the oracle perception (30 Hz) and the scripted ``direct`` operator driving
the tool past a ball on the paper's path (the shared controller's step, with whole-arm
protection, inside every tick), episode after episode until ``--ticks`` ticks have run.

Prints the period error (each tick's start minus the previous tick's start, minus the
period) as median and p99 [ms], the lateness (start minus schedule) median and p99 [ms],
overruns (ticks starting more than one period late) and the whole periods skipped after
them, per 10,000 scheduled ticks, and the control step's own median and p99 [ms].
Aims: p99 period error <= 0.2 ms, overruns < 0.1 % (10 per 10,000). The figures depend
on what else the machine runs: say so beside them.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from _args import positive_int

from vlink.controller.kinematics import ArmModel
from vlink.controller.perception import WorldState
from vlink.controller.shared import SharedController
from vlink.study.config import TeleopConfig
from vlink.study.loop import WallClock, teleop_loop
from vlink.study.perception import OraclePerception
from vlink.study.registry import OPERATORS
from vlink.study.robot_kinematic import KinematicRobot
from vlink.study.scene import R_TOOL_DOWN, sample_scene


class TimedController(SharedController):
    """The shared controller, timing each step with ``perf_counter``."""

    steps_s: list[float]

    def step(self, *args, **kwargs):  # type: ignore[override]
        t0 = time.perf_counter()
        res = super().step(*args, **kwargs)
        self.steps_s.append(time.perf_counter() - t0)
        return res


def run(ticks: int, rate: float, spin_s: float, seed: int = 0) -> dict[str, np.ndarray | int]:
    cfg = TeleopConfig(plot=False)
    arm = ArmModel(cfg.arm.tool_offset, tool_radius=cfg.arm.tool_radius_m)
    rng = np.random.default_rng(seed)
    lateness: list[float] = []
    steps: list[float] = []
    overruns = skipped = done = 0
    while done < ticks:
        scene = sample_scene(cfg.scene, rng)
        q0 = arm.solve_ik(scene.start, R_TOOL_DOWN)
        ctl = TimedController(arm, cfg.controller, cfg.feedback, True)
        ctl.steps_s = steps
        ctl.reset(q0, R_TOOL_DOWN)
        op = OPERATORS.make(OPERATORS.parse("direct"), cfg.operator, scene.goal, rng,
                            scene.obstacles, cfg.arm.tool_radius_m)  # fmt: skip
        perc = OraclePerception(0.0, 0.0, 30.0, rng)
        perc.reset()
        rep = teleop_loop(
            op, KinematicRobot(arm, q0), perc, ctl, WallClock(spin_s), rate,
            world=lambda t, q, sc=scene: WorldState(t, q, sc.obstacles),
            on_tick=lambda k, g=scene.goal: float(np.linalg.norm(k.p_next - g)) < 0.02,
            max_ticks=min(ticks - done, round(cfg.episode.time_limit_s * rate)),
            keep_timing=True,
        )  # fmt: skip
        done += rep.ticks + rep.skipped
        overruns += rep.overruns
        skipped += rep.skipped
        lateness.extend(rep.lateness_s)
    late = np.asarray(lateness)
    return {"lateness": late, "steps": np.asarray(steps), "overruns": overruns,
            "skipped": skipped, "ticks": done}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=positive_int, default=10000)
    ap.add_argument("--rate", type=float, default=500.0)
    ap.add_argument("--spin-ms", type=float, default=0.3,
                    help="the wall clock's busy wait before each tick [ms]")  # fmt: skip
    ap.add_argument("--realtime", type=int, default=0, metavar="PRIO",
                    help="run under SCHED_FIFO at this priority (1-99; root or "
                         "CAP_SYS_NICE), as loop.realtime_priority does in a session")  # fmt: skip
    args = ap.parse_args()
    if args.realtime:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.realtime))
    r = run(args.ticks, args.rate, args.spin_ms / 1e3)
    period = 1.0 / args.rate
    late = r["lateness"]
    # tick k starts at k*period + late[k]: the period error is the difference of lateness
    err = np.abs(np.diff(late))
    ms = 1e3
    sched = f"SCHED_FIFO {args.realtime}" if args.realtime else "ordinary scheduling"
    print(f"teleop_loop on the wall clock at {args.rate:g} Hz, {r['ticks']} ticks "
          f"({r['ticks'] * period:.1f} s), {sched}, spin {args.spin_ms:g} ms, "
          f"load average {os.getloadavg()[0]:.2f}")  # fmt: skip
    print(f"  period error  median {np.median(err) * ms:.3f} ms  p99 "
          f"{np.percentile(err, 99) * ms:.3f} ms  max {err.max() * ms:.2f} ms")  # fmt: skip
    print(f"  lateness      median {np.median(late) * ms:.3f} ms  p99 "
          f"{np.percentile(late, 99) * ms:.3f} ms")  # fmt: skip
    print(f"  overruns      {r['overruns'] * 10000 / r['ticks']:.1f} per 10,000 ticks "
          f"({100 * r['overruns'] / r['ticks']:.3f} %); periods skipped after them "
          f"{r['skipped'] * 10000 / r['ticks']:.1f} per 10,000")  # fmt: skip
    s = r["steps"]
    print(
        f"  control step  median {np.median(s) * ms:.3f} ms  p99 {np.percentile(s, 99) * ms:.3f} ms"
    )


if __name__ == "__main__":
    main()
