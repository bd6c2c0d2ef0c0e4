"""Figures of the experiment (matplotlib, Agg backend, written atomically).

:func:`plot_top_view` is the paper's Fig. 9a: the obstacles (blue circles), the threshold
spheres' sections (dashed circles of radius d), start, goal and the tool's paths seen from
above, with the avoidance (green) and without (magenta), and a side view beside it; a
moving obstacle is drawn at its start and at the end of the episodes, with its path; the
closest approach of any link is marked. :func:`plot_completion_times`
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

from vlink.data.workspace import BALL_COLORS
from vlink.errors import InputError
from vlink.io import write_bytes
from vlink.study.episode import EpisodeResult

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
    """The figure of :func:`plot_top_view` (the caller saves or closes it): the top view
    (``axes[0]``, x right, y up) and beside it a side view (``axes[1]``: the horizontal
    distance along start → goal, and z), so that a path over a ball is not drawn through it.

    Every obstacle is drawn with its threshold circle of radius d (in the side view its
    silhouette, the projection onto the vertical plane through start and goal). A moving one
    (a velocity not zero) is drawn where it starts (faint) and where it is when the last of
    the episodes ends (solid), with an arrow along its straight path. The closest approach
    of any link to any ball is marked for each episode with a cross (red-edged, in the
    episode's colour), the link and its distance named in the legend.
    """
    if not episodes:
        raise InputError("no episodes to plot")
    ref = episodes[0]
    fig, (ax, side) = plt.subplots(1, 2, figsize=(11, 5.5), gridspec_kw={"width_ratios": [1, 1]})
    start, goal = np.asarray(ref.start_xyz), np.asarray(ref.goal_xyz)
    u = goal[:2] - start[:2]
    u = u / max(float(np.linalg.norm(u)), 1e-9)

    def along(p: np.ndarray) -> np.ndarray:  # (…, 3) -> (…, 2): along the path, z
        p = np.asarray(p, dtype=np.float64)
        return np.stack([(p[..., :2] - start[:2]) @ u, p[..., 2]], axis=-1)

    t_end = _end_time_s(episodes)
    for k, (c0, v, r) in enumerate(_obstacles(ref)):
        _draw_obstacle(ax, c0[:2], v[:2], r, t_end, threshold_m, legend=k == 0)
        _draw_obstacle(side, along(c0), along(c0 + v) - along(c0), r, t_end, threshold_m,
                       legend=False)  # fmt: skip
    goal_rgb = BALL_COLORS.get(ref.goal, (0.85, 0.08, 0.08))
    for a, xy in ((ax, lambda p: np.asarray(p)[:2]), (side, along)):
        a.plot(*xy(start), "ks", label="start")
        a.plot(*xy(goal), "o", color=goal_rgb, mec="k", ms=10, label=f"goal ({ref.goal})")
    for ep in episodes:
        tr = np.asarray(ep.trajectory)
        if tr.size == 0:
            continue
        col = _COLOURS.get((ep.operator, ep.avoidance), "k")
        lab = f"{ep.operator}, {'with' if ep.avoidance else 'without'} avoidance"
        lab += " (collided)" if ep.collided else ""
        ax.plot(tr[:, 1], tr[:, 2], color=col, lw=2, label=lab)
        side.plot(*along(tr[:, 1:4]).T, color=col, lw=2)
    for e in episodes:
        if not e.closest_point_m:
            continue
        col = _COLOURS.get((e.operator, e.avoidance), "k")
        lab = (f"closest link ({e.operator}, {'with' if e.avoidance else 'without'}): "
               f"{e.closest_link}, {1000 * e.min_link_obstacle_m:.0f} mm")  # fmt: skip
        ax.plot(*e.closest_point_m[:2], "X", mfc=col, mec="red", ms=12, mew=1.5, label=lab)
        side.plot(*along(e.closest_point_m), "X", mfc=col, mec="red", ms=12, mew=1.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (world = robot base)")
    ax.set_ylabel("y [m]")
    ax.set_title(f"episode {ref.index}: top view of the tool's path")
    side.set_aspect("equal")
    side.set_xlabel("along start → goal [m] (horizontal)")
    side.set_ylabel("z [m]")
    side.set_title("side view")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.12), ncol=2)
    for a in (ax, side):
        a.grid(alpha=0.3)
    return fig


def _obstacles(ref: EpisodeResult) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """``(c0 (3,), v (3,), r)`` of every obstacle of the episode's scene."""
    if ref.obstacles:
        return [(np.asarray(b["center"], np.float64), np.asarray(b["velocity"], np.float64),
                 float(b["radius"])) for b in ref.obstacles]  # fmt: skip
    if not ref.obstacle_center_m:
        return []
    v = np.asarray(ref.obstacle_velocity_mps or np.zeros(3), dtype=np.float64)
    return [(np.asarray(ref.obstacle_center_m, np.float64), v, ref.obstacle_radius_m)]


def _end_time_s(episodes: Sequence[EpisodeResult]) -> float:
    """The time [s] of the last recorded trajectory point over ``episodes`` (0 if none)."""
    return max((float(ep.trajectory[-1][0]) for ep in episodes if ep.trajectory), default=0.0)


def _draw_obstacle(
    ax: plt.Axes, c0: np.ndarray, v: np.ndarray, r: float, t_end_s: float, d: float,
    legend: bool,
) -> None:  # fmt: skip
    """A ball (2-D centre ``c0``, velocity ``v`` in the view's plane) and its threshold
    circle; a moving one at t = 0 and at ``t_end_s``."""
    moving = bool(np.any(v != 0)) and t_end_s > 0
    label = "obstacle" if legend else None
    if moving:
        speed = float(np.linalg.norm(v))
        ax.add_patch(plt.Circle(tuple(c0), r, color="tab:blue", alpha=0.2,
                                label="obstacle at t = 0" if legend else None))  # fmt: skip
        ax.add_patch(plt.Circle(tuple(c0), d, fill=False, ls=":", color="tab:blue", alpha=0.5))
        c1 = c0 + v * t_end_s
        ax.annotate("", xy=tuple(c1), xytext=tuple(c0),
                    arrowprops={"arrowstyle": "->", "color": "tab:blue"})  # fmt: skip
        if legend:
            label = f"obstacle at t = {t_end_s:.1f} s ({speed:.2f} m/s)"
        c0 = c1
    ax.add_patch(plt.Circle(tuple(c0), r, color="tab:blue", alpha=0.6, label=label))
    ax.add_patch(plt.Circle(tuple(c0), d, fill=False, ls="--", color="tab:blue",
                            label=f"threshold d = {d:.3f} m" if legend else None))  # fmt: skip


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
