"""The training curves: labelled axes, whole epochs on the x axis."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt

from vlink.training.curves import append_row, curves_figure, plot_curves, read_rows


def _log(tmp_path, epochs: int):
    path = tmp_path / "results.csv"
    for e in range(1, epochs + 1):
        val = e % 2 == 0
        append_row(path, {"epoch": e, "loss": 10.0 / e, "coord": 1.0 / e, "obj": 2.0 / e,
                          "map50": 0.1 * e if val else float("nan"),
                          "map50_95": 0.05 * e if val else float("nan")})  # fmt: skip
    return path


def test_both_panels_label_their_axes_and_tick_whole_epochs(tmp_path):
    for epochs in (2, 3, 7):  # 2 or 3 epochs: matplotlib's own ticks are 1.25, 1.5, ...
        fig = curves_figure(read_rows(_log(tmp_path / str(epochs), epochs)))
        loss, mAP = fig.axes
        assert "loss" in loss.get_ylabel() and "mAP" in mAP.get_ylabel()
        for ax in (loss, mAP):
            assert ax.get_xlabel() == "epoch"
            lo, hi = ax.get_xlim()
            ticks = [t for t in ax.get_xticks() if lo <= t <= hi]
            assert ticks and all(float(t).is_integer() for t in ticks), ticks
        plt.close(fig)
    assert curves_figure([]) is None


def test_the_png_is_written(tmp_path):
    (tmp_path / "a").mkdir()
    plot_curves(_log(tmp_path / "a", 3), tmp_path / "c.png")
    assert (tmp_path / "c.png").read_bytes()[:4] == b"\x89PNG"
