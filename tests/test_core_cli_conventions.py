"""The command line's conventions: LeRobot's ``--key=value`` beside ``key=value``, the
nearest key for a mistyped one, ``vlink config JOB``, and a config error before torch or
pybullet is imported."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

from vlink.cli import main
from vlink.config import load_config
from vlink.config_job import CONFIGS, config_class
from vlink.jobs import default_path

#: job -> the flags it requires before a config error can be reached
REQUIRED = {
    "synth": ["--out", "{tmp}/s"],
    "train": ["--data", "{tmp}/d", "--out", "{tmp}/t"],
    "val": ["--model", "models/yolov2_balls.onnx", "--data", "{tmp}/d"],
    "export": ["--checkpoint", "{tmp}/best.pt"],
    "eval-loc": ["--data", "{tmp}/d", "--out", "{tmp}/l"],
    "run": ["--out", "{tmp}/r"],
    "experiment": ["--out", "{tmp}/e"],
    "perceive": [],
    "demo": ["--out", "{tmp}/m"],
}


def test_lerobot_key_value_form_is_an_override_and_flags_stay_flags(capsys):
    assert main(["config", "train", "--epochs=3", "--model.width=0.5", "seed=7"]) == 0
    text = capsys.readouterr().out
    assert "\nepochs: 3\n" in text and "\n  width: 0.5\n" in text and "\nseed: 7\n" in text
    assert main(["config", "val", "--model=m.onnx"]) == 0  # no flag --model here: a key
    assert "\nmodel: m.onnx\n" in capsys.readouterr().out


def test_a_key_given_with_a_space_says_how_keys_are_set(capsys, tmp_path):
    with pytest.raises(SystemExit) as stop:  # argparse's usage error
        main(["config", "train", "--epochs", "3"])
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "unrecognized arguments: --epochs" in err and "--key=value" in err


def test_a_defined_flag_in_equals_form_and_items_after_double_dash_are_argparses():
    from vlink.jobs import job_parser

    p = job_parser("x", None, None)
    p.add_argument("--out")
    args = p.parse_args(["--out=o", "--epochs=2", "k=1"])
    assert args.out == "o" and args.rest == ["epochs=2", "k=1"]
    assert p.lerobot_overrides(["--", "--a=1"]) == ["--", "--a=1"]


@pytest.mark.parametrize(
    ("argv", "hint"),
    [
        (["train", "--data", "d", "--out", "o", "epoch=3"], "did you mean `epochs`?"),
        (["train", "--data", "d", "--out", "o", "--model.widht=0.5"], "did you mean `width`?"),
        (["run", "--out", "o", "--time-limit=3"], None),
        (["trian"], "did you mean `train`?"),
    ],
)
def test_an_unknown_key_or_job_names_the_nearest_one(argv, hint, capsys, tmp_path):
    assert main([a.replace("{tmp}", str(tmp_path)) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    if hint is None:  # nothing near: the accepted keys only
        assert "did you mean" not in err and "accepted:" in err
    else:
        assert hint in err


@pytest.mark.parametrize("job", list(CONFIGS))
def test_vlink_config_prints_every_key_with_comments_and_reads_back(job, tmp_path, capsys):
    cls = config_class(job)
    default = CONFIGS[job][1]
    module = importlib.import_module(
        {"synth": "vlink.data.synth_job", "train": "vlink.training.train_job",
         "eval-loc": "vlink.localizer.eval_job", "run": "vlink.study.run_job",
         "experiment": "vlink.study.experiment_job", "perceive": "vlink.runtime.perceive_job",
         "demo": "vlink.study.demo_job", "study": "vlink.userstudy.study_job"}.get(job,
                                                                                  "vlink.cli")
    )  # fmt: skip
    assert getattr(module, "DEFAULT_CONFIG", None) == default
    assert main(["config", job]) == 0
    text = capsys.readouterr().out
    (tmp_path / "c.yaml").write_text(text)
    expected = load_config(cls, default_path(default) if default else None)
    assert load_config(cls, tmp_path / "c.yaml") == expected
    assert text.startswith("# ") and set(cls.model_fields) <= {
        line.split(":")[0] for line in text.splitlines() if not line.startswith((" ", "#"))
    }


def test_the_train_config_carries_its_keys_comments(capsys):
    assert main(["config", "train"]) == 0
    text = capsys.readouterr().out
    assert "# dataset root (holds train/ and val/)\ndata: null\n" in text
    assert "# wall-clock limit [min]" in text


@pytest.mark.parametrize("job", list(REQUIRED))
def test_a_config_error_comes_before_torch_and_pybullet(job, tmp_path):
    argv = [job, *(a.format(tmp=tmp_path) for a in REQUIRED[job]), "epochz=1"]
    code = (
        f"import sys\nfrom vlink.cli import main\nrc = main({argv!r})\n"
        "print([m for m in ('torch', 'pybullet') if m in sys.modules])\nsys.exit(rc)"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=120
    )
    assert r.returncode == 2, r.stderr
    assert "epochz: unknown key" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert r.stdout.strip() == "[]", f"vlink {job} imported {r.stdout.strip()} first"
