"""The CSV log of a training run and a PNG of its curves."""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

from vlink.io import write_bytes, write_text


def append_row(path: str | os.PathLike[str], row: dict[str, float]) -> None:
    """Rewrite the CSV at ``path`` with ``row`` appended (atomic; header from the first row).

    Rows of ``row``'s epoch or later are dropped first: they were logged by a run that
    stopped before its ``last.pt`` recorded them, and the resumed run trains them again.
    """
    p = Path(path)
    epoch = int(row["epoch"])
    rows = [r for r in read_rows(p) if int(float(r["epoch"])) < epoch]
    rows.append({k: str(int(v) if k == "epoch" else v) for k, v in row.items()})
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    write_text(p, buf.getvalue())


def read_rows(path: str | os.PathLike[str]) -> list[dict[str, str]]:
    p = Path(path)
    if not p.is_file():
        return []
    with p.open(newline="") as f:
        return list(csv.DictReader(f))


def plot_curves(csv_path: str | os.PathLike[str], png_path: str | os.PathLike[str]) -> None:
    """Loss terms and validation mAP against the epoch (:func:`curves_figure`), as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = curves_figure(read_rows(csv_path))
    if fig is None:
        return
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    write_bytes(png_path, buf.getvalue())


def curves_figure(rows: list[dict[str, str]]):
    """The figure of :func:`plot_curves` from a log's rows (None: no rows): the loss terms
    [per image, log scale] and the validation mAP [0-1], each against whole epochs."""
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    if not rows:
        return None
    ep = [int(r["epoch"]) for r in rows]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    for k in ("loss", "coord", "obj", "noobj", "cls"):
        if k in rows[0]:
            a.plot(ep, [float(r[k]) for r in rows], label=k)
    a.set_yscale("log")
    a.set_ylabel("loss per image (log scale)")
    a.set_title("training loss")
    a.legend()
    for k in ("map50", "map50_95"):  # epochs without validation hold NaN: skip them
        pts = [(e, float(r[k])) for e, r in zip(ep, rows, strict=True) if r[k] != "nan"]
        if pts:
            b.plot(*zip(*pts, strict=True), marker="o", label=k)
    b.set_ylim(0, 1)
    b.set_ylabel("mAP (COCO, 0-1)")
    b.set_title("validation mAP")
    if b.get_legend_handles_labels()[0]:
        b.legend()
    for ax in (a, b):  # the same epochs on both, padded: a lone point gets whole ticks too
        ax.set_xlim(min(ep) - 0.25, max(ep) + 0.25)
        ax.set_xlabel("epoch")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # no epoch 1.5
    fig.tight_layout()
    return fig
