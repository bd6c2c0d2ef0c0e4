"""``vlink export`` writes beside the checkpoint by default and never replaces a file
silently: an existing one is refused unless ``--force`` is given."""

from __future__ import annotations

from pathlib import Path

import pytest

from vlink.cli import main
from vlink.detector.export_job import ExportConfig, check_export_target, export_path
from vlink.errors import DataError


def test_the_default_is_beside_the_checkpoint_with_its_stem():
    cfg = ExportConfig(checkpoint=Path("runs/tiny/best.pt"))
    assert export_path(cfg) == Path("runs/tiny/best.onnx")
    given = ExportConfig(checkpoint=Path("runs/tiny/best.pt"), out=Path("m.onnx"))
    assert export_path(given) == Path("m.onnx")


def test_an_existing_model_is_refused_before_any_work_and_kept(tmp_path, capsys):
    ckpt = tmp_path / "best.pt"
    ckpt.write_bytes(b"not read: the target is checked first")
    earlier = tmp_path / "best.onnx"
    earlier.write_bytes(b"a model exported three minutes earlier")
    assert main(["export", "--checkpoint", str(ckpt)]) == 2
    err = capsys.readouterr().err.strip()
    assert "best.onnx' exists" in err and "--force" in err and len(err.splitlines()) == 1
    assert earlier.read_bytes() == b"a model exported three minutes earlier"
    with pytest.raises(DataError, match="exists"):
        check_export_target(ExportConfig(checkpoint=ckpt, out=earlier))


def test_force_replaces_and_the_checkpoint_itself_is_never_the_target(tmp_path, capsys):
    ckpt = tmp_path / "best.pt"
    ckpt.write_bytes(b"x")
    (tmp_path / "best.onnx").write_bytes(b"old")
    assert check_export_target(ExportConfig(checkpoint=ckpt, force=True)) == tmp_path / "best.onnx"
    # past the target check, the garbage checkpoint is what stops it
    assert main(["export", "--checkpoint", str(ckpt), "--force"]) == 2
    assert "checkpoint" in capsys.readouterr().err
    onnx_named = tmp_path / "weights.onnx"
    onnx_named.write_bytes(b"a checkpoint named .onnx")
    with pytest.raises(DataError):
        check_export_target(ExportConfig(checkpoint=onnx_named, force=True))
