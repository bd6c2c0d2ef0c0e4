"""Plots in the manner of the paper's Figs. 9-11, from :func:`vlink.userstudy.analysis.
analyze` and :func:`vlink.userstudy.mixed.study_models` (matplotlib, Agg backend).

- ``fig9b_collisions_emm.png``: EMM of collision counts, without/with, skilled (blue) and
  non-skilled (green), 95 % intervals;
- ``fig10a_time.png``: mean completion time per condition, 95 % interval, the change;
- ``fig10b_time_emm.png``: EMM of completion time per skill group;
- ``fig11a_subscales.png``: mean rating of each subscale, without/with, skilled (green)
  and non-skilled (magenta) panels;
- ``fig11b_overall.png``: mean weighted NASA-TLX per condition;
- ``fig11c_tlx_emm.png``: EMM of the NASA-TLX overall per skill group.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from vlink.io import atomic_write
from vlink.userstudy.tlx import SUBSCALES

GROUP_COLOURS = {"skilled": "tab:blue", "non-skilled": "tab:green"}
#: the subscales' usual abbreviations
SHORT = {
    "mental": "MD",
    "physical": "PD",
    "temporal": "TD",
    "performance": "OP",
    "effort": "EF",
    "frustration": "FR",
}


def _save(fig, path: Path) -> Path:
    with atomic_write(path) as f:
        fig.savefig(f, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _emm_plot(model: dict, ylabel: str, title: str, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(4.2, 3.4))
    conds = ["without", "with"]
    for skill, colour in GROUP_COLOURS.items():
        cells = {e["condition"]: e for e in model.get("emm", []) if e["skill"] == skill}
        xs = [i for i, c in enumerate(conds) if c in cells]
        if not xs:
            continue
        m = [cells[conds[i]]["mean"] for i in xs]
        err = [1.959964 * cells[conds[i]]["se"] for i in xs]
        ax.errorbar(xs, m, yerr=err, marker="o", capsize=4, color=colour, label=skill)
    ax.set_xticks([0, 1], ["without algorithm", "with algorithm"])
    ax.set_ylabel(ylabel)
    ax.set_title(title + ("" if "error" not in model else " (model not fitted)"), fontsize=9)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    return _save(fig, path)


def _bars(stats_by_cond: dict, ylabel: str, title: str, path: Path, change: float | None) -> Path:
    fig, ax = plt.subplots(figsize=(3.8, 3.4))
    conds = [c for c in ("without", "with") if c in stats_by_cond]
    for i, c in enumerate(conds):
        s = stats_by_cond[c]
        if s["mean"] is None:
            continue
        err = None if s["ci"] is None else [[s["mean"] - s["ci"][0]], [s["ci"][1] - s["mean"]]]
        ax.bar(
            i, s["mean"], yerr=err, capsize=5, color="tab:orange" if c == "without" else "tab:cyan"
        )
    ax.set_xticks(range(len(conds)), [f"{c} algorithm" for c in conds])
    ax.set_ylabel(ylabel)
    ax.set_title(title + ("" if change is None else f": {100 * change:+.2f} %"), fontsize=9)
    return _save(fig, path)


def plot_all(result: dict, models: dict, out: Path) -> dict[str, Path]:
    """Write every figure of the module docstring into ``out``; their paths by name."""
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    files["fig9b"] = _emm_plot(
        models["collisions"],
        "collided trials per participant",
        "EMM of collision counts",
        out / "fig9b_collisions_emm.png",
    )
    ch = result.get("change", {})
    files["fig10a"] = _bars(
        {c: v["all"] for c, v in result["time"].items()},
        "completion time [s]",
        "Completion time",
        out / "fig10a_time.png",
        ch.get("time", {}).get("relative_change"),
    )
    files["fig10b"] = _emm_plot(
        models["time"], "completion time [s]", "EMM of completion time", out / "fig10b_time_emm.png"
    )
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), sharey=True)
    x = np.arange(len(SUBSCALES))
    for ax, (skill, colour) in zip(
        axes, (("skilled", "tab:green"), ("non-skilled", "tab:purple")), strict=True
    ):
        for j, c in enumerate(("without", "with")):
            if c not in result["tlx"]:
                continue
            m = [result["tlx"][c]["subscales"][s][skill]["mean"] for s in SUBSCALES]
            m = [np.nan if v is None else v for v in m]
            ax.bar(
                x + (j - 0.5) * 0.38,
                m,
                0.38,
                color=colour,
                alpha=1.0 if j == 0 else 0.45,
                label=f"{c} algorithm",
            )
        ax.set_xticks(x, [SHORT[s] for s in SUBSCALES])
        ax.set_title(f"{skill} operators", fontsize=9)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("rating (0-100)")
    files["fig11a"] = _save(fig, out / "fig11a_subscales.png")
    files["fig11b"] = _bars(
        {c: v["overall"]["all"] for c, v in result["tlx"].items()},
        "weighted NASA-TLX",
        "Overall workload",
        out / "fig11b_overall.png",
        ch.get("tlx_overall", {}).get("relative_change"),
    )
    files["fig11c"] = _emm_plot(
        models["tlx_overall"], "weighted NASA-TLX", "EMM of NASA-TLX", out / "fig11c_tlx_emm.png"
    )
    return files
