"""Shipped files (the default model, the configs) resolve the same way in every job, from any
folder and from a wheel installed outside the checkout (:mod:`vlink.assets`)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from vlink.assets import DEFAULT_MODEL, given_or_shipped, shipped
from vlink.errors import InputError

ROOT = Path(__file__).resolve().parent.parent


def _vlink(args: list[str], cwd: Path, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "vlink.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        timeout=300,
    )


def test_shipped_files_are_package_data_and_only_those_are_shipped():
    assert shipped(DEFAULT_MODEL).is_file()
    assert shipped("configs/sim/teleop.yaml").is_file()
    assert shipped("models/README.md").is_file()
    for bad in ("runs/best.pt", "models/../pyproject.toml", ""):
        with pytest.raises(InputError, match="not a shipped file"):
            shipped(bad)


def test_every_job_resolves_the_shipped_model_alike_from_another_folder(
    tmp_path, monkeypatch, capsys
):
    from vlink.runtime.perception import resolve_model

    monkeypatch.chdir(tmp_path)
    assert resolve_model(DEFAULT_MODEL) == str(given_or_shipped(DEFAULT_MODEL))
    assert Path(resolve_model(DEFAULT_MODEL)) == shipped(DEFAULT_MODEL)
    assert "using the shipped" in capsys.readouterr().err  # the job says which file it read
    (tmp_path / "models").mkdir()
    (tmp_path / DEFAULT_MODEL).write_bytes(b"a model of the user's own")
    assert given_or_shipped(DEFAULT_MODEL) == Path(DEFAULT_MODEL)  # what is here wins
    assert given_or_shipped("elsewhere/m.onnx") == Path("elsewhere/m.onnx")


def test_val_and_eval_loc_read_the_shipped_model_from_outside_the_checkout(tmp_path):
    """The README's commands, run from a folder that is not the checkout."""
    from vlink.training.toy_data import write_toy_dataset

    write_toy_dataset(tmp_path / "toy", {"val": 2}, seed=3)
    r = _vlink(["val", "--model", DEFAULT_MODEL, "--data", "toy/val", "--out", "v.json"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "v.json").read_text())["n_images"] == 2
    args = ["eval-loc", "--data", "toy/val", "--model", DEFAULT_MODEL, "--out", "loc"]
    r = _vlink([*args, "--quiet", "--methods", "bbox_center"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert "not found" not in r.stderr and (tmp_path / "loc").is_dir()


@pytest.mark.slow
def test_a_wheel_installed_elsewhere_ships_the_model_and_the_configs(tmp_path):
    """Build the wheel, install it into a scratch folder that shadows the checkout, and
    resolve the shipped files there, from a folder outside both."""
    wheels, site, work = tmp_path / "wheels", tmp_path / "site", tmp_path / "work"
    work.mkdir()
    src = tmp_path / "src"  # a copy, so the build leaves nothing in the checkout
    skip = (".*", "build", "runs", "out", "datasets", "*.egg-info", "__pycache__", "tests")
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(*skip))
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    build = [*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(wheels), str(src)]
    subprocess.run(build, check=True, capture_output=True, timeout=300, cwd=tmp_path)
    (wheel,) = wheels.glob("vlink-*.whl")
    subprocess.run(
        [*pip, "install", "--no-deps", "--target", str(site), str(wheel)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    code = (
        "import vlink, vlink.assets as a; "
        "print(vlink.__file__); print(a.shipped(a.DEFAULT_MODEL)); "
        "print(a.shipped('configs/train/yolov2.yaml').is_file())"
    )
    env = {**os.environ, "PYTHONPATH": str(site)}
    r = subprocess.run(
        [sys.executable, "-c", code], cwd=work, capture_output=True, text=True, env=env
    )
    assert r.returncode == 0, r.stderr
    pkg, model, config = r.stdout.split()
    assert Path(pkg).is_relative_to(site) and Path(model).is_relative_to(site)
    assert Path(model).stat().st_size == shipped(DEFAULT_MODEL).stat().st_size
    assert config == "True"
    r = _vlink(["config", "train"], work, PYTHONPATH=str(site))
    assert r.returncode == 0 and "epochs" in r.stdout, r.stderr
