"""`vlink show`: a contact sheet from a tiny dataset; bad input as one-line errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vlink.cli import main as cli_main
from vlink.config import load_config
from vlink.data.config import SynthConfig
from vlink.data.show_job import BAR_H, depth_colorbar, depth_colormap
from vlink.data.synth_job import run

# pycocotools 2.0 calls numpy's __array__ without copy=: numpy 2 warns on every mask
pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning:pycocotools")


def test_contact_sheet(tmp_path, capsys):
    data = tmp_path / "d"
    run(load_config(SynthConfig, None, ["frames=3", "splits={train: 1, val: 0, test: 0}"]), data,
        workers=1)  # fmt: skip
    sheet = tmp_path / "sheet.png"
    assert cli_main(["show", str(data), "--out", str(sheet), "--split", "train", "--n", "3"]) == 0
    img = cv2.imread(str(sheet))
    assert img.shape == (2 * 424 + BAR_H, 2 * 2 * 512, 3)  # the tiles, then the colour bar
    assert img[:424, :512].std() > 10  # colour drawn
    bar = img[2 * 424 :, :, ::-1]
    assert np.array_equal(bar, depth_colorbar(2 * 2 * 512))
    assert cli_main(["show", str(data), "--out", str(sheet), "--split", "val"]) == 2
    err = capsys.readouterr().err.strip()
    assert "no images" in err and "--split train" in err and len(err.splitlines()) == 1, err
    # a split folder with its own name as --split is the same split
    assert cli_main(["show", str(data / "train"), "--out", str(sheet), "--split", "train"]) == 0
    assert cli_main(["show", str(tmp_path / "nope"), "--out", str(sheet)]) == 2
    assert f"dataset '{tmp_path / 'nope'}' does not exist" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert cli_main(["show", str(tmp_path / "empty"), "--out", str(sheet)]) == 2
    assert "not a dataset made by vlink synth" in capsys.readouterr().err
    # the summary says what was drawn: 3 frames of train, not the --n asked for
    assert cli_main(["show", str(data / "train"), "--out", str(sheet), "--n", "50"]) == 0
    out = capsys.readouterr().out
    assert "frames" in out and " 3\n" in out and str(data / "train") in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--split", "tst"], "no split 'tst' in"),
        (["--split", "tst"], "(it has test, train, val)"),
        (["--out", "{tmp}"], "is a folder"),
        (["--out", "{tmp}/s.jpg"], "name it *.png"),
    ],
)
def test_show_refuses_what_it_cannot_do(tmp_path, capsys, args, message):
    data = tmp_path / "d"
    run(load_config(SynthConfig, None, ["frames=3", "splits={train: 1, val: 1, test: 1}"]), data,
        workers=1)  # fmt: skip
    args = [a.format(tmp=tmp_path) for a in args]
    base = ["show", str(data)] + ([] if "--out" in args else ["--out", str(tmp_path / "s.png")])
    assert cli_main(base + args) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err
    # a split folder with --split: which one was meant is unclear
    assert cli_main(["show", str(data / "val"), "--out", str(tmp_path / "s.png"),
                     "--split", "train"]) == 2  # fmt: skip
    assert "is a split folder" in capsys.readouterr().err


def test_depth_colormap_invalid_is_black():
    d = np.array([[0.0, 0.5, 4.5, np.nan]], np.float32)
    rgb = depth_colormap(d)
    assert rgb.dtype == np.uint8 and np.all(rgb[0, 0] == 0) and np.all(rgb[0, 3] == 0)
    assert rgb[0, 1].any() and not np.array_equal(rgb[0, 1], rgb[0, 2])


def test_the_depth_colour_bar_is_the_colour_map_with_its_range_written_under_it():
    bar = depth_colorbar(401)
    assert bar.shape == (BAR_H, 401, 3) and bar.dtype == np.uint8
    # column u is the colour of depth 0.5 + 4 u / 400 [m]: 0.5 m at the left, 4.5 m at the right
    z = np.linspace(0.5, 4.5, 401)
    assert np.array_equal(bar[0], depth_colormap(z[None, :])[0])
    assert np.array_equal(bar[0, 0], depth_colormap(np.array([[0.5]]))[0, 0])
    assert np.array_equal(bar[0, -1], depth_colormap(np.array([[4.5]]))[0, 0])
    labels = bar[BAR_H - 14 :]
    assert (labels < 128).any()  # the tick labels are drawn (dark text on white)
    with pytest.raises(ValueError, match="at least 2 columns"):
        depth_colorbar(1)
