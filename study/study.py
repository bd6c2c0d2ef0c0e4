"""A study = conditions x episodes, run, summarised and written: what both jobs do.

Outputs in ``out/``: ``summary.json`` (``episodes``: one object per episode with at least
operator, avoidance, perception, seed, index, success, collided, completion_time_s,
min_tool_obstacle_m, min_link_obstacle_m; ``conditions``: per-condition statistics;
``relative_change``: completion time with vs without avoidance), ``report.md`` (the
table), ``config.yaml`` (the resolved config), ``top_view.png`` (Fig. 9a-style paths on
the first scene) and ``completion_times.png``; ``study.json`` and ``episodes/``, one file
per finished episode, from which a stopped study resumes and a sharded one is merged
(:mod:`vlink.study.store`, :mod:`vlink.study.merge`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

import vlink
from vlink.controller.clearance import Balls, clearances
from vlink.controller.kinematics import ArmModel
from vlink.errors import ConfigError
from vlink.io import ensure_writable_dir, hold_folder, write_json, write_text
from vlink.jobs import check_job_output
from vlink.study.config import SceneConfig, TeleopConfig
from vlink.study.episode import R_TOOL_DOWN, EpisodeResult
from vlink.study.experiment import Condition, relative_change, report_markdown, summarize
from vlink.study.plots import plot_completion_times, plot_top_view
from vlink.study.pool import Backend, run_tasks
from vlink.study.safety import safety_markdown, safety_rows
from vlink.study.scene import obstacle_center, overlap_risk, range_grid, scene_from_spec
from vlink.study.sim import SimWorld
from vlink.study.store import (
    EPISODES,
    MANIFEST,
    Task,
    manifest,
    open_study,
    plan_tasks,
    read_episodes,
    write_episode,
)


@dataclass
class StudyResult:
    """What a study produced: episodes, per-condition rows, changes, and the files;
    ``complete`` is False for one shard of a study (no summary written: merge the shards)."""

    episodes: list[EpisodeResult]
    rows: list[dict]
    changes: list[dict]
    report: str
    outputs: dict[str, Path]
    complete: bool = True


def default_workers() -> int:
    """Worker processes when the config says 0: the machine's cores, at most 8."""
    return max(1, min(8, os.cpu_count() or 1))


def check_reachable(cfg: TeleopConfig) -> None:
    """ConfigError, before any work, where the arm cannot hold its tool pointing down at
    ``scene.start`` (every episode starts there, by inverse kinematics) or at one of
    ``scene.goals`` (the controller holds the start's orientation, so a goal the tool cannot
    reach pointing down is never reached: its episodes had run to the time limit), and where
    an obstacle drawn from the scene's ranges can touch the tool at the start or a goal."""
    if cfg.scenes:
        check_scenes(cfg)
        return
    if cfg.scene.kind == "clutter":  # the sampler draws reachable starts and clear balls
        return
    arm = ArmModel(cfg.arm.tool_offset, tool_radius=cfg.arm.tool_radius_m)
    tool = f"with the tool pointing down (arm.tool_offset={list(cfg.arm.tool_offset)})"
    try:
        q_start = arm.solve_ik(np.asarray(cfg.scene.start, dtype=np.float64), R_TOOL_DOWN)
    except ValueError:
        raise ConfigError(
            f"scene.start={list(cfg.scene.start)} is out of the arm's reach {tool}"
        ) from None
    q_goals = {}
    for name, goal in cfg.scene.goals.items():
        try:
            q_goals[name] = arm.solve_ik(np.asarray(goal, dtype=np.float64), R_TOOL_DOWN,
                                         q0=q_start)  # fmt: skip
        except ValueError:
            raise ConfigError(
                f"scene.goals.{name}={list(goal)} is out of the arm's reach {tool}"
            ) from None
    where = overlap_risk(cfg.scene, cfg.arm.tool_radius_m)
    where = where or arm_overlap_risk(cfg.scene, arm, q_start, q_goals)
    if where:
        # such an episode started in the ball (a collision at t = 0), or could not end
        sc = cfg.scene
        raise ConfigError(
            f"an obstacle of scene.obstacle_along={list(sc.obstacle_along)}, "
            f"obstacle_lateral={list(sc.obstacle_lateral)}, "
            f"obstacle_vertical={list(sc.obstacle_vertical)} and "
            f"obstacle_radius_m={list(sc.obstacle_radius_m)} can touch the tool at {where} "
            f"(tool radius arm.tool_radius_m={cfg.arm.tool_radius_m:g}): narrow the ranges"
        )


def arm_overlap_risk(
    cfg: SceneConfig, arm: ArmModel, q_start: np.ndarray, q_goals: dict[str, np.ndarray], n: int = 7
) -> str | None:
    """Where an obstacle drawn from ``cfg``'s ranges can touch a link of the arm (its
    enclosing capsules) at the start or at a goal's pose, as in :func:`overlap_risk`."""
    grid = range_grid(cfg, n)
    start = np.asarray(cfg.start, dtype=np.float64)
    for name in sorted(cfg.goals):
        goal = np.asarray(cfg.goals[name], dtype=np.float64)
        c = obstacle_center(start, goal, *grid).reshape(-1, 3)
        balls = Balls(c, grid[3].reshape(-1), np.zeros_like(c), np.zeros(len(c)))
        for where, q in (("the start", q_start), (f"goal {name}", q_goals[name])):
            _, _, _, oMi, _ = arm.joint_kinematics(q)
            if (clearances(arm.capsules, oMi, balls).distance <= 0).any():
                return f"{where} (a link of the arm)"
    return None


def check_scenes(cfg: TeleopConfig) -> None:
    """ConfigError naming the scene's index, before any episode: a start or goal the tool
    cannot reach pointing down, or a link (pybullet's exact geometry) touching a ball at the
    start."""
    arm = ArmModel(cfg.arm.tool_offset, tool_radius=cfg.arm.tool_radius_m)
    with SimWorld(cfg.arm.tool_offset, cfg.arm.tool_radius_m) as world:
        for i, spec in enumerate(cfg.scenes):
            scene = scene_from_spec(spec, i)
            label = f"scene {i}" + (f" ({spec.name})" if spec.name else "")
            try:
                q = arm.solve_ik(scene.start, R_TOOL_DOWN)
            except ValueError:
                raise ConfigError(f"{label}: start {list(spec.start)} is out of the arm's "
                                  "reach with the tool pointing down") from None  # fmt: skip
            try:
                arm.solve_ik(scene.goal, R_TOOL_DOWN, q0=q)
            except ValueError:
                raise ConfigError(f"{label}: goal {list(spec.goal)} is out of the arm's "
                                  "reach with the tool pointing down") from None  # fmt: skip
            world.set_obstacles(scene.obstacles)
            world.set_q(q)
            dist, link, _ = world.closest(0.05)
            if dist <= 0.0:
                raise ConfigError(
                    f"{label}: {world.link_name(link)} touches an obstacle at the start "
                    f"({1000 * dist:.0f} mm): move the ball or the start"
                )


def study_workers(cfg: TeleopConfig, backend: str = "local") -> int:
    """Worker processes of a study: ``cfg.workers``, 0 for one per core; one where the
    detector runs in a ``vlink perceive`` process over TCP, which serves one controller
    process (a second would share its scene slot, tracker and estimates), and a
    ConfigError where more are asked for, or Ray's workers."""
    tcp = cfg.perception_kind == "detector" and cfg.perception.detector.mode == "tcp"
    if not tcp:
        return cfg.workers or default_workers()
    if backend == "ray":
        raise ConfigError(
            "--backend ray runs episodes in many processes, but perception.detector.mode=tcp "
            "serves one controller process: run it with the local backend"
        )
    if cfg.workers > 1:
        raise ConfigError(
            f"workers={cfg.workers}, but perception.detector.mode=tcp serves one controller "
            "process: give workers=1 (or 0)"
        )
    return 1


def run_study(
    cfg: TeleopConfig,
    conditions: list[Condition],
    out: str | os.PathLike[str],
    title: str,
    show_progress: bool = True,
    *,
    shard: tuple[int, int] = (0, 1),
    backend: Backend = "local",
    address: str | None = None,
) -> StudyResult:
    """Run every condition on ``cfg.episodes`` scenes and write the outputs (module docstring).

    ``shard=(i, n)`` runs the scenes with ``index % n == i`` only and writes their episodes,
    for :func:`vlink.study.merge.merge_studies` to assemble. A folder holding episodes of
    the same study (its manifest, :mod:`vlink.study.store`) resumes: they are kept, the others
    run. ``backend`` and ``address``: :func:`vlink.study.pool.run_tasks`.
    """
    check_reachable(cfg)
    workers = study_workers(cfg, backend)
    if not (shard[1] >= 1 and 0 <= shard[0] < shard[1]):
        raise ConfigError(f"--shard {shard[0]}/{shard[1]}: need 0 <= i < n")
    check_job_output(out, TeleopConfig)
    out = ensure_writable_dir(out)
    # a second study into this folder is refused (their files had interleaved: one's
    # summary.json beside the other's plots)
    with hold_folder(out, "vlink run or experiment"):
        return _run_study(cfg, conditions, out, title, show_progress, workers, shard, backend,
                          address)  # fmt: skip


def _run_study(
    cfg: TeleopConfig,
    conditions: list[Condition],
    out: Path,
    title: str,
    show_progress: bool,
    workers: int,
    shard: tuple[int, int],
    backend: Backend,
    address: str | None,
) -> StudyResult:
    ran = {  # the saved config says which conditions ran, whatever the job was given
        "operators": tuple(dict.fromkeys(c.operator for c in conditions)),
        "avoidance": tuple(dict.fromkeys(c.avoidance for c in conditions)),
    }
    saved = cfg.model_copy(update=ran)
    tasks = plan_tasks(cfg, conditions, shard)
    _, have = open_study(out, manifest(saved, conditions, shard, title))
    saved.save(out / "config.yaml")
    todo = [t for t in tasks if t.name not in have]
    desc = "episodes" if shard[1] == 1 else f"episodes of shard {shard[0]}/{shard[1]}"
    with tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc=desc, unit="ep",
              disable=not show_progress, smoothing=0.05) as bar:  # fmt: skip

        def done(task: Task, result: EpisodeResult) -> None:
            write_episode(out, task, result)
            bar.update()

        run_tasks(cfg, todo, min(workers, len(todo)), done, backend, address)
    episodes = read_episodes(out, [t for t in tasks if not t.extra])
    if shard[1] > 1:  # a part: the merge writes the summary
        rows = summarize(episodes, conditions)
        outputs = {"config": out / "config.yaml", "manifest": out / MANIFEST,
                   "episodes": out / EPISODES}  # fmt: skip
        return StudyResult(episodes, rows, [], "", outputs, complete=False)
    extra = read_episodes(out, [t for t in tasks if t.extra])
    return write_study(saved, conditions, episodes, extra, out, title)


def write_study(
    cfg: TeleopConfig,
    conditions: Sequence[Condition],
    episodes: list[EpisodeResult],
    extra: list[EpisodeResult],
    out: Path,
    title: str,
) -> StudyResult:
    """Write the study's summary.json, report.md and plots from its episodes, ordered by
    (scene, condition); ``extra``: Fig. 9a's other condition on scene 0 (plotted only)."""
    conditions = list(conditions)
    rows = summarize(episodes, conditions)
    changes = []
    for op in dict.fromkeys(c.operator for c in conditions):
        w, wo = Condition(op, True), Condition(op, False)
        if w in conditions and wo in conditions:
            changes.append(relative_change(episodes, w, wo, cfg.seed))
    if Condition("direct", True) in conditions and Condition("careful", False) in conditions:
        changes.append(
            relative_change(episodes, Condition("direct", True), Condition("careful", False))
        )
    safety = safety_rows(episodes)
    report = report_markdown(rows, changes, title) + safety_markdown(safety)
    outputs = {"summary": out / "summary.json", "report": out / "report.md",
               "config": out / "config.yaml"}  # fmt: skip
    write_json(
        outputs["summary"],
        {
            "vlink_version": vlink.__version__, "perception": cfg.perception_kind,
            "seed": cfg.seed, "threshold_m": cfg.controller.threshold_m,
            "episodes": [e.to_dict() for e in episodes], "conditions": rows,
            "relative_change": changes, "whole_arm_safety": safety,
        },
    )  # fmt: skip
    write_text(outputs["report"], report)
    if cfg.plot:
        first = [e for e in episodes if e.index == 0] + list(extra)
        outputs["top_view"] = out / "top_view.png"
        plot_top_view(first, cfg.controller.threshold_m, outputs["top_view"])
        outputs["completion_times"] = out / "completion_times.png"
        plot_completion_times(episodes, outputs["completion_times"])
    return StudyResult(episodes, rows, changes, report, outputs)


def headline(result: StudyResult) -> dict[str, object]:
    """Headline numbers for :func:`vlink.jobs.print_summary`."""
    h: dict[str, object] = {}
    for r in result.rows:
        t = r["completion_time_mean_s"]
        h[r["condition"]] = (
            f"success {100 * r['success_rate']:.1f} %, collisions {r['collisions']}/"
            f"{r['episodes']}, time {'n/a' if t is None else f'{t:.2f} s'}"
        )
    for c in result.changes:
        rc = c["relative_change"]
        key = f"time change {c['with'].split(' ')[0]} vs {c['without'].split(' ')[0]}"
        h[key] = "n/a" if rc is None else f"{100 * rc:+.2f} %"
    return h
