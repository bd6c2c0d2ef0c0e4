"""Benchmark of the studies' episode pool: episodes per second by backend, and Ray's overhead.

    .venv/bin/python benchmarks/bench_study_scaling.py [--episodes 24] [--repeats 3]
        [--time-limit 2]

Runs the same oracle episodes (the paper's scenes, direct operator with the avoidance,
``--time-limit`` seconds of simulation at most) through :func:`vlink.study.pool.run_tasks`
with 1 local worker (in this process), 2 local worker processes (a fresh pool per run, as a
study starts one) and Ray on a local instance of 2 CPUs (started once; its workers stay warm
between runs, the first run is reported apart as cold). Prints per backend the median
(and min, max) over the repeats of episodes per second, and Ray's overhead per episode:
the median extra wall time per episode against the 2-worker local pool, and the round trip
of an empty Ray task (median and p99 of 200). Every backend's episodes are checked equal.
Needs Ray (``make ray``).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from _args import positive_int

from vlink.config import load_config
from vlink.jobs import default_path
from vlink.study.config import TeleopConfig
from vlink.study.experiment import Condition
from vlink.study.pool import run_tasks
from vlink.study.store import Task


def timed_run(
    cfg: TeleopConfig, tasks: list[Task], workers: int, backend: str
) -> tuple[float, dict]:
    """Wall seconds of one pass over ``tasks``, and the results by task name."""
    got: dict = {}
    t0 = time.perf_counter()
    run_tasks(cfg, tasks, workers, lambda t, r: got.__setitem__(t.name, r.to_dict(True)),
              backend)  # type: ignore[arg-type]  # fmt: skip
    return time.perf_counter() - t0, got


def empty_round_trips(n: int = 200) -> np.ndarray:
    """Seconds of ``ray.get(f.remote())`` for a task that does nothing (warm workers)."""
    import ray

    f = ray.remote(num_cpus=1)(lambda: None)
    ray.get([f.remote() for _ in range(8)])  # warm
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        ray.get(f.remote())
        out.append(time.perf_counter() - t0)
    return np.array(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=positive_int, default=24)
    ap.add_argument("--repeats", type=positive_int, default=3)
    ap.add_argument("--time-limit", type=float, default=2.0, help="seconds of simulation")
    args = ap.parse_args()
    import ray

    from vlink.study.ray_pool import local_ray

    cfg = load_config(
        TeleopConfig, default_path("configs/sim/teleop.yaml"),
        [f"episode.time_limit_s={args.time_limit}", f"episodes={args.episodes}"],
    )  # fmt: skip
    tasks = [Task(Condition("direct", True), k) for k in range(args.episodes)]
    print(f"{args.episodes} episodes of at most {args.time_limit:g} s, {args.repeats} repeats, "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")  # fmt: skip
    t0 = time.perf_counter()
    local_ray(2)
    ray_init = time.perf_counter() - t0
    walls: dict[str, list[float]] = {
        "local, 1 worker": [],
        "local, 2 workers": [],
        "ray, 2 CPUs": [],
    }
    ref = None
    cold = None
    try:
        for rep in range(args.repeats + 1):
            for name, workers, backend in (("local, 1 worker", 1, "local"),
                                           ("local, 2 workers", 2, "local"),
                                           ("ray, 2 CPUs", 2, "ray")):  # fmt: skip
                if rep == 0 and backend == "local":
                    continue  # the first round warms Ray's workers only
                wall, got = timed_run(cfg, tasks, workers, backend)
                ref = ref or got
                assert got == ref, f"{name}: episodes differ from the others"
                if rep == 0:
                    cold = wall
                else:
                    walls[name].append(wall)
        trips = empty_round_trips()
        short = cfg.model_copy(update={"episode": cfg.episode.model_copy(
            update={"time_limit_s": 0.002})})  # fmt: skip
        startup = float(np.median([timed_run(short, tasks[:2], 2, "local")[0]
                                   for _ in range(args.repeats)]))  # fmt: skip
    finally:
        ray.shutdown()
    n = args.episodes
    print(f"ray.init (local instance, 2 CPUs): {ray_init:.1f} s; Ray's first (cold) run: "
          f"{n / cold:.2f} episodes/s")  # fmt: skip
    print(f"{'backend':<18} {'episodes/s median':>18} {'min':>7} {'max':>7}")
    rates = {}
    for name, w in walls.items():
        r = n / np.array(w)
        rates[name] = float(np.median(r))
        print(f"{name:<18} {np.median(r):>18.3f} {r.min():>7.3f} {r.max():>7.3f}")
    extra = (np.median(walls["ray, 2 CPUs"]) - np.median(walls["local, 2 workers"])) / n
    print(f"Ray's overhead per episode: {1e3 * extra:+.1f} ms of wall time against the local "
          f"2-worker pool (medians); an empty task's round trip {1e3 * np.median(trips):.2f} "
          f"ms median, {1e3 * np.percentile(trips, 99):.2f} ms p99")  # fmt: skip
    one = rates["local, 1 worker"]
    print(f"speed-up over 1 worker: local 2 workers {rates['local, 2 workers'] / one:.2f}x, "
          f"ray 2 CPUs {rates['ray, 2 CPUs'] / one:.2f}x; the local pool's start-up (2 workers, "
          f"2 one-step episodes) {startup:.1f} s, in each of its runs")  # fmt: skip


if __name__ == "__main__":
    main()
