"""A job's output never lands on its inputs or on another job's output folder, and an empty
flag (an unset shell variable) is not taken for the current folder; each refused in one
line, before any work."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vlink.cli import main
from vlink.data.config import SynthConfig
from vlink.errors import ConfigError, DataError
from vlink.io import check_not_over_inputs, check_output_file
from vlink.jobs import check_job_output
from vlink.study.config import TeleopConfig
from vlink.training.toy_data import write_toy_split

MODEL = Path(__file__).resolve().parent.parent / "models" / "yolov2_balls.onnx"


@pytest.fixture
def split(tmp_path):
    return write_toy_split(tmp_path / "d" / "val", 2, np.random.default_rng(0), size=(96, 80))


def _refused(argv, capsys, needle: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err


def test_a_report_is_not_written_over_the_model_or_into_the_split(split, tmp_path, capsys):
    model = tmp_path / "m.onnx"
    model.write_bytes(MODEL.read_bytes())
    before = model.read_bytes(), (split / "annotations.json").read_bytes()
    base = ["val", "--model", str(model), "--data", str(split), "--out"]
    _refused([*base, str(model)], capsys, "the report is JSON: name it *.json")
    json_model = tmp_path / "m.json"  # a model named so: the report is still not written on it
    json_model.write_bytes(MODEL.read_bytes())
    assert check_not_over_inputs_refuses(json_model, [("model", json_model)], "is the model")
    _refused([*base, str(split / "annotations.json")], capsys, "is a file of the dataset split")
    assert (model.read_bytes(), (split / "annotations.json").read_bytes()) == before


def check_not_over_inputs_refuses(out, inputs, says) -> bool:
    with pytest.raises(DataError, match=says):
        check_not_over_inputs(out, inputs)
    return True


def test_no_single_file_output_replaces_a_file_of_any_split(split, tmp_path, capsys):
    """A report, sheet or export over a frame, a label or the annotations of a split, the
    one a job reads or another of the dataset, is refused; a new file is allowed."""
    other = write_toy_split(split.parent / "train", 2, np.random.default_rng(1), size=(96, 80))
    frame, ann = other / "rgb" / "000000.png", other / "annotations.json"
    before = frame.read_bytes(), ann.read_bytes()
    _refused(["show", str(split), "--out", str(frame)], capsys, "is a file of the dataset split")
    base = ["val", "--model", str(MODEL), "--data", str(split), "--out"]
    _refused([*base, str(ann)], capsys, f"is a file of the dataset split {str(other)!r}")
    (other / "rgb" / "old.onnx").write_bytes(b"not a model")
    export = ["export", "--checkpoint", str(tmp_path / "x.pt"), "--out"]
    _refused([*export, str(other / "rgb" / "old.onnx")], capsys, "is a file of the dataset")
    assert (frame.read_bytes(), ann.read_bytes()) == before
    assert check_output_file(other / "rgb" / "new.png") == other / "rgb" / "new.png"
    sheet = other / "sheet.png"  # a file of one's own beside the split's: written again
    assert main(["show", str(split.parent), "--split", "val", "--out", str(sheet)]) == 0
    assert main(["show", str(split.parent), "--split", "val", "--out", str(sheet)]) == 0


def test_path_flags_are_taken_as_typed_not_read_as_yaml(tmp_path):
    """``--out "val #1.json"`` had written a report named ``val`` (a YAML comment), ``--out
    null`` the default report and ``--data 2024-01-01`` a date that no path validator takes."""
    from vlink.config import load_config
    from vlink.jobs import path_flags
    from vlink.training.val_job import ValConfig

    flags = path_flags(model="m #2.onnx", data="2024-01-01", out="val #1.json", none=None)
    cfg = load_config(ValConfig, None, flags)
    assert (cfg.model, cfg.data, cfg.out) == (
        Path("m #2.onnx"),
        Path("2024-01-01"),
        Path("val #1.json"),
    )
    assert load_config(ValConfig, None, path_flags(out="null.json")).out == Path("null.json")
    assert load_config(ValConfig, None, path_flags(out='a "b" ü.json')).out == Path('a "b" ü.json')
    assert load_config(ValConfig, None, path_flags(out="runs/😀.json")).out == Path("runs/😀.json")
    with pytest.raises(ConfigError, match="out: Input is not a valid path"):
        load_config(ValConfig, None, ["out=5"])  # not a string: pydantic's one line, no crash


def test_a_contact_sheet_is_not_written_over_a_frame_but_may_sit_beside_them(split, capsys):
    frame = split / "rgb" / "000000.png"
    before = frame.read_bytes()
    _refused(["show", str(split), "--out", str(frame)], capsys, "is a file of the dataset split")
    assert frame.read_bytes() == before
    assert main(["show", str(split.parent), "--out", str(split / "sheet.png")]) == 0  # a new file


def test_outputs_are_compared_with_the_splits_behind_links(split, tmp_path):
    """A --data root of links (models/README.md's hard-negative runs): a run folder under
    the link lands in the real split, and is refused; one beside the links is not."""
    root = tmp_path / "links"
    root.mkdir()
    (root / "val").symlink_to(split, target_is_directory=True)
    inputs = [("validation split", root / "val")]
    with pytest.raises(DataError, match=r"lies inside the validation split .* write into it"):
        check_not_over_inputs(root / "val" / "run", inputs, folder=True)
    check_not_over_inputs(root / "run", inputs, folder=True)
    with pytest.raises(DataError, match=r"is the validation split"):
        check_not_over_inputs(split, inputs)


def test_an_eval_loc_report_is_not_written_into_its_split(split, capsys):
    argv = ["eval-loc", "--data", str(split), "--out", str(split / "report"), "--quiet"]
    _refused(argv, capsys, "lies inside the dataset split")
    assert not (split / "report").exists()


def test_a_study_does_not_replace_a_dataset_s_config(tmp_path, capsys):
    SynthConfig().save(tmp_path / "config.yaml")
    before = (tmp_path / "config.yaml").read_bytes()
    _refused(["run", "--out", str(tmp_path), "--episodes", "1"], capsys, "is a vlink synth dataset")
    assert (tmp_path / "config.yaml").read_bytes() == before


@pytest.mark.parametrize("where", [".", "detector"])
def test_a_study_is_not_written_into_a_dataset_split(split, where, capsys):
    """A split has no config.yaml to tell its folder by, so its annotations.json does; a
    study into it, or into a folder under it (demo's per-perception folders), had exited 0
    with its files among the frames."""
    out = (split / where).resolve()
    before = sorted(p.name for p in split.iterdir())
    _refused(["run", "--out", str(out), "--episodes", "1"], capsys, "is in the dataset split")
    _refused(["demo", "--out", str(out / "demo"), "episodes=1"], capsys, "is in the dataset split")
    _refused(["synth", "--out", str(out), "--frames", "2"], capsys, "is in the dataset split")
    assert sorted(p.name for p in split.iterdir()) == before
    with pytest.raises(ConfigError, match="is in the dataset split"):
        check_job_output(split.parent / "val" / "a" / "b", TeleopConfig)
    check_job_output(split.parent / "runs", TeleopConfig)  # beside the splits: fine
    (split.parent / "labelling").mkdir()  # another tool's COCO file is no vlink split
    (split.parent / "labelling" / "annotations.json").write_text("{}")
    check_job_output(split.parent / "labelling" / "runs", TeleopConfig)


def test_a_job_s_own_or_an_unknown_config_yaml_is_left_to_be_replaced(tmp_path):
    TeleopConfig().save(tmp_path / "config.yaml")
    check_job_output(tmp_path, TeleopConfig)  # a rerun replaces its own
    with pytest.raises(ConfigError, match=r"is a vlink run or experiment study"):
        check_job_output(tmp_path, SynthConfig)
    (tmp_path / "config.yaml").write_text("an_old_key: 1\n")
    check_job_output(tmp_path, SynthConfig)  # no job's vlink knows: as before
    check_job_output(tmp_path / "nothing", SynthConfig)


@pytest.mark.parametrize(
    "argv",
    [
        ["synth", "--out", "", "--frames", "1"],
        ["train", "--data", "d", "--out", ""],
        ["eval-loc", "--data", "d/val", "--out", ""],
        ["run", "--out", "", "--episodes", "1"],
        ["val", "--model", "", "--data", "d/val"],
    ],
)
def test_an_empty_flag_is_refused_not_taken_for_the_current_folder(
    argv, tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    assert "empty value (an unset shell variable?)" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # nothing written here


def test_a_report_path_ending_in_a_slash_is_refused_not_written_as_a_file(split, tmp_path, capsys):
    """``--out DIR/`` had become a JSON file named DIR (the slash is lost in a Path)."""
    for out in (f"{tmp_path}/reports/", f"{tmp_path}/reports/."):
        argv = ["val", "--model", str(MODEL), "--data", str(split), "--out", out]
        _refused(argv, capsys, "names a folder: give the report's file name")
        _refused([*argv[:-2], f"out={out}"], capsys, "names a folder")
    assert not (tmp_path / "reports").exists()


def test_a_refused_single_file_job_leaves_no_folder_behind(split, tmp_path, capsys):
    """The output's folder was made before the job's checks: a refused show, val or export
    left an empty ``new/deeper`` behind."""
    empty = tmp_path / "e" / "test"
    write_toy_split(empty, 0, np.random.default_rng(0), size=(96, 80))
    new = tmp_path / "new"
    _refused(["show", str(empty), "--out", str(new / "a" / "s.png")], capsys, "has no images")
    _refused(["val", "--model", str(MODEL), "--data", str(empty), "--out",
              str(new / "a" / "r.json")], capsys, "has no images")  # fmt: skip
    _refused(["export", "--checkpoint", str(tmp_path / "no.pt"), "--out",
              str(new / "a" / "m.onnx")], capsys, "not found")  # fmt: skip
    assert not new.exists()
    assert main(["show", str(split), "--out", str(new / "a" / "s.png")]) == 0  # made when used
    assert (new / "a" / "s.png").is_file()
