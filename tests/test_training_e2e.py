"""End to end on freshly synthesised frames: train -> checkpoint -> val -> export -> onnxruntime.

Also: checkpoints load with weights_only=True, runs repeat with a seed, --resume continues
exactly, a time-limited run trains as its replay (``epochs=N time_limit=null``), images
without boxes are handled, the CLI reports bad input in one line.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from vlink.jobs import default_path
from vlink.training.toy_data import smoke_config

torch.set_num_threads(2)


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory):
    from vlink.data.synth_job import run

    out = tmp_path_factory.mktemp("synth") / "balls"
    r = run(None, out, frames=20, seed=5, workers=1)
    assert r.complete
    return out


_cfg = smoke_config  # the shipped default config, shrunk to a smoke test


def test_train_val_export_onnxruntime_end_to_end(
    synth_root, tmp_path, assert_same_detections, capsys
):
    from vlink.data.dataset import DatasetSplit
    from vlink.detector import OnnxDetector, TorchDetector
    from vlink.detector.export_job import ExportConfig
    from vlink.detector.export_job import run as export
    from vlink.training.train_job import run as train
    from vlink.training.val_job import ValConfig
    from vlink.training.val_job import run as val

    res = train(_cfg(synth_root, tmp_path / "run"), progress=False)
    assert res.best.is_file() and res.last.is_file()
    assert (tmp_path / "run" / "results.csv").is_file()
    assert (tmp_path / "run" / "curves.png").stat().st_size > 1000
    assert (tmp_path / "run" / "config.yaml").is_file()
    ckpt = torch.load(res.best, map_location="cpu", weights_only=True)  # plain data only
    assert ckpt["class_names"] == ["blue_ball", "red_ball", "yellow_ball", "white_ball"]
    assert tuple(ckpt["anchors"].shape) == (5, 2)
    assert ckpt["train_scenes"] == {"5": [[0, 8]]}  # limit_train=8 of seed 5's frames 0-15

    onnx_path = tmp_path / "m.onnx"
    figures = export(
        ExportConfig(
            checkpoint=res.best, out=onnx_path, frames_from=synth_root / "val", check_frames=2
        )
    )
    assert figures["max |raw diff|"] <= 1e-4 and figures["checked inputs"] == 4
    assert OnnxDetector(onnx_path).meta.train_scenes == {"5": [[0, 8]]}

    # one validator, two backends: the same numbers
    (tmp_path / "a-errors.png").write_bytes(b"an earlier report's sheet")
    v_pt = val(
        ValConfig(model=res.best, data=synth_root / "test", out=tmp_path / "a.json", errors=0),
        progress=False,
    )
    assert v_pt.sheet is None and not (tmp_path / "a-errors.png").exists()
    v_ox = val(
        ValConfig(model=onnx_path, data=synth_root / "test", out=tmp_path / "b.json"),
        progress=False,
    )
    assert v_ox.result.map50_95 == pytest.approx(v_pt.result.map50_95, abs=1e-3)
    assert v_pt.seen_in_training == v_ox.seen_in_training == 0  # test: frames 18-19
    assert json.loads(v_ox.report.read_text())["seen_in_training"] == 0
    assert "trained on" not in capsys.readouterr().err
    # scored on the frames it trained on, it says so, and its report records how many
    v_seen = val(
        ValConfig(model=onnx_path, data=synth_root / "train", out=tmp_path / "t.json", errors=0),
        progress=False,
    )
    err = capsys.readouterr().err
    assert (
        v_seen.seen_in_training == 8
        and json.loads(v_seen.report.read_text())["seen_in_training"] == 8
    )
    assert "8 of the 16 images scored" in err and "seed 5 frames 0-7" in err and "flatter" in err
    v_limit = val(  # the images scored are counted: frames 0-3 of the 16
        ValConfig(model=onnx_path, data=synth_root / "train", out=tmp_path / "l.json", limit=4),
        progress=False,
    )
    assert v_limit.seen_in_training == 4 and "4 of the 4 images scored" in capsys.readouterr().err
    assert v_ox.report == tmp_path / "b.json" and v_ox.report.is_file()
    assert v_ox.sheet == tmp_path / "b-errors.png" and v_ox.sheet.stat().st_size > 1000
    assert json.loads(v_ox.report.read_text())["errors"]["fp_counts"].keys() == {
        "blue_ball",
        "red_ball",
        "yellow_ball",
        "white_ball",
    }

    v_every = val(
        ValConfig(
            model=onnx_path,
            data=synth_root / "test",
            out=tmp_path / "c.json",
            errors=0,
            every_class=True,
            bootstrap=100,
        ),
        progress=False,
    )  # Darknet's ranking through the CLI's config: the report says which ranking it used
    assert json.loads(v_every.report.read_text())["every_class"]
    assert json.loads(v_every.report.read_text())["intervals"]["resamples"] == 100
    assert not json.loads(v_ox.report.read_text())["every_class"]

    split = DatasetSplit(synth_root / "val")
    det_o = OnnxDetector(onnx_path, threads=1, conf_threshold=0.01)
    det_t = TorchDetector.from_checkpoint(res.best)
    det_t.conf_threshold = 0.01
    for i in range(len(split)):
        assert_same_detections(
            det_o(split.read_rgb(i)), det_t(split.read_rgb(i)), score_tol=1e-4, box_tol=1e-2
        )


@pytest.mark.slow
def test_seeded_runs_repeat_and_resume_continues_exactly(synth_root, tmp_path):
    from vlink.training.loop import train

    a = train(_cfg(synth_root, tmp_path / "a", "epochs=2", "limit_val=1"), progress=False)
    b = train(_cfg(synth_root, tmp_path / "b", "epochs=2", "limit_val=1"), progress=False)
    assert a.first_loss == b.first_loss and a.last_loss == b.last_loss
    # same seed, same bytes: every tensor of the two checkpoints (an unseeded global torch
    # RNG state had differed from run to run), wall times and the out folder aside
    ka, kb = (torch.load(r.last, weights_only=True) for r in (a, b))
    wall = {"train_seconds", "val_seconds", "metrics", "train_config"}
    assert ka.keys() == kb.keys() and "rng" not in ka

    def same(x, y) -> bool:
        if isinstance(x, torch.Tensor):
            return torch.equal(x, y)
        if isinstance(x, dict):
            return x.keys() == y.keys() and all(same(x[k], y[k]) for k in x)
        if isinstance(x, (list, tuple)):
            return len(x) == len(y) and all(map(same, x, y))
        return x == y

    assert all(same(ka[k], kb[k]) for k in ka.keys() - wall), [
        k for k in ka.keys() - wall if not same(ka[k], kb[k])
    ]
    c1 = train(_cfg(synth_root, tmp_path / "c", "epochs=1", "limit_val=1"), progress=False)
    assert c1.first_loss == a.first_loss
    c2 = train(
        _cfg(synth_root, tmp_path / "c", "epochs=2", "limit_val=1"), resume=True, progress=False
    )
    assert c2.epochs_run == 1
    assert c2.last_loss == pytest.approx(a.last_loss, rel=1e-5)
    wa = torch.load(a.last, weights_only=True)["raw_model"]
    wc = torch.load(c2.last, weights_only=True)["raw_model"]
    assert all(torch.allclose(wa[k].float(), wc[k].float(), atol=1e-5) for k in wa)


@pytest.mark.slow
def test_limited_run_trains_exactly_as_its_replay_and_resume_keeps_the_plan(synth_root, tmp_path):
    from vlink.training.loop import train

    # 0.06 s cannot hold one epoch on any machine: the plan is 1 of 3, deterministically. 4
    # steps an epoch, the first the whole warm-up; the plan comes after the second, whose
    # rate is the cosine's start, so the third's must be set again from the planned length
    short = ("limit_train=16", "optim.warmup_epochs=0.25", "limit_val=2")
    lim = train(
        _cfg(synth_root, tmp_path / "lim", "epochs=3", "time_limit=0.001", *short),
        progress=False,
    )
    assert lim.plan is not None and (lim.plan.epochs, lim.plan.requested) == (1, 3)
    assert lim.epochs_run == 1 and not lim.stopped_early
    replay = train(
        _cfg(synth_root, tmp_path / "rep", "epochs=1", "time_limit=null", *short),
        progress=False,
    )
    assert replay.plan is None
    assert lim.first_loss == replay.first_loss and lim.last_loss == replay.last_loss
    a = torch.load(lim.last, weights_only=True)
    b = torch.load(replay.last, weights_only=True)
    assert a["planned_epochs"] == 1 and b["planned_epochs"] is None
    for k, w in b["raw_model"].items():
        assert torch.equal(a["raw_model"][k], w), k
    assert a["scheduler"]["last_epoch"] == b["scheduler"]["last_epoch"]
    assert a["optimizer"]["param_groups"][0]["lr"] == b["optimizer"]["param_groups"][0]["lr"]

    again = train(
        _cfg(synth_root, tmp_path / "lim", "epochs=3", "time_limit=0.001", *short),
        resume=True,
        progress=False,
    )
    assert again.epochs_run == 0  # the plan's one epoch is done; 3 are not asked again
    assert torch.load(again.last, weights_only=True)["epoch"] == 0


@pytest.mark.slow
def test_a_slow_spell_ends_the_run_at_an_epoch_boundary_with_a_final_validation(
    synth_root, tmp_path, monkeypatch
):
    import vlink.training.loop as loop

    # an hour holds both epochs; then the machine "slows down": the projection of the next
    # epoch says it would end past the limit (budget.must_stop itself: test_training_budget)
    calls = []
    monkeypatch.setattr(loop, "must_stop", lambda *a: calls.append(a) or True)
    # (validated, and timed for the plan, with Darknet's every-class ranking)
    args = ("epochs=2", "time_limit=60", "limit_train=16", "limit_val=2", "val_every=5")
    args += ("eval_every_class=true",)
    res = loop.train(_cfg(synth_root, tmp_path / "run", *args), progress=False)
    assert res.plan is not None and res.plan.epochs == 2
    assert len(calls) == 1 and res.epochs_run == 1 and res.stopped_early
    assert res.last_eval is not None  # the early last epoch validates though val_every=5
    assert res.last_eval.every_class
    ckpt = torch.load(res.last, weights_only=True)
    assert ckpt["epoch"] == 0 and ckpt["planned_epochs"] == 1
    assert np.isfinite(ckpt["metrics"]["map50"])
    monkeypatch.setattr(loop, "must_stop", lambda *a: pytest.fail("resumed run re-planned"))
    again = loop.train(_cfg(synth_root, tmp_path / "run", *args), resume=True, progress=False)
    assert again.epochs_run == 0  # the stop is kept: --resume does not train past it


def test_images_without_boxes_train_and_validate(tmp_path):
    from vlink.training.loop import train
    from vlink.training.toy_data import write_toy_dataset

    root = write_toy_dataset(tmp_path / "toy", {"train": 10, "val": 5}, seed=1, empty_every=2)
    res = train(_cfg(root, tmp_path / "run", "limit_train=10", "batch_size=5"), progress=False)
    assert np.isfinite(res.last_loss) and res.last_eval is not None
    assert res.last_eval.n_images == 5


def test_extra_training_splits_join_and_held_out_scenes_are_refused(synth_root, tmp_path, capsys):
    from vlink.cli import main
    from vlink.training.loop import train
    from vlink.training.toy_data import write_toy_split

    extra = write_toy_split(tmp_path / "extra" / "train", 4, np.random.default_rng(2))
    cfg = _cfg(synth_root, tmp_path / "run", "limit_train=18", f"extra_train=[{extra}]")
    res = train(cfg, progress=True)
    assert "on 18 images from 2 splits" in capsys.readouterr().out  # 16 synth + 2 toy frames
    assert np.isfinite(res.last_loss)
    saved = torch.load(res.last, weights_only=True)["train_config"]
    assert saved["extra_train"] == [str(extra)]
    from vlink.errors import ConfigError

    with pytest.raises(
        ConfigError, match=r"--resume: extra_train has 0 split\(s\) but the run .* made with 1"
    ):
        train(_cfg(synth_root, tmp_path / "run", "limit_train=18"), resume=True, progress=False)
    args = ["train", "--data", str(synth_root), "--out", str(tmp_path / "o")]
    for bad, says in [
        (synth_root / "val", "both a training and a held-out split"),
        (tmp_path / "extra", "extra_train: '"),  # the dataset folder, not its split
    ]:
        assert main([*args, f"extra_train={bad}"]) == 2  # one path needs no brackets
        err = capsys.readouterr().err
        assert says in err and len(err.strip().splitlines()) == 1


def test_resume_follows_the_data_not_its_folder(tmp_path, capsys):
    """--resume goes on from a moved copy of the run's dataset and refuses another one,
    whether its training or its validation split differs; a checkpoint written before
    fingerprints resumes unchecked."""
    import shutil

    from vlink.cli import main
    from vlink.detector.checkpoint import save_checkpoint
    from vlink.training.loop import train
    from vlink.training.toy_data import write_toy_dataset

    a = write_toy_dataset(tmp_path / "a", {"train": 8, "val": 4}, seed=1)
    b = write_toy_dataset(tmp_path / "b", {"train": 8, "val": 4}, seed=2)
    out = tmp_path / "run"
    first = train(_cfg(a, out), progress=False)
    saved = torch.load(first.last, weights_only=True)["data"]
    assert len(saved["train"]) == 1 and len(saved["val"]) == 64  # sha256 hex digests
    mixed = tmp_path / "mixed"
    shutil.copytree(a / "train", mixed / "train")
    shutil.copytree(b / "val", mixed / "val")
    args = [
        "train",
        "--out",
        str(out),
        "--resume",
        "epochs=2",
        "batch_size=4",
        "limit_train=8",
        "model.input_size=[256,224]",
        "model.width=0.25",
        "compile=false",
    ]
    for data, says in [
        (b, f"training split '{b / 'train'}'"),
        (mixed, f"validation split '{mixed / 'val'}'"),
    ]:
        assert main([*args[:1], "--data", str(data), *args[1:]]) == 2
        err = capsys.readouterr().err.strip()
        assert says in err and "annotations.json differs" in err and len(err.splitlines()) == 1
    moved = tmp_path / "moved"
    shutil.copytree(a, moved)
    again = train(_cfg(moved, out, "epochs=2"), resume=True, progress=False)
    assert again.epochs_run == 1
    ckpt = torch.load(again.last, weights_only=True)
    ckpt.pop("data")  # as a checkpoint from before fingerprints
    save_checkpoint(again.last, ckpt)
    assert train(_cfg(b, out, "epochs=3"), resume=True, progress=False).epochs_run == 1


def test_cli_reports_bad_input_in_one_line(tmp_path, capsys):
    from vlink.cli import main

    assert main(["train", "--data", str(tmp_path), "epochs=0"]) == 2
    assert "epochs" in capsys.readouterr().err
    assert main(["train", "--data", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert "not a dataset split" in capsys.readouterr().err
    assert main(["val", "--model", str(tmp_path / "missing.onnx"), "--data", str(tmp_path)]) == 2
    assert main(["export", "--out", str(tmp_path / "x.onnx")]) == 2
    assert "checkpoint" in capsys.readouterr().err


def test_val_reads_any_case_of_onnx_and_refuses_p_r_below_the_collected_scores(tmp_path, capsys):
    import shutil

    from vlink.cli import main
    from vlink.training.toy_data import write_toy_dataset

    root = write_toy_dataset(tmp_path / "toy", {"val": 2}, seed=3)
    model = shutil.copy(default_path("models/yolov2_balls.onnx"), tmp_path / "Model.ONNX")
    args = ["val", "--model", str(model), "--data", str(root / "val"), "errors=0"]
    assert main([*args, "--out", str(tmp_path / "r.json")]) == 0
    assert json.loads((tmp_path / "r.json").read_text())["n_images"] == 2
    capsys.readouterr()
    assert main([*args, "conf_threshold=0.0005"]) == 2
    err = capsys.readouterr().err.strip()
    assert "conf_threshold=0.0005 is below eval_conf=0.001" in err and len(err.splitlines()) == 1


def test_empty_splits_and_folder_outputs_are_refused_before_any_work(tmp_path, capsys):
    """A split left empty by a small --frames, and an --out that is a folder: one line each,
    before the work (an evaluation's report used to be lost to a traceback at the end)."""
    import shutil

    from vlink.cli import main
    from vlink.training.toy_data import write_toy_dataset

    root = write_toy_dataset(tmp_path / "toy", {"train": 2, "val": 2, "test": 0}, seed=3)
    model = shutil.copy(default_path("models/yolov2_balls.onnx"), tmp_path / "m.onnx")
    folder = tmp_path / "a_folder.json"  # a folder named as a report
    folder.mkdir()
    cases = [
        (["val", "--model", str(model), "--data", str(root / "test")], "has no images"),
        (["eval-loc", "--data", str(root / "test"), "--out", str(tmp_path / "l")],
         "has no images"),
        (["val", "--model", str(model), "--data", str(root / "val"), "--out", str(folder)],
         "is a folder"),
        (["export", "--checkpoint", str(tmp_path / "x.pt"), "--out", str(tmp_path / "m.pt")],
         "must end in .onnx"),
    ]  # fmt: skip
    for args, message in cases:
        assert main(args) == 2, args
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1, err
    assert list(folder.iterdir()) == []
    empty_val = write_toy_dataset(tmp_path / "toy2", {"train": 2, "val": 0, "test": 0}, seed=3)
    assert main(["train", "--data", str(empty_val), "--out", str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err.strip()
    assert "validation split" in err and "has no images" in err, err


def test_default_val_reports_never_overwrite_each_other(tmp_path, monkeypatch):
    from vlink.training.val_job import default_report

    monkeypatch.chdir(tmp_path)
    model = Path("models/yolov2_balls.onnx")
    a = default_report(model, tmp_path / "balls" / "test")
    b = default_report(model, tmp_path / "balls_shifted" / "test")
    assert a != b and a == Path("runs/val/yolov2_balls-balls-test.json")
    assert default_report(model, tmp_path / "balls" / "test" / ".") == a
    a.parent.mkdir(parents=True)
    a.write_text("{}")  # a report of an earlier run (or of another run's best.pt)
    assert (
        default_report(model, tmp_path / "balls" / "test").name == "yolov2_balls-balls-test-2.json"
    )
