"""Figures of the experiment (matplotlib, Agg backend, written atomically).

:func:`plot_top_view` is the paper's Fig. 9a: the obstacle (blue circle), the threshold
sphere's section (dashed circle of radius d), start, goal and the tool's paths seen from
above, with the avoidance (green) and without (magenta); a moving obstacle is drawn at its
start and at the end of the episodes, with its path. :func:`plot_completion_times`
shows completion times per condition.
"""

from __future__ import annotations

import io
import os
from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from vlink.controller.episode import EpisodeResult
from vlink.data.workspace import BALL_COLORS
from vlink.io import write_bytes

_COLOURS = {("direct", True): "tab:green", ("direct", False): "magenta",
            ("careful", True): "tab:olive", ("careful", False): "tab:purple"}  # fmt: skip


def _save(fig: plt.Figure, path: str | os.PathLike[str]) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    write_bytes(path, buf.getvalue())


def plot_top_view(
    episodes: Sequence[EpisodeResult], threshold_m: float, path: str | os.PathLike[str]
) -> None:
    """Top view (x right, y up) of episodes on one scene; their trajectories must be recorded."""
    _save(top_view_figure(episodes, threshold_m), path)


def top_view_figure(episodes: Sequence[EpisodeResult], threshold_m: float) -> plt.Figure:
    """The figure of :func:`plot_top_view` (the caller saves or closes it).

    A moving obstacle (``obstacle_velocity_mps`` not zero) is drawn where it starts (faint)
    and where it is when the last of the episodes ends (solid), with an arrow along its
    straight path; each has its threshold circle of radius d.
    """
    if not episodes:
        raise ValueError("no episodes to plot")
    ref = episodes[0]
    fig, ax = plt.subplots(figsize=(6, 6))
    if ref.obstacle_center_m:
        _draw_obstacle(ax, ref, _end_time_s(episodes), threshold_m)
    ax.plot(*ref.start_xyz[:2], "ks", label="start")
    goal_rgb = BALL_COLORS.get(ref.goal, (0.85, 0.08, 0.08))
    ax.plot(*ref.goal_xyz[:2], "o", color=goal_rgb, mec="k", ms=10, label=f"goal ({ref.goal})")
    for ep in episodes:
        tr = np.asarray(ep.trajectory)
        if tr.size == 0:
            continue
        col = _COLOURS.get((ep.operator, ep.avoidance), "k")
        lab = f"{ep.operator}, {'with' if ep.avoidance else 'without'} avoidance"
        lab += " (collided)" if ep.collided else ""
        ax.plot(tr[:, 1], tr[:, 2], color=col, lw=2, label=lab)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (world = robot base)")
    ax.set_ylabel("y [m]")
    ax.set_title(f"episode {ref.index}: top view of the tool's path")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    ax.grid(alpha=0.3)
    return fig


def _end_time_s(episodes: Sequence[EpisodeResult]) -> float:
    """The time [s] of the last recorded trajectory point over ``episodes`` (0 if none)."""
    return max((float(ep.trajectory[-1][0]) for ep in episodes if ep.trajectory), default=0.0)


def _draw_obstacle(ax: plt.Axes, ref: EpisodeResult, t_end_s: float, d: float) -> None:
    """The obstacle and its threshold circle; a moving one at t = 0 and at ``t_end_s``."""
    c0 = np.asarray(ref.obstacle_center_m, dtype=np.float64)
    v = np.asarray(ref.obstacle_velocity_mps or np.zeros(3), dtype=np.float64)
    r = ref.obstacle_radius_m
    moving = bool(np.any(v[:2] != 0)) and t_end_s > 0
    label = "obstacle"
    if moving:
        speed = float(np.linalg.norm(v))
        ax.add_patch(plt.Circle(tuple(c0[:2]), r, color="tab:blue", alpha=0.2,
                                label="obstacle at t = 0"))  # fmt: skip
        ax.add_patch(plt.Circle(tuple(c0[:2]), d, fill=False, ls=":", color="tab:blue", alpha=0.5))
        c1 = c0 + v * t_end_s
        ax.annotate("", xy=tuple(c1[:2]), xytext=tuple(c0[:2]),
                    arrowprops={"arrowstyle": "->", "color": "tab:blue"})  # fmt: skip
        label = f"obstacle at t = {t_end_s:.1f} s ({speed:.2f} m/s)"
        c0 = c1
    ax.add_patch(plt.Circle(tuple(c0[:2]), r, color="tab:blue", alpha=0.6, label=label))
    ax.add_patch(plt.Circle(tuple(c0[:2]), d, fill=False, ls="--", color="tab:blue",
                            label=f"threshold d = {d:.3f} m"))  # fmt: skip


def plot_completion_times(episodes: Sequence[EpisodeResult], path: str | os.PathLike[str]) -> None:
    """Box plot of completion times [s] of successful episodes per condition."""
    conds = sorted({(e.operator, e.avoidance) for e in episodes}, key=lambda c: (c[0], not c[1]))
    data = [[e.completion_time_s for e in episodes if (e.operator, e.avoidance) == c and e.success]
            for c in conds]  # fmt: skip
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.boxplot([d if d else [np.nan] for d in data], showmeans=True)
    ax.set_xticks(range(1, len(conds) + 1))
    ax.set_xticklabels([f"{o}\n{'with' if a else 'without'}" for o, a in conds])
    ax.set_ylabel("completion time [s]")
    ax.set_title("completion time of successful episodes")
    ax.grid(alpha=0.3, axis="y")
    _save(fig, path)
