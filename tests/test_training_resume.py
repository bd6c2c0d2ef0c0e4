"""What ``vlink train --resume`` and a fresh run do with an output folder and a checkpoint.

A resume continues only the run it was made by (same samples, network, optimiser, data),
float16's loss scale and the EMA of the weights (the shipped ones) resume with it, a stop
between two writes loses neither the best model nor a log row, a fresh run never overwrites
an earlier one, a diverged loss stops the run, and a run resumed under a time limit times
its validation before relying on it.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

from vlink.config import load_config
from vlink.errors import ConfigError, DataError, TrainingError
from vlink.jobs import default_path
from vlink.training import loop
from vlink.training.config import TrainConfig
from vlink.training.toy_data import smoke_config

torch.set_num_threads(2)


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    from vlink.training.toy_data import write_toy_dataset

    return write_toy_dataset(tmp_path_factory.mktemp("toy"), {"train": 8, "val": 3}, seed=4)


def _cfg(data, out, *extra):
    """The smoke-test config without a time limit (the last test adds one)."""
    return smoke_config(data, out, "time_limit=null", *extra)


def _epochs_logged(out) -> list[int]:
    with (out / "results.csv").open() as f:
        return [int(r["epoch"]) for r in csv.DictReader(f)]


class Stop(Exception):
    """The process dying at a chosen point."""


def test_every_shipped_training_config_loads():
    for path in sorted(default_path("configs/train").glob("*.yaml")):
        cfg = load_config(TrainConfig, path, [])
        assert cfg.epochs >= 1, path


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("augment.min_box", "0.5"),
        ("anchor_seed", "-1"),
        ("seed", str(2**64)),
        ("post.conf_threshold", "0.0005"),  # below eval_conf: P and R could not be counted
    ],
)
def test_config_values_the_libraries_refuse_are_refused_first(toy, tmp_path, key, value):
    with pytest.raises(ConfigError, match=key.split(".")[-1]):
        _cfg(toy, tmp_path, f"{key}={value}")


def test_resume_refuses_another_network_optimiser_or_sample_stream(toy, tmp_path):
    out = tmp_path / "run"
    loop.train(_cfg(toy, out), progress=False)
    for override, says in [
        ("model.width=0.5", "model.width=0.5 but the run"),
        ("model.num_anchors=3", "model.num_anchors=3"),
        ("optim.name=sgd", "optim.name=sgd"),
        ("model.input_size=[320,288]", "model.input_size=[320, 288]"),
        ("augment.flip_lr=0", "augment.flip_lr=0"),
        ("multiscale=1", "multiscale=1"),
        ("optim.lr=0.001", "optim.lr=0.001"),  # the optimiser state would overrule it
        ("limit_val=1", "limit_val=1 but the run"),  # best_map was measured on all 3
    ]:
        with pytest.raises(ConfigError, match=r"^--resume: ") as err:
            loop.train(_cfg(toy, out, "epochs=2", override), resume=True, progress=False)
        assert says in str(err.value) and "\n" not in str(err.value), override
    # what may change: the length, the loss's weights, the machine's settings
    again = loop.train(
        _cfg(toy, out, "epochs=2", "loss.noobject_scale=2", "threads=1"),
        resume=True,
        progress=False,
    )
    assert again.epochs_run == 1 and _epochs_logged(out) == [1, 2]


def test_a_moved_copy_of_an_extra_split_resumes(toy, tmp_path):
    import shutil

    from vlink.training.toy_data import write_toy_split

    extra = write_toy_split(tmp_path / "extra" / "train", 4, np.random.default_rng(9))
    out = tmp_path / "run"
    loop.train(_cfg(toy, out, "limit_train=12", f"extra_train=[{extra}]"), progress=False)
    moved = shutil.copytree(extra, tmp_path / "moved" / "train")
    again = loop.train(
        _cfg(toy, out, "limit_train=12", "epochs=2", f"extra_train=[{moved}]"),
        resume=True,
        progress=False,
    )
    assert again.epochs_run == 1
    with pytest.raises(ConfigError, match=r"extra_train has 0 split\(s\) but the run"):
        loop.train(_cfg(toy, out, "limit_train=12", "epochs=3"), resume=True, progress=False)


def test_a_fresh_run_never_overwrites_an_earlier_one(toy, tmp_path, capsys):
    from vlink.cli import main

    out = tmp_path / "run"
    first = loop.train(_cfg(toy, out), progress=False)
    before = first.last.read_bytes()
    with pytest.raises(ConfigError, match=r"holds a run .*give --resume to continue it"):
        loop.train(_cfg(toy, out, "seed=1"), progress=False)
    assert first.last.read_bytes() == before
    args = ["train", "--data", str(toy), "--out", str(out), "compile=false", "limit_train=8"]
    assert main(args) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    first.last.unlink()  # a run that lost its last.pt still keeps its best.pt and its log
    best, log = (out / "best.pt").read_bytes(), (out / "results.csv").read_bytes()
    with pytest.raises(ConfigError, match=r"holds a run's results.csv \(without the last.pt"):
        loop.train(_cfg(toy, out, "seed=1"), progress=False)
    assert (out / "best.pt").read_bytes() == best and (out / "results.csv").read_bytes() == log
    (out / "results.csv").unlink()  # a best.pt alone: a run stopped inside its first epoch
    assert loop.train(_cfg(toy, out, "seed=1"), progress=False).epochs_run >= 1


def test_a_second_run_into_a_folder_in_use_is_refused(toy, tmp_path, capsys):
    """Two trainings into one --out had both exited 0, the first's figures printed and the
    second's files left on disk. The folder's lock refuses the second, in one line, and
    is let go when its holder ends."""
    from vlink.cli import main
    from vlink.io import hold_folder

    out = tmp_path / "run"
    out.mkdir()
    held = hold_folder(out, "vlink train")  # the first run, still training
    (out / "last.pt").write_bytes(b"its first epoch")  # in use, not "give --resume"
    with pytest.raises(DataError, match=r"in use by another vlink train"):
        loop.train(_cfg(toy, out), progress=False)
    with pytest.raises(DataError, match=r"in use by another vlink train"):
        loop.train(_cfg(toy, out), resume=True, progress=False)
    (out / "last.pt").unlink()
    args = ["train", "--data", str(toy), "--out", str(out), "compile=false", "limit_train=8"]
    assert main(args) == 2
    assert "in use by another vlink train" in capsys.readouterr().err.strip()
    assert not (out / "results.csv").exists()
    held.close()
    assert loop.train(_cfg(toy, out), progress=False).epochs_run >= 1


def test_a_resume_with_nothing_to_resume_leaves_no_folder_behind(toy, tmp_path):
    out = tmp_path / "never" / "run"
    with pytest.raises(DataError, match=r"nothing to resume: .*last\.pt' does not exist"):
        loop.train(_cfg(toy, out), resume=True, progress=False)
    assert not (tmp_path / "never").exists()


def test_a_corrupt_validation_image_is_refused_before_training(toy, tmp_path):
    """It had been found at the first validation (``val_every`` epochs into the run)."""
    import shutil

    from vlink.data.dataset import DatasetSplit

    data = tmp_path / "data"
    shutil.copytree(toy, data)
    val = DatasetSplit(data / "val")
    bad = val.root / val.images[2]["file_name"]
    bad.write_bytes(bad.read_bytes()[:100])  # a truncated PNG
    out = tmp_path / "never" / "run"
    with pytest.raises(DataError, match=rf"^validation split: .*{bad.name}.*before training\)$"):
        loop.train(_cfg(data, out), progress=False)
    assert not (tmp_path / "never").exists()
    with pytest.raises(DataError, match="validation split"):  # the images scored are checked
        loop.train(_cfg(data, out, "limit_val=3"), progress=False)
    loop.train(_cfg(data, out, "limit_val=2"), progress=False)  # the first two are whole


def test_a_stop_between_checkpoint_and_log_loses_no_row(toy, tmp_path, monkeypatch):
    out = tmp_path / "run"
    real = loop.append_row

    def dies_at_epoch_2(path, row):
        if row["epoch"] == 2:
            raise Stop
        real(path, row)

    monkeypatch.setattr(loop, "append_row", dies_at_epoch_2)
    with pytest.raises(Stop):
        loop.train(_cfg(toy, out, "epochs=2", "val_every=1"), progress=False)
    assert _epochs_logged(out) == [1]
    monkeypatch.setattr(loop, "append_row", real)
    curves = (out / "curves.png").read_bytes()  # of epoch 1 alone
    again = loop.train(_cfg(toy, out, "epochs=2", "val_every=1"), resume=True, progress=False)
    assert again.epochs_run == 0 and _epochs_logged(out) == [1, 2]  # row 2 from last.pt
    assert (out / "curves.png").read_bytes() != curves  # drawn again with it


def test_best_pt_is_on_disk_before_last_pt_names_it(toy, tmp_path, monkeypatch):
    """A stop between the two checkpoints of an epoch redoes that epoch on --resume; the
    best model's file is never older than the best_map that last.pt records."""
    out = tmp_path / "run"
    fits = iter([0.1, 0.5, 0.5, 0.3])  # validations of epochs 1, 2, 2 (redone), 3

    class Eval:
        def __init__(self):
            self.map50_95 = next(fits)
            self.map50, self.precision, self.recall = self.map50_95, 1.0, 1.0

    monkeypatch.setattr(loop, "validate", lambda *a, **k: Eval())
    real = loop.save_checkpoint
    calls = []

    def dies_writing_last_of_epoch_2(path, state):
        calls.append((path.name, state["epoch"]))
        if path.name == "last.pt" and state["epoch"] == 1 and len(calls) < 5:
            raise Stop
        real(path, state)

    monkeypatch.setattr(loop, "save_checkpoint", dies_writing_last_of_epoch_2)
    cfg = _cfg(toy, out, "epochs=3", "val_every=1")
    with pytest.raises(Stop):
        loop.train(cfg, progress=False)
    assert calls == [("best.pt", 0), ("last.pt", 0), ("best.pt", 1), ("last.pt", 1)]
    again = loop.train(cfg, resume=True, progress=False)
    assert again.epochs_run == 2 and _epochs_logged(out) == [1, 2, 3]
    best = torch.load(out / "best.pt", weights_only=True)
    last = torch.load(out / "last.pt", weights_only=True)
    assert best["epoch"] == 1 and best["metrics"]["map50_95"] == last["best_map"] == 0.5


def test_float16_loss_scale_resumes_with_the_run(toy, tmp_path, monkeypatch):
    """float16 with a GradScaler (CUDA's path), run on the CPU: a run resumed after epoch 1
    ends with the weights of the run that was not stopped, loss scale included."""
    real_scaler = torch.amp.GradScaler
    monkeypatch.setattr(loop, "autocast_dtype", lambda cfg, device: torch.float16)
    monkeypatch.setattr(  # a low first scale, so that steps are taken as well as skipped
        torch.amp,
        "GradScaler",
        lambda device, enabled: real_scaler("cpu", init_scale=2.0**12, enabled=enabled),
    )
    args = ("epochs=2", "limit_val=1", "ema_decay=0")
    whole = loop.train(_cfg(toy, tmp_path / "whole", *args), progress=False)
    loop.train(
        _cfg(toy, tmp_path / "parts", "epochs=1", "limit_val=1", "ema_decay=0"), progress=False
    )
    first = torch.load(tmp_path / "parts" / "last.pt", weights_only=True)
    assert first["scaler"]["scale"] != 2.0**12  # the run moved its scale: there is state
    assert first["optimizer"]["state"]  # and it stepped
    parts = loop.train(_cfg(toy, tmp_path / "parts", *args), resume=True, progress=False)
    a = torch.load(whole.last, weights_only=True)
    b = torch.load(parts.last, weights_only=True)
    assert a["scaler"] == b["scaler"]
    assert all(torch.equal(a["raw_model"][k], b["raw_model"][k]) for k in a["raw_model"])


def test_a_diverged_loss_stops_the_run_and_keeps_the_last_epoch(toy, tmp_path, monkeypatch, capsys):
    from vlink.cli import main

    out = tmp_path / "run"
    first = loop.train(_cfg(toy, out), progress=False)
    kept = first.last.read_bytes()
    real = loop.optimise_step

    def nan_loss(*args):
        loss, parts = real(*args)
        return loss * float("nan"), parts

    monkeypatch.setattr(loop, "optimise_step", nan_loss)
    with pytest.raises(TrainingError, match=r"diverged: loss nan at epoch 2, step 1 .* epoch 1"):
        loop.train(_cfg(toy, out, "epochs=2"), resume=True, progress=False)
    assert first.last.read_bytes() == kept
    with pytest.raises(TrainingError, match=r"at epoch 1, step 1 .* no epoch ended"):
        loop.train(_cfg(toy, tmp_path / "fresh"), progress=False)
    assert not (tmp_path / "fresh" / "last.pt").exists()
    args = [
        "train",
        "--data",
        str(toy),
        "--out",
        str(out),
        "--resume",
        "epochs=2",
        "compile=false",
        "limit_train=8",
        "batch_size=4",
        "model.input_size=[256,224]",
        "model.width=0.25",
    ]
    assert main(args) == 2
    assert "training diverged" in capsys.readouterr().err


def test_a_run_resumed_under_a_time_limit_times_its_validation(toy, tmp_path, monkeypatch):
    out = tmp_path / "run"
    real_plot = loop.plot_curves

    def dies_after_epoch_1(csv_path, png_path):
        raise Stop

    monkeypatch.setattr(loop, "plot_curves", dies_after_epoch_1)
    with pytest.raises(Stop):
        loop.train(_cfg(toy, out, "epochs=3", "val_every=5"), progress=False)
    assert torch.load(out / "last.pt", weights_only=True)["val_seconds"] == 0.0
    monkeypatch.setattr(loop, "plot_curves", real_plot)
    timed = []
    real_timer = loop.validation_seconds
    monkeypatch.setattr(loop, "validation_seconds", lambda *a: timed.append(1) or real_timer(*a))
    seen = []
    real_stop = loop.must_stop
    monkeypatch.setattr(loop, "must_stop", lambda *a: seen.append(a[3]) or real_stop(*a))
    loop.train(
        _cfg(toy, out, "epochs=3", "val_every=5", "time_limit=5"), resume=True, progress=False
    )
    assert timed == [1] and seen and all(v > 0 for v in seen)


def _tiny_net() -> torch.nn.Module:
    with torch.random.fork_rng():
        torch.manual_seed(0)
        return torch.nn.Sequential(torch.nn.Conv2d(3, 4, 3), torch.nn.BatchNorm2d(4))


def test_model_ema_follows_its_ramp_and_copies_integer_buffers():
    """theta_ema <- d_t theta_ema + (1 - d_t) theta, d_t = decay (1 - exp(-t / tau)), for
    parameters and float buffers (BN statistics) alike; integer buffers are copied."""
    import math

    from vlink.training.ema import ModelEMA

    net = _tiny_net()
    ema = ModelEMA(net, decay=0.9, tau=2.0)
    expected = {k: v.clone() for k, v in net.state_dict().items()}
    net.train()
    for t in (1, 2, 3):
        with torch.no_grad():
            for p in net.parameters():
                p.add_(0.1 * t)
        net(torch.randn(2, 3, 5, 5))  # moves running_mean / running_var, counts a batch
        ema.update(net)
        d = 0.9 * (1 - math.exp(-t / 2.0))
        for k, v in net.state_dict().items():
            if v.dtype.is_floating_point:
                expected[k] = d * expected[k] + (1 - d) * v
            else:
                expected[k] = v.clone()
        got = ema.ema.state_dict()
        for k in expected:
            assert torch.allclose(got[k], expected[k], atol=1e-6), (t, k)
    assert ema.updates == 3 and int(got["1.num_batches_tracked"]) == 3
    assert not ema.ema.training and not any(p.requires_grad for p in ema.ema.parameters())


def test_model_ema_state_round_trip_continues_exactly():
    """An EMA loaded from another's state_dict (what --resume does) goes on value for value:
    the averaged weights and the step count of the ramp both come back."""
    from vlink.training.ema import ModelEMA

    net = _tiny_net()
    a = ModelEMA(net, decay=0.99, tau=5.0)
    for _ in range(4):
        with torch.no_grad():
            for p in net.parameters():
                p.mul_(1.1)
        a.update(net)
    b = ModelEMA(_tiny_net(), decay=0.99, tau=5.0)  # a fresh one, as a resumed run builds
    b.load_state_dict(a.state_dict())
    for e in (a, b):
        e.update(net)
    assert a.updates == b.updates == 5
    sa, sb = a.ema.state_dict(), b.ema.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


def test_resume_restores_the_ema_so_the_shipped_weights_are_the_uninterrupted_run_s(toy, tmp_path):
    """The weights a checkpoint ships (``model``: the EMA's, what ``vlink export`` writes)
    of a run resumed after epoch 1 of 2 are those of the run that was not stopped, bit for
    bit, and so is the EMA's state (its ramp's step count included). An EMA left at its
    fresh copy on --resume (its ramp restarted too) differs by up to 4e-3 here while the raw
    weights match."""
    args = ("epochs=2", "limit_val=1", "ema_decay=0.998")
    whole = loop.train(_cfg(toy, tmp_path / "whole", *args), progress=False)
    loop.train(_cfg(toy, tmp_path / "parts", "epochs=1", "limit_val=1", "ema_decay=0.998"),
               progress=False)  # fmt: skip
    parts = loop.train(_cfg(toy, tmp_path / "parts", *args), resume=True, progress=False)
    assert parts.epochs_run == 1
    a = torch.load(whole.last, weights_only=True)
    b = torch.load(parts.last, weights_only=True)
    assert all(torch.equal(a["raw_model"][k], b["raw_model"][k]) for k in a["raw_model"])
    assert a["ema"]["updates"] == b["ema"]["updates"] == 4  # 2 epochs of 2 steps
    differ = [k for k in a["model"] if not torch.equal(a["model"][k], b["model"][k])]
    assert not differ, differ
    from vlink.detector.checkpoint import model_from_checkpoint

    shipped_a, shipped_b = (model_from_checkpoint(c)[0].state_dict() for c in (a, b))
    assert all(torch.equal(shipped_a[k], shipped_b[k]) for k in shipped_a)
