"""The localisation report: report.md, metrics.json, samples.csv and three plots (matplotlib Agg).

Plots, made for "which method do I trust" at a glance:

- ``error_cdf.png``: CDF of the 3-D error per method, one panel per box source (log x);
- ``error_vs_depth.png``: median 3-D error and median along-ray bias per depth band (the
  detector's boxes when a model is given, else the ground-truth ones; the title says which);
- ``error_vs_jitter.png``: median and p95 3-D error against the box jitter (0 = GT boxes).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vlink.io import write_json, write_text
from vlink.localizer.eval import Sample

#: One colour per method, the same in every plot.
COLORS = {
    "sphere": "#1b7837",
    "kmeans": "#b2182b",
    "kmeans+bc": "#ef8a62",
    "bbox_center": "#2166ac",
    "bbox_center+bc": "#67a9cf",
}


def _color(method: str, i: int) -> str:
    return COLORS.get(method, f"C{i % 10}")


def _fmt(v: float | None, nd: int = 1) -> str:
    return "–" if v is None else f"{v:.{nd}f}"


def markdown(metrics: dict, notes: Sequence[str], headline: dict[str, str]) -> str:
    """report.md: notes, a recommendation, one table per box source, failure reasons."""
    lines = ["# vlink localisation report", ""]
    lines += [f"- {n}" for n in notes]
    lines += ["", "## Headline", ""]
    lines += [f"- **{k}**: {v}" for k, v in headline.items()]
    for src, by_method in metrics.items():
        lines += ["", f"## Boxes: {src}", ""]
        lines += [
            "| method | n | failed | mean mm | median mm | p95 mm | max mm "
            "| along-ray bias mm (mean / median) | lateral median mm |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for m, v in by_method.items():
            fr = v["failure_rate"]
            lines.append(
                f"| {m} | {v['n']} | {_fmt(None if fr is None else 100 * fr)} % "
                f"| {_fmt(v['mean_mm'])} | {_fmt(v['median_mm'])} | {_fmt(v['p95_mm'])} "
                f"| {_fmt(v['max_mm'], 0)} | {_fmt(v['along_mean_mm'])} / "
                f"{_fmt(v['along_median_mm'])} | {_fmt(v['lateral_median_mm'])} |"
            )
        lines += [
            "",
            "Median 3-D error [mm] by depth of the ball's centre (n: boxes in the band; "
            "none: the share without an estimate):",
            "",
        ]
        bands = sorted({tuple(b["band_m"]) for v in by_method.values() for b in v["by_depth"]})
        lines.append("| method | " + " | ".join(f"{lo:g}–{hi:g} m" for lo, hi in bands) + " |")
        lines.append("|---|" + "---:|" * len(bands))
        for m, v in by_method.items():
            cells = {tuple(b["band_m"]): b for b in v["by_depth"]}
            row = [
                f"{_fmt(cells[b]['median_mm'])} (n {cells[b]['n']}, "
                f"none {100 * cells[b]['failure_rate']:.0f} %)"
                if b in cells
                else "–"
                for b in bands
            ]
            lines.append(f"| {m} | " + " | ".join(row) + " |")
        reasons = {m: v["failure_reasons"] for m, v in by_method.items() if v["failure_reasons"]}
        if reasons:
            lines += ["", "Most frequent reasons for no estimate:", ""]
            for m, r in reasons.items():
                lines.append(f"- {m}: " + "; ".join(f"{k} ({n})" for k, n in r.items()))
    lines += [
        "",
        "## Plots",
        "",
        "![error CDF](error_cdf.png)",
        "",
        "![error against depth](error_vs_depth.png)",
        "",
        "![error against jitter](error_vs_jitter.png)",
        "",
    ]
    return "\n".join(lines)


def samples_csv(samples: Sequence[Sample]) -> str:
    buf = io.StringIO()
    fields = list(Sample.__dataclass_fields__)
    w = csv.DictWriter(buf, fieldnames=fields)
    w.writeheader()
    for s in samples:
        w.writerow(s.to_dict())
    return buf.getvalue()


def _plain_log_ticks(axis) -> None:
    """Log axis with plain numbers (1, 10, 100) instead of powers of ten."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    from vlink.io import write_bytes

    write_bytes(path, buf.getvalue())


def plot_cdf(samples: Sequence[Sample], sources: Sequence[str], methods: Sequence[str], path: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(sources), figsize=(5.2 * len(sources), 4.2), squeeze=False)
    for ax, src in zip(axes[0], sources, strict=True):
        for i, m in enumerate(methods):
            group = [s for s in samples if s.source == src and s.method == m]
            err = np.sort([s.err_m * 1e3 for s in group if s.ok])
            if not len(group):
                continue
            y = np.arange(1, len(err) + 1) / len(group)  # failures never reach the top
            ax.step(
                np.r_[err, 1e4],
                np.r_[y, y[-1] if len(y) else 0],
                where="post",
                color=_color(m, i),
                lw=2.2 if m == "sphere" else 1.5,
                label=m,
            )
        ax.axvline(175, color="0.4", ls=":", lw=1)
        ax.text(180, 0.55, "175 mm:\nthe paper's\nsafety\nthreshold d", fontsize=7, color="0.3")
        ax.set_xscale("log")
        _plain_log_ticks(ax.xaxis)
        ax.set_xlim(0.3, 1000)
        ax.set_ylim(0, 1.01)
        ax.set_xlabel("3-D centre error [mm] (log)")
        ax.set_title(f"boxes: {src}")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("fraction of balls (failures count as never)")
    axes[0][-1].legend(loc="lower right", fontsize=8)
    fig.suptitle("Error CDF per method: further left and higher is better")
    _save(fig, path)
    plt.close(fig)


def plot_depth(metrics: dict, source: str, methods: Sequence[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for i, m in enumerate(methods):
        bands = metrics[source][m]["by_depth"]
        x = [0.5 * (b["band_m"][0] + b["band_m"][1]) for b in bands if b["median_mm"] is not None]
        med = [b["median_mm"] for b in bands if b["median_mm"] is not None]
        along = [b["along_median_mm"] for b in bands if b["median_mm"] is not None]
        kw = dict(color=_color(m, i), marker="o", lw=2.2 if m == "sphere" else 1.5, label=m)
        a1.plot(x, med, **kw)
        a2.plot(x, along, **kw)
    a1.set_yscale("log")
    _plain_log_ticks(a1.yaxis)
    a1.set_ylabel("median 3-D error [mm] (log)")
    a2.axhline(0, color="k", lw=0.8)
    a2.set_ylabel("median along-ray error [mm]\n(< 0: in front of the centre)")
    for a in (a1, a2):
        a.set_xlabel("depth of the ball's centre [m]")
        a.grid(True, which="both", alpha=0.3)
    a1.set_title(f"error against depth (boxes: {source})")
    a2.set_title("bias along the viewing ray")
    a2.legend(fontsize=8)
    _save(fig, path)
    plt.close(fig)


def plot_jitter(metrics: dict, jitters: Sequence[float], methods: Sequence[str], path: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    srcs = [("gt", 0.0)] + [(f"jitter{f:g}", f) for f in jitters if f"jitter{f:g}" in metrics]
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for i, m in enumerate(methods):
        x = [f for s, f in srcs if metrics[s][m]["median_mm"] is not None]
        med = [
            metrics[s][m]["median_mm"] for s, _ in srcs if metrics[s][m]["median_mm"] is not None
        ]
        p95 = [metrics[s][m]["p95_mm"] for s, _ in srcs if metrics[s][m]["median_mm"] is not None]
        c = _color(m, i)
        ax.plot(x, med, color=c, marker="o", lw=2.2 if m == "sphere" else 1.5, label=f"{m} median")
        ax.plot(x, p95, color=c, ls="--", lw=1.0, label=f"{m} p95")
    ax.set_yscale("log")
    _plain_log_ticks(ax.yaxis)
    ax.set_xlabel("box jitter (each edge moved by up to this fraction of the box size)")
    ax.set_ylabel("3-D error [mm] (log)")
    ax.set_title("error against box jitter (solid: median, dashed: p95)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    _save(fig, path)
    plt.close(fig)


def write_report(
    out: Path,
    samples: Sequence[Sample],
    metrics: dict,
    jitters: Sequence[float],
    notes: Sequence[str],
    headline: dict[str, str],
    extra: dict,
) -> dict[str, Path]:
    """Write every output into ``out``; returns ``{name: path}``."""
    methods = list(dict.fromkeys(s.method for s in samples))
    sources = list(metrics)
    panel = (
        ["gt"]
        + [s for s in sources if s.startswith("jitter")][-1:]
        + (["detector"] if "detector" in metrics else [])
    )
    paths = {
        "report": out / "report.md",
        "metrics": out / "metrics.json",
        "samples": out / "samples.csv",
        "error_cdf": out / "error_cdf.png",
        "error_vs_depth": out / "error_vs_depth.png",
        "error_vs_jitter": out / "error_vs_jitter.png",
    }
    write_json(paths["metrics"], {**extra, "metrics": metrics})
    write_text(paths["samples"], samples_csv(samples))
    if samples:
        plot_cdf(samples, [p for p in panel if p in metrics], methods, paths["error_cdf"])
        plot_depth(
            metrics, "detector" if "detector" in metrics else "gt", methods, paths["error_vs_depth"]
        )
        plot_jitter(metrics, jitters, methods, paths["error_vs_jitter"])
    write_text(paths["report"], markdown(metrics, notes, headline))
    return paths
