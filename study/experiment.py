"""The paper's experiment in simulation: conditions x randomised scenes, in parallel, and stats.

A *condition* is (operator, avoidance on/off). Episode ``i`` of a run with seed ``S`` draws
its scene from ``default_rng([S, i, 0])``, its operator noise from ``[S, i, 1]`` and its
perception noise from ``[S, i, 2]``: every condition sees the same scenes (and the same
operator noise stream), and a result depends only on (S, i, condition), never on the
number of workers or the order they finish in.

Episodes run in worker processes (``concurrent.futures`` over multiprocessing's
``forkserver``, ``spawn`` where there is none), each with its own pybullet client, Pinocchio
model and, with the detector perception, Kinect view and onnxruntime session, built once per
worker. Not ``fork``: a process that has rendered through EGL (the detector perception, a
study's Fig. 9a episode) cannot fork a working renderer, so a second detector study in one
process got frames that did not show its scenes (a still ball tracked 43 mm off instead of
1 mm), and a fresh EGL context in such a child hangs. As with any non-fork pool, a script
calling this with ``workers > 1`` keeps its own work under ``if __name__ == "__main__":``.

Statistics per condition: success rate and collision rate with Wilson 95 % intervals
(scipy's ``binomtest``); completion time (successful episodes) as the mean with a Student-t
95 % interval; and the relative change of completion time with vs without the avoidance,
per operator, over the scenes where both succeeded: mean(T_with) / mean(T_without) − 1 with
scipy's paired BCa bootstrap 95 % interval (2000 resamples, seeded). The paper reports
−8.64 % (46.27 s vs 50.64 s).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass

import numpy as np
from scipy import stats

from vlink.controller.kinematics import ArmModel
from vlink.errors import ConfigError
from vlink.jobs import worker_pool
from vlink.study.config import TeleopConfig
from vlink.study.episode import EpisodeResult, run_episode
from vlink.study.perception import make_perception
from vlink.study.scene import draw_scene
from vlink.study.sim import SimWorld


@dataclass(frozen=True)
class Condition:
    """One experimental condition."""

    operator: str
    avoidance: bool

    @property
    def label(self) -> str:
        return f"{self.operator}/{'with' if self.avoidance else 'without'} avoidance"


def episode_rng(seed: int, index: int, stream: int) -> np.random.Generator:
    """The generator of one episode's stream (0 scene, 1 operator, 2 perception)."""
    return np.random.default_rng([seed, index, stream])


class EpisodeRunner:
    """Runs episodes of one config in this process (one pybullet client, one arm model)."""

    def __init__(self, cfg: TeleopConfig, perception: str) -> None:
        self.cfg, self.perception = cfg, perception
        self.arm = ArmModel(cfg.arm.tool_offset, tool_radius=cfg.arm.tool_radius_m)
        self.world = SimWorld(cfg.arm.tool_offset, cfg.arm.tool_radius_m)

    def __call__(
        self, cond: Condition, seed: int, index: int, record_every: int = 0
    ) -> EpisodeResult:
        scene = draw_scene(self.cfg, episode_rng(seed, index, 0), index, self.arm)
        perc = make_perception(self.perception, self.cfg.perception, episode_rng(seed, index, 2))
        return run_episode(
            self.cfg, scene, cond.operator, cond.avoidance, perc, self.perception,
            episode_rng(seed, index, 1), self.world, self.arm, seed, record_every,
        )  # fmt: skip

    def close(self) -> None:
        self.world.close()


_RUNNER: EpisodeRunner | None = None


def _init_worker(cfg_data: dict, perception: str) -> None:
    global _RUNNER
    _RUNNER = EpisodeRunner(TeleopConfig.model_validate(cfg_data), perception)


def _run_task(task: tuple[Condition, int, int, int]) -> EpisodeResult:
    cond, seed, index, record_every = task
    assert _RUNNER is not None, "worker not initialised"
    return _RUNNER(cond, seed, index, record_every)


def run_conditions(
    cfg: TeleopConfig,
    conditions: Sequence[Condition],
    episodes: int,
    seed: int,
    perception: str = "oracle",
    workers: int = 1,
    record_first: int = 3,
    record_every: int = 10,
    progress: Callable[[int], None] | None = None,
) -> list[EpisodeResult]:
    """Every condition on episodes ``0..episodes-1``; results ordered by (episode, condition).

    Args:
        workers: processes (1: in this process).
        record_first: keep the trajectories of the first n episodes (for plots).
        progress: called with the number of episodes just finished.
    """
    tasks = [
        (c, seed, i, record_every if i < record_first else 0)
        for i in range(episodes)
        for c in conditions
    ]
    if workers <= 1:
        runner = EpisodeRunner(cfg, perception)
        out = []
        try:
            for task in tasks:
                out.append(runner(*task))
                if progress:
                    progress(1)
        finally:
            runner.close()
        return out
    init = (cfg.model_dump(mode="json"), perception)
    out = []
    try:
        with worker_pool(workers, _init_worker, init) as pool:
            for res in pool.map(_run_task, tasks, chunksize=2):
                out.append(res)
                if progress:
                    progress(1)
    except BrokenProcessPool as e:
        raise ConfigError(
            "episode worker processes died (killed, out of memory, or started from a script "
            "without `if __name__ == '__main__':` round its work; workers=1 runs in this "
            "process)"
        ) from e
    return out


# -- statistics ---------------------------------------------------------------------------
def wilson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a proportion k/n (scipy's ``binomtest(k, n).proportion_ci``);
    (0, 1) without trials."""
    if n == 0:
        return (0.0, 1.0)
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    return (float(ci.low), float(ci.high))


def mean_ci(x: Sequence[float]) -> tuple[float | None, float | None, float | None]:
    """Mean and Student-t 95 % interval (None when empty; the interval needs n ≥ 2)."""
    a = np.asarray(x, dtype=float)
    if a.size == 0:
        return None, None, None
    m = float(a.mean())
    if a.size < 2:
        return m, None, None
    h = float(stats.t.ppf(0.975, a.size - 1) * a.std(ddof=1) / np.sqrt(a.size))
    return m, m - h, m + h


def summarize(results: Sequence[EpisodeResult], conditions: Sequence[Condition]) -> list[dict]:
    """One row per condition: counts, rates with intervals, completion time, distances."""
    rows = []
    for c in conditions:
        rs = [r for r in results if r.operator == c.operator and r.avoidance == c.avoidance]
        n = len(rs)
        ks, kc = sum(r.success for r in rs), sum(r.collided for r in rs)
        t_mean, t_lo, t_hi = mean_ci([r.completion_time_s for r in rs if r.success])
        rows.append(
            {
                "condition": c.label, "operator": c.operator, "avoidance": c.avoidance,
                "episodes": n, "successes": ks, "success_rate": ks / n if n else 0.0,
                "success_ci95": wilson(ks, n), "collisions": kc,
                "collision_rate": kc / n if n else 0.0, "collision_ci95": wilson(kc, n),
                "completion_time_mean_s": t_mean, "completion_time_ci95_s": (t_lo, t_hi),
                "min_link_obstacle_m": min((r.min_link_obstacle_m for r in rs), default=None),
                "min_tool_obstacle_m": min((r.min_tool_obstacle_m for r in rs), default=None),
                "mean_active_time_s": float(np.mean([r.active_time_s for r in rs])) if rs else 0,
                "peak_force_n": max((r.peak_force_n for r in rs), default=0.0),
                **perception_row(rs),
            }
        )  # fmt: skip
    return rows


def perception_row(rs: Sequence[EpisodeResult]) -> dict:
    """Per-condition perception figures (detector runs): frames and dropouts per episode,
    localisation error [mm] (mean over episodes of each episode's mean), missed frames, and
    frames with the obstacle's centre outside the image (not scored)."""
    fs = [r for r in rs if r.perception_frames is not None]
    if not fs:
        return {}
    errs = [r.perception_error_mm for r in fs if r.perception_error_mm is not None]
    return {
        "perception_frames_per_episode": float(np.mean([r.perception_frames for r in fs])),
        "perception_dropouts_per_episode": float(np.mean([r.perception_dropouts for r in fs])),
        "perception_error_mean_mm": float(np.mean(errs)) if errs else None,
        "perception_missed_per_episode": float(np.mean([r.perception_missed for r in fs])),
        "perception_out_of_view_per_episode": float(
            np.mean([r.perception_out_of_view or 0 for r in fs])
        ),
    }


def relative_change(
    results: Sequence[EpisodeResult], with_: Condition, without: Condition, seed: int = 0
) -> dict:
    """mean(T_with)/mean(T_without) − 1 over episodes where both succeeded, paired bootstrap CI."""

    def times(c: Condition) -> dict[int, float]:
        return {
            r.index: r.completion_time_s
            for r in results
            if r.operator == c.operator and r.avoidance == c.avoidance and r.success
        }

    tw, to = times(with_), times(without)
    idx = sorted(set(tw) & set(to))
    out = {"with": with_.label, "without": without.label, "paired_episodes": len(idx)}
    if not idx:
        return out | {"relative_change": None, "ci95": (None, None)}
    a, b = np.array([tw[i] for i in idx]), np.array([to[i] for i in idx])
    rel = float(a.mean() / b.mean() - 1.0)
    lo, hi = ratio_ci(a, b, np.random.default_rng([seed, 99]))
    return out | {
        "relative_change": rel, "ci95": (float(lo), float(hi)),
        "mean_with_s": float(a.mean()), "mean_without_s": float(b.mean()),
    }  # fmt: skip


def ratio_ci(
    a: np.ndarray, b: np.ndarray, rng: np.random.Generator, n_resamples: int = 2000
) -> tuple[float, float]:
    """95 % interval of mean(a) / mean(b) − 1 over paired samples: scipy's paired bootstrap,
    bias-corrected and accelerated (BCa). Where every resample gives the same ratio (too
    few pairs, or a constant one) the interval is that ratio."""
    rel = float(a.mean() / b.mean() - 1.0)
    if len(a) < 3 or np.ptp(a / b) < 1e-12 * max(1.0, abs(rel)):
        return rel, rel
    res = stats.bootstrap(
        (a, b), lambda x, y, axis=-1: x.mean(axis=axis) / y.mean(axis=axis) - 1.0,
        paired=True, vectorized=True, n_resamples=n_resamples, method="BCa", random_state=rng,
    )  # fmt: skip
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    if not (np.isfinite(lo) and np.isfinite(hi)):  # a degenerate resampling distribution
        return rel, rel
    return lo, hi


def report_markdown(rows: list[dict], changes: list[dict], title: str) -> str:
    """The experiment's table (Markdown) as printed and written to report.md."""

    def ci(v: tuple) -> str:
        return "n/a" if v[0] is None else f"[{v[0]:.3g}, {v[1]:.3g}]"

    head = ("| condition | episodes | success | collisions | "
            "completion time [s] mean (95 % CI) | min link-ball [m] |")  # fmt: skip
    lines = [f"# {title}", "", head, "|---|---|---|---|---|---|"]
    for r in rows:
        t = r["completion_time_mean_s"]
        ts = "n/a" if t is None else f"{t:.2f} {ci(r['completion_time_ci95_s'])}"
        lines.append(
            f"| {r['condition']} | {r['episodes']} | {100 * r['success_rate']:.1f} % "
            f"{ci(tuple(100 * x for x in r['success_ci95']))} | {r['collisions']} "
            f"({100 * r['collision_rate']:.1f} %) | {ts} | {r['min_link_obstacle_m']:.4f} |"
        )
    if not changes:  # one condition, or no operator run both ways: no table to fill
        lines += ["", "No with-vs-without comparison: that needs an operator run both with and "
                  "without the avoidance."]  # fmt: skip
    else:
        lines += ["", "| with | vs without | paired episodes | completion time change (95 % CI) |",
                  "|---|---|---|---|"]  # fmt: skip
    for c in changes:
        rc = c["relative_change"]
        txt = "n/a" if rc is None else f"{100 * rc:+.2f} % {ci(tuple(100 * x for x in c['ci95']))}"
        lines.append(f"| {c['with']} | {c['without']} | {c['paired_episodes']} | {txt} |")
    lines += ["", "Paper (8 operators, real robot): -8.64 % completion time with the "
              "algorithm (46.27 s vs 50.64 s), no collisions with it."]  # fmt: skip
    return "\n".join(lines) + "\n"
