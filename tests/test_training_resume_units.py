"""The pieces of ``vlink train --resume`` one at a time, without a training loop.

:mod:`vlink.training.resume` (which config keys and data a resume must keep, which folder a
fresh run refuses, what a checkpoint restores, the log row a stopped run left out) and
:mod:`vlink.training.ema` (the ramped moving average of the weights and its state), each
checked on small configs, tiny torch modules and files in a temporary folder.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from types import SimpleNamespace

import pytest
import torch
from torch import nn

from vlink.data.dataset import DatasetSplit
from vlink.detector.checkpoint import load_checkpoint, save_checkpoint
from vlink.errors import ConfigError, DataError
from vlink.training.config import TrainConfig
from vlink.training.curves import append_row, read_rows
from vlink.training.ema import ModelEMA
from vlink.training.resume import (
    RESUME_KEYS,
    Restored,
    _first_difference,
    _lookup,
    _typed,
    check_resumable,
    check_same_data,
    checkpoint_to_resume,
    data_fingerprint,
    log_last_epoch,
    restore,
    split_fingerprint,
)

WHERE = "/runs/a/last.pt"


def _saved(cfg: TrainConfig) -> dict:
    """``cfg`` as a checkpoint's ``train_config`` holds it."""
    return cfg.model_dump(mode="json")


def _split(root, name: str = "cube") -> DatasetSplit:
    """A real split on disk: an ``annotations.json`` without images, of one class ``name``."""
    root.mkdir(parents=True, exist_ok=True)
    coco = {"images": [], "annotations": [], "categories": [{"id": 1, "name": name}]}
    (root / "annotations.json").write_text(json.dumps(coco), encoding="utf-8")
    return DatasetSplit(root)


# --- _lookup, _first_difference, _typed -----------------------------------------------


def test_lookup_follows_a_dotted_key_and_raises_keyerror_off_the_tree():
    config = {"a": {"b": {"c": 3}}, "d": 4}
    assert _lookup(config, "d") == 4
    assert _lookup(config, "a.b.c") == 3
    assert _lookup(config, "a.b") == {"c": 3}
    with pytest.raises(KeyError):
        _lookup(config, "a.x")
    with pytest.raises(KeyError):
        _lookup(config, "a.b.z")


def test_first_difference_names_the_first_differing_leaf_by_its_dotted_key():
    now = {"x": 1, "y": {"p": 2, "q": [1, 2]}, "z": 5}
    assert _first_difference("k", now, dict(now)) is None
    assert _first_difference("k", now, {"x": 1, "y": {"p": 2, "q": [1, 3]}, "z": 6}) == (
        "k.y.q",
        [1, 2],
        [1, 3],
    )
    assert _first_difference("k", now, {"x": 1, "y": {"p": 2, "q": [1, 2]}, "z": 6}) == (
        "k.z",
        5,
        6,
    )
    # leaves compared in the saved config's order: the first one it lists that differs
    assert _first_difference("k", {"a": 1, "b": 2}, {"b": 3, "a": 4}) == ("k.b", 2, 3)
    assert _first_difference("k", 1, 1) is None
    assert _first_difference("k", 1, 2) == ("k", 1, 2)


def test_first_difference_skips_keys_the_saved_config_lacks_and_compares_the_rest():
    now = {"old": 1, "new": {"deep": 9}, "sub": {"old": 1, "new": 2}}
    assert _first_difference("k", now, {"old": 1, "sub": {"old": 1}}) is None
    assert _first_difference("k", now, {"old": 1, "sub": {"old": 7}}) == ("k.sub.old", 1, 7)
    # a key only the saved config has is not one the current config can differ in
    assert _first_difference("k", {"a": 1}, {"gone": 2, "a": 1}) is None
    assert _first_difference("k", {"a": 1}, {"gone": 2, "a": 3}) == ("k.a", 1, 3)


def test_first_difference_of_a_dict_and_a_leaf_is_that_key():
    assert _first_difference("k", {"a": 1}, 5) == ("k", {"a": 1}, 5)
    assert _first_difference("k", 5, {"a": 1}) == ("k", 5, {"a": 1})
    assert _first_difference("k", {}, {}) is None


def test_typed_writes_a_value_as_an_override_takes_it():
    assert _typed("adamw") == "adamw"
    assert _typed("1") == "1"
    assert _typed(None) == "null"
    assert _typed(True) == "true"
    assert _typed(3) == "3"
    assert _typed(0.5) == "0.5"
    assert _typed([416, 352]) == "[416, 352]"


# --- check_resumable ------------------------------------------------------------------

#: one change per key of RESUME_KEYS: the config's fields, the dotted leaf, the values typed
CHANGES = {
    "seed": ({"seed": 1}, "seed", "1", "0"),
    "batch_size": ({"batch_size": 8}, "batch_size", "8", "16"),
    "limit_train": ({"limit_train": 5}, "limit_train", "5", "null"),
    "multiscale": ({"multiscale": 1}, "multiscale", "1", "0"),
    "augment": ({"augment": {"hue": 0.1}}, "augment.hue", "0.1", "0.015"),
    "model": ({"model": {"width": 0.5}}, "model.width", "0.5", "0.25"),
    "optim": ({"optim": {"name": "sgd"}}, "optim.name", "sgd", "adamw"),
    "limit_val": ({"limit_val": 3}, "limit_val", "3", "null"),
    "eval_conf": ({"eval_conf": 0.01}, "eval_conf", "0.01", "0.001"),
    "eval_every_class": ({"eval_every_class": True}, "eval_every_class", "true", "false"),
}


def test_changes_cover_every_resume_key():
    assert tuple(CHANGES) == RESUME_KEYS


@pytest.mark.parametrize("key", RESUME_KEYS)
def test_check_resumable_refuses_each_resume_key_changed_naming_leaf_and_both_values(key):
    fields, leaf, mine, theirs = CHANGES[key]
    changed = TrainConfig.model_validate(fields)
    saved = _saved(TrainConfig())
    expected = (
        f"--resume: {leaf}={mine} but the run in {WHERE!r} was made with {leaf}={theirs}: "
        "give its value (a resumed run goes on with the run's samples, network, optimiser "
        "and validation)"
    )
    with pytest.raises(ConfigError) as e:
        check_resumable(changed, saved, WHERE)
    assert str(e.value) == expected
    # the other way round: the saved run had the changed value
    with pytest.raises(ConfigError, match=re.escape(f"{leaf}={theirs} but the run")):
        check_resumable(TrainConfig(), _saved(changed), WHERE)


def test_check_resumable_accepts_the_same_config_and_changes_outside_resume_keys():
    saved = _saved(TrainConfig())
    check_resumable(TrainConfig(), saved, WHERE)
    for other in (
        {"epochs": 3},
        {"ema_decay": 0.5},
        {"workers": 2},
        {"device": "cpu"},
        {"val_every": 2},
        {"anchor_seed": 4},
        {"loss": {"noobject_scale": 0.25}},
        {"post": {"nms_iou": 0.3}},
    ):
        check_resumable(TrainConfig.model_validate(other), saved, WHERE)


def test_check_resumable_skips_keys_the_saved_config_lacks_and_checks_the_ones_after():
    saved = _saved(TrainConfig())
    del saved["seed"]  # the first of RESUME_KEYS
    del saved["optim"]["name"]
    check_resumable(TrainConfig(seed=3, optim={"name": "sgd"}), saved, WHERE)
    # a key missing before it does not end the check of the last one
    with pytest.raises(ConfigError, match=r"eval_every_class=true but"):
        check_resumable(TrainConfig(seed=3, eval_every_class=True), saved, WHERE)
    # nothing saved at all: nothing to compare
    check_resumable(TrainConfig(seed=5, batch_size=2), {}, WHERE)


def test_check_resumable_refuses_another_count_of_extra_train_splits(tmp_path):
    saved = _saved(TrainConfig())
    cfg = TrainConfig(extra_train=(tmp_path / "x", tmp_path / "y"))
    with pytest.raises(ConfigError) as e:
        check_resumable(cfg, saved, WHERE)
    assert str(e.value) == (
        f"--resume: extra_train has 2 split(s) but the run in {WHERE!r} was made with 0: "
        "give its extra_train"
    )
    with pytest.raises(ConfigError, match=r"extra_train has 0 split\(s\) .* made with 2"):
        check_resumable(TrainConfig(), _saved(cfg), WHERE)
    # the same count on other paths resumes (the data is compared by fingerprint)
    check_resumable(cfg, _saved(TrainConfig(extra_train=(tmp_path / "u", tmp_path / "v"))), WHERE)
    # a saved config without extra_train is taken to have the current count
    del saved["extra_train"]
    check_resumable(cfg, saved, WHERE)


# --- fingerprints and check_same_data -------------------------------------------------


def test_split_fingerprint_is_the_sha256_of_the_annotation_file(tmp_path):
    a = _split(tmp_path / "a", "c2")
    expected = hashlib.sha256((tmp_path / "a" / "annotations.json").read_bytes()).hexdigest()
    assert split_fingerprint(a) == expected
    # a byte-identical copy elsewhere keeps it; another file does not
    b = tmp_path / "moved" / "b"
    b.mkdir(parents=True)
    (b / "annotations.json").write_bytes((tmp_path / "a" / "annotations.json").read_bytes())
    assert split_fingerprint(DatasetSplit(b)) == expected
    assert split_fingerprint(_split(tmp_path / "c", "c3")) != expected


def test_data_fingerprint_lists_training_splits_in_order_and_the_validation_split(tmp_path):
    t1, t2, v = (_split(tmp_path / n, n) for n in ("t1", "t2", "v"))
    fp = data_fingerprint([t1, t2], v)
    assert fp == {
        "train": [split_fingerprint(t1), split_fingerprint(t2)],
        "val": split_fingerprint(v),
    }
    assert data_fingerprint([t2, t1], v)["train"] == fp["train"][::-1]
    assert data_fingerprint([], v) == {"train": [], "val": fp["val"]}


def _fake(root: str):
    return SimpleNamespace(root=root)


def test_check_same_data_without_a_saved_fingerprint_checks_nothing():
    now = {"train": ["a" * 64], "val": "b" * 64}
    for saved in (None, {}):
        check_same_data(now, saved, [_fake("/t")], _fake("/v"), WHERE)


def test_check_same_data_accepts_the_same_fingerprints():
    fp = {"train": ["a" * 64, "c" * 64], "val": "b" * 64}
    check_same_data(fp, dict(fp), [_fake("/t"), _fake("/u")], _fake("/v"), WHERE)


def test_check_same_data_names_the_training_split_that_differs():
    now = {"train": ["1" * 64, "2" * 64], "val": "3" * 64}
    saved = {"train": ["1" * 64, "4" * 30 + "5" * 34], "val": "3" * 64}
    with pytest.raises(ConfigError) as e:
        check_same_data(now, saved, [_fake("/t0"), _fake("/t1")], _fake("/v"), WHERE)
    assert str(e.value) == (
        f"--resume: the training split '/t1' is not the one the run in {WHERE!r} was made "
        f"with (its annotations.json differs, sha256 {'2' * 12} vs {'4' * 12}): give the "
        "run's --data"
    )


def test_check_same_data_names_the_validation_split_that_differs():
    now = {"train": ["1" * 64], "val": "3" * 64}
    saved = {"train": ["1" * 64], "val": "6" * 64}
    with pytest.raises(ConfigError) as e:
        check_same_data(now, saved, [_fake("/t0")], _fake("/val"), WHERE)
    assert str(e.value) == (
        f"--resume: the validation split '/val' is not the one the run in {WHERE!r} was made "
        f"with (its annotations.json differs, sha256 {'3' * 12} vs {'6' * 12}): give the "
        "run's --data"
    )


def test_check_same_data_does_not_compare_a_fingerprint_of_another_split_count():
    """The counts agree once check_resumable passed; another count is a caller's error, not
    a prefix to compare."""
    now = {"train": ["1" * 64, "2" * 64], "val": "3" * 64}
    saved = {"train": ["1" * 64], "val": "3" * 64}
    with pytest.raises(ValueError):
        check_same_data(now, saved, [_fake("/t0"), _fake("/t1")], _fake("/v"), WHERE)


# --- checkpoint_to_resume -------------------------------------------------------------


@pytest.fixture
def data(tmp_path):
    train, val = _split(tmp_path / "data" / "train"), _split(tmp_path / "data" / "val", "ball")
    return [train], val, data_fingerprint([train], val)


def test_a_fresh_run_refuses_a_folder_with_a_last_pt(tmp_path, data):
    train, val, fp = data
    out = tmp_path / "out"
    out.mkdir()
    (out / "last.pt").write_bytes(b"x")
    with pytest.raises(ConfigError) as e:
        checkpoint_to_resume(TrainConfig(), out / "last.pt", False, fp, train, val)
    assert str(e.value) == (
        f"{str(out)!r} holds a run (last.pt): give --resume to continue it, or another "
        "--out for a new one"
    )


def test_a_fresh_run_refuses_a_folder_with_a_results_csv_only(tmp_path, data):
    train, val, fp = data
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.csv").write_text("epoch\n1\n")
    (out / "best.pt").write_bytes(b"x")
    with pytest.raises(ConfigError) as e:
        checkpoint_to_resume(TrainConfig(), out / "last.pt", False, fp, train, val)
    assert str(e.value) == (
        f"{str(out)!r} holds a run's results.csv (without the last.pt a --resume needs): "
        "give another --out, or move its files away"
    )


def test_a_fresh_run_in_a_clean_folder_or_beside_a_best_pt_starts_from_nothing(tmp_path, data):
    train, val, fp = data
    out = tmp_path / "out"
    assert checkpoint_to_resume(TrainConfig(), out / "last.pt", False, fp, train, val) is None
    out.mkdir()
    (out / "best.pt").write_bytes(b"x")  # a run stopped inside its first epoch
    (out / "other.csv").write_text("epoch\n")
    assert checkpoint_to_resume(TrainConfig(), out / "last.pt", False, fp, train, val) is None


def test_resume_without_a_last_pt_is_a_data_error(tmp_path, data):
    train, val, fp = data
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "results.csv").write_text("epoch\n1\n")
    last = tmp_path / "out" / "last.pt"
    with pytest.raises(DataError) as e:
        checkpoint_to_resume(TrainConfig(), last, True, fp, train, val)
    assert str(e.value) == f"nothing to resume: {str(last)!r} does not exist"


def _write_last(path, cfg: TrainConfig, fp, **more) -> None:
    save_checkpoint(path, {"train_config": _saved(cfg), "data": fp, "epoch": 2, **more})


def test_resume_returns_the_saved_checkpoint(tmp_path, data):
    train, val, fp = data
    last = tmp_path / "last.pt"
    _write_last(last, TrainConfig(), fp, best_map=0.25)
    got = checkpoint_to_resume(TrainConfig(epochs=50), last, True, fp, train, val)
    assert got == load_checkpoint(last)
    assert got["epoch"] == 2 and got["best_map"] == 0.25 and got["data"] == fp


def test_resume_refuses_a_config_change_and_other_data(tmp_path, data):
    train, val, fp = data
    last = tmp_path / "last.pt"
    _write_last(last, TrainConfig(), fp)
    with pytest.raises(ConfigError, match=r"--resume: batch_size=4 but the run in .*last\.pt"):
        checkpoint_to_resume(TrainConfig(batch_size=4), last, True, fp, train, val)
    other = data_fingerprint([_split(tmp_path / "other", "cone")], val)
    with pytest.raises(ConfigError, match=r"the training split .*data/train' is not the one"):
        checkpoint_to_resume(TrainConfig(), last, True, other, train, val)
    other_val = _split(tmp_path / "other_val", "cone")
    with pytest.raises(ConfigError) as e:
        checkpoint_to_resume(
            TrainConfig(), last, True, data_fingerprint(train, other_val), train, other_val
        )
    mine, theirs = split_fingerprint(other_val), fp["val"]
    assert str(e.value) == (
        f"--resume: the validation split {str(other_val.root)!r} is not the one the run in "
        f"{str(last)!r} was made with (its annotations.json differs, sha256 {mine[:12]} vs "
        f"{theirs[:12]}): give the run's --data"
    )


def test_resume_of_a_checkpoint_without_train_config_or_data_checks_neither(tmp_path, data):
    train, val, fp = data
    last = tmp_path / "last.pt"
    save_checkpoint(last, {"epoch": 0})
    got = checkpoint_to_resume(TrainConfig(batch_size=3), last, True, fp, train, val)
    assert got["epoch"] == 0


# --- restore --------------------------------------------------------------------------


def _net(seed: int) -> nn.Module:
    g = torch.Generator().manual_seed(seed)
    net = nn.Sequential(nn.Linear(3, 4), nn.BatchNorm1d(4), nn.Linear(4, 1))
    with torch.no_grad():
        for p in net.parameters():
            p.copy_(torch.randn(p.shape, generator=g))
    return net


def _parts(seed: int):
    """A model, SGD with momentum, a schedule, an EMA and a CPU loss scaler, fresh."""
    model = _net(seed)
    opt = torch.optim.SGD(model.parameters(), lr=0.1, momentum=0.9, weight_decay=1e-3)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda it: 1.0 / (1 + it))
    ema = ModelEMA(model, decay=0.9, tau=2.0)
    scaler = torch.amp.GradScaler("cpu", init_scale=4.0, growth_interval=1)
    return model, opt, sched, ema, scaler


def _trained_ckpt(**more) -> tuple[dict, tuple]:
    """The parts stepped 3 times and a checkpoint of them as the training loop writes it."""
    model, opt, sched, ema, scaler = parts = _parts(0)
    g = torch.Generator().manual_seed(1)
    model.train()
    for _ in range(3):
        x = torch.randn(6, 3, generator=g)
        opt.zero_grad()
        scaler.scale(model(x).pow(2).mean()).backward()
        scaler.step(opt)
        scaler.update()
        sched.step()
        ema.update(model)
    ckpt = {
        "model": ema.ema.state_dict(),
        "raw_model": model.state_dict(),
        "optimizer": opt.state_dict(),
        "scheduler": sched.state_dict(),
        "ema": ema.state_dict(),
        "scaler": scaler.state_dict(),
        "epoch": 4,
        "best_map": 0.375,
        "planned_epochs": 7,
        "train_seconds": 12.5,
        "val_seconds": 1.25,
        **more,
    }
    return ckpt, parts


def _same_state(a, b) -> None:
    """Two state dicts (nested containers of tensors and numbers) are equal, value for value."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys()
        for k in a:
            _same_state(a[k], b[k])
    elif isinstance(a, list | tuple):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _same_state(x, y)
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b)
    else:
        assert a == b


def test_restore_loads_every_state_and_returns_where_the_run_stands(tmp_path):
    ckpt, (model, opt, sched, ema, scaler) = _trained_ckpt()
    save_checkpoint(tmp_path / "last.pt", ckpt)
    loaded = load_checkpoint(tmp_path / "last.pt")  # the way --resume reads it
    m2, o2, s2, e2, sc2 = _parts(5)
    assert not torch.equal(m2[0].weight, model[0].weight)
    r = restore(loaded, m2, o2, s2, e2, sc2)
    assert r == Restored(start_epoch=5, best=0.375, fixed_epochs=7, earlier_s=12.5, val_s=1.25)
    assert isinstance(r.start_epoch, int) and isinstance(r.best, float)
    _same_state(model.state_dict(), m2.state_dict())
    _same_state(opt.state_dict(), o2.state_dict())
    assert len(o2.state_dict()["state"]) == len(list(m2.parameters()))  # momentum buffers
    _same_state(sched.state_dict(), s2.state_dict())
    assert s2.get_last_lr() == sched.get_last_lr()
    _same_state(ema.ema.state_dict(), e2.ema.state_dict())
    assert e2.updates == ema.updates == 3
    assert sc2.state_dict() == scaler.state_dict()
    assert sc2.get_scale() == scaler.get_scale() != 4.0


def test_restore_of_a_checkpoint_without_its_optional_entries_uses_the_defaults():
    ckpt, _ = _trained_ckpt()
    for k in ("planned_epochs", "train_seconds", "val_seconds"):
        del ckpt[k]
    ckpt["epoch"], ckpt["best_map"] = 0, -1
    r = restore(ckpt, *_parts(5))
    assert r == Restored(start_epoch=1, best=-1.0, fixed_epochs=None, earlier_s=0.0, val_s=0.0)
    assert isinstance(r.best, float) and isinstance(r.earlier_s, float)


def test_restore_leaves_the_ema_alone_where_either_side_has_none():
    ckpt, _ = _trained_ckpt(ema=None)
    m2, o2, s2, e2, sc2 = _parts(5)
    fresh = {k: v.clone() for k, v in e2.ema.state_dict().items()}
    restore(ckpt, m2, o2, s2, e2, sc2)
    _same_state(fresh, e2.ema.state_dict())
    assert e2.updates == 0
    # a run without an EMA resumes a checkpoint that has one
    ckpt, (model, *_) = _trained_ckpt()
    m3, o3, s3, _e, sc3 = _parts(5)
    restore(ckpt, m3, o3, s3, None, sc3)
    _same_state(model.state_dict(), m3.state_dict())


def test_restore_leaves_the_scaler_alone_where_the_checkpoint_has_no_scale():
    for more in ({"scaler": None}, {"scaler": {}}):
        ckpt, _ = _trained_ckpt(**more)
        m2, o2, s2, e2, sc2 = _parts(5)
        before = sc2.state_dict()
        restore(ckpt, m2, o2, s2, e2, sc2)
        assert sc2.state_dict() == before
    ckpt, _ = _trained_ckpt()
    del ckpt["scaler"]
    m2, o2, s2, e2, sc2 = _parts(5)
    restore(ckpt, m2, o2, s2, e2, sc2)
    assert sc2.get_scale() == 4.0


# --- log_last_epoch -------------------------------------------------------------------


def _row(epoch: int) -> dict[str, float]:
    return {"epoch": epoch, "loss": 1.0 / epoch, "map50": 0.1 * epoch}


def _log(path, epochs) -> None:
    for e in epochs:
        append_row(path, _row(e))


def _epochs(path) -> list[int]:
    return [int(r["epoch"]) for r in read_rows(path)]


def test_log_last_epoch_appends_the_row_a_stopped_run_left_out(tmp_path):
    csv_path = tmp_path / "results.csv"
    _log(csv_path, (1, 2))
    # last.pt of epoch 3 (0-based 2) written, its row not
    assert log_last_epoch(csv_path, {"epoch": 2, "metrics": _row(3)}) is True
    assert _epochs(csv_path) == [1, 2, 3]
    assert read_rows(csv_path)[-1]["loss"] == str(1.0 / 3)


def test_log_last_epoch_leaves_a_log_that_holds_the_epoch(tmp_path):
    csv_path = tmp_path / "results.csv"
    _log(csv_path, (1, 2))
    before = csv_path.read_bytes()
    assert log_last_epoch(csv_path, {"epoch": 1, "metrics": _row(2)}) is False
    assert log_last_epoch(csv_path, {"epoch": 0, "metrics": _row(1)}) is False
    assert csv_path.read_bytes() == before
    # the last row decides: a log of epochs 1-4 holds the checkpoint of epoch 3
    _log(csv_path, (3, 4))
    before = csv_path.read_bytes()
    assert log_last_epoch(csv_path, {"epoch": 2, "metrics": _row(3)}) is False
    assert log_last_epoch(csv_path, {"epoch": 3, "metrics": _row(4)}) is False
    assert csv_path.read_bytes() == before


def test_log_last_epoch_starts_a_missing_log(tmp_path):
    csv_path = tmp_path / "results.csv"
    assert log_last_epoch(csv_path, {"epoch": 0, "metrics": _row(1)}) is True
    assert _epochs(csv_path) == [1]


def test_log_last_epoch_without_metrics_writes_nothing(tmp_path):
    csv_path = tmp_path / "results.csv"
    assert log_last_epoch(csv_path, {"epoch": 0}) is False
    assert log_last_epoch(csv_path, {"epoch": 0, "metrics": {}}) is False
    assert not csv_path.exists()
    _log(csv_path, (1,))
    assert log_last_epoch(csv_path, {"epoch": 3, "metrics": None}) is False
    assert _epochs(csv_path) == [1]


# --- ModelEMA -------------------------------------------------------------------------


class _Scalar(nn.Module):
    """One parameter and an integer buffer."""

    def __init__(self, w: float) -> None:
        super().__init__()
        self.w = nn.Parameter(torch.tensor([w], dtype=torch.float64))
        self.register_buffer("count", torch.tensor(0, dtype=torch.long))


def test_model_ema_averages_one_parameter_along_the_ramp_value_for_value():
    net = _Scalar(1.0)
    ema = ModelEMA(net, decay=0.8, tau=3.0)
    assert ema.decay == 0.8 and ema.tau == 3.0 and ema.updates == 0
    expected = 1.0
    for t, w in enumerate((2.0, -1.0, 5.0, 0.5), start=1):
        with torch.no_grad():
            net.w.fill_(w)
        net.count.fill_(10 * t)
        ema.update(net)
        d = 0.8 * (1 - math.exp(-t / 3.0))
        expected = d * expected + (1 - d) * w
        assert ema.updates == t
        assert ema.ema.w.item() == pytest.approx(expected, rel=1e-12, abs=1e-12)
        assert ema.ema.count.item() == 10 * t  # integer buffers copied, not averaged
        assert ema.ema.count.dtype == torch.long


def test_model_ema_default_decay_and_tau():
    net = _Scalar(0.0)
    ema = ModelEMA(net)
    assert (ema.decay, ema.tau) == (0.999, 200.0)
    with torch.no_grad():
        net.w.fill_(1.0)
    ema.update(net)
    d = 0.999 * (1 - math.exp(-1 / 200.0))
    assert ema.ema.w.item() == pytest.approx(1 - d, rel=1e-12)


def test_model_ema_is_a_frozen_eval_copy_that_does_not_move_the_model():
    net = _net(0).train()
    ema = ModelEMA(net, decay=0.5, tau=1.0)
    assert ema.ema is not net
    assert not ema.ema.training and all(not m.training for m in ema.ema.modules())
    assert net.training  # the model keeps its mode
    assert all(not p.requires_grad for p in ema.ema.parameters())
    assert all(p.requires_grad for p in net.parameters())
    with torch.no_grad():
        net[0].weight.add_(1.0)
    assert not torch.equal(ema.ema[0].weight, net[0].weight)  # a copy, not shared storage
    before = {k: v.clone() for k, v in net.state_dict().items()}
    ema.update(net)
    _same_state(before, net.state_dict())


def test_model_ema_copies_batchnorm_batch_counts_and_averages_its_statistics():
    g = torch.Generator().manual_seed(2)
    net = _net(0).train()
    ema = ModelEMA(net, decay=0.6, tau=1.5)
    mean = net[1].running_mean.clone()
    for t in (1, 2):
        net(torch.randn(5, 3, generator=g))
        ema.update(net)
        d = 0.6 * (1 - math.exp(-t / 1.5))
        mean = d * mean + (1 - d) * net[1].running_mean
        assert ema.ema[1].num_batches_tracked.item() == t
        assert torch.allclose(ema.ema[1].running_mean, mean, atol=1e-6)


def test_model_ema_state_dict_round_trip_includes_updates():
    net = _Scalar(1.0)
    a = ModelEMA(net, decay=0.9, tau=2.0)
    for w in (3.0, 4.0):
        with torch.no_grad():
            net.w.fill_(w)
        a.update(net)
    state = a.state_dict()
    assert set(state) == {"ema", "updates"} and state["updates"] == 2
    assert torch.equal(state["ema"]["w"], a.ema.w.detach())
    b = ModelEMA(_Scalar(-7.0), decay=0.9, tau=2.0)
    b.load_state_dict({"ema": state["ema"], "updates": torch.tensor(2)})
    assert b.updates == 2 and type(b.updates) is int
    assert b.ema.w.item() == a.ema.w.item()
    a.update(net)
    b.update(net)
    assert b.updates == a.updates == 3
    assert b.ema.w.item() == a.ema.w.item()
