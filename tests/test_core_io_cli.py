"""Atomic writes never leave a half-written target; the CLI turns user errors into one line."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import vlink
import vlink.io as vio
from vlink import cli
from vlink.errors import DataError
from vlink.io import atomic_write, ensure_writable_dir, remove_stale_tmp, write_json


def test_atomic_write_keeps_old_content_on_failure(tmp_path):
    target = tmp_path / "f.bin"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_write(target) as f:
        f.write(b"new, half")
        raise RuntimeError("killed")
    assert target.read_bytes() == b"old"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".tmp-")]


def test_killed_writer_leaves_only_a_tmp_file(tmp_path):
    code = (
        "import os, sys\n"
        "from vlink.io import atomic_write\n"
        f"with atomic_write({str(tmp_path / 'out.bin')!r}) as f:\n"
        "    f.write(b'x' * 100); f.flush(); os._exit(9)\n"
    )
    assert subprocess.run([sys.executable, "-c", code]).returncode == 9
    assert not (tmp_path / "out.bin").exists()
    assert remove_stale_tmp(tmp_path) == 1
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write anywhere")
def test_unwritable_folder_is_refused_as_non_root(tmp_path):
    d = tmp_path / "ro"
    d.mkdir(mode=0o500)
    with pytest.raises(DataError, match="not writable"):
        ensure_writable_dir(d)


def test_unwritable_folder_is_refused_even_as_root(tmp_path, monkeypatch, capsys):
    """The permission branch, run here where the suite may be root (who writes through the
    bits): os.access answers as it would for a user without write permission."""
    import vlink.io

    d = tmp_path / "ro"
    d.mkdir()
    real = os.access
    monkeypatch.setattr(vlink.io.os, "access", lambda p, m: False if Path(p) == d else real(p, m))
    with pytest.raises(DataError, match=r"output folder .*ro' is not writable"):
        ensure_writable_dir(d)
    assert cli.main(["synth", "--out", str(d), "--quiet", "frames=2"]) == 2
    err = capsys.readouterr().err.strip()
    assert "not writable" in err and str(d) in err and len(err.splitlines()) == 1, err
    assert list(d.iterdir()) == []  # nothing written


def _create(args):
    from vlink.io import create_text

    path, text = args
    return create_text(path, text)


def test_create_text_makes_a_file_once_however_many_race_for_it(tmp_path):
    """Two synth runs of other configs started together into a new folder had both written
    its config.yaml (check, then write) and mixed their frames under one of them."""
    import multiprocessing

    from vlink.io import create_text

    path = tmp_path / "config.yaml"
    assert create_text(path, "first") and not create_text(path, "second")
    assert path.read_text() == "first"
    raced = tmp_path / "raced.yaml"
    with multiprocessing.get_context("spawn").Pool(4) as pool:
        made = pool.map(_create, [(raced, f"racer {k}\n" * 1000) for k in range(8)])
    assert sum(made) == 1
    assert raced.read_text() == f"racer {made.index(True)}\n" * 1000  # whole, the winner's
    assert {p.name for p in tmp_path.iterdir()} == {"config.yaml", "raced.yaml"}  # no tmp left


def test_json_is_strict_nan_becomes_null(tmp_path):
    import json
    import math

    p = tmp_path / "r.json"
    write_json(p, {"p": math.nan, "r": [1.0, math.inf, (2, -math.inf)], "n": 3, "s": "nan"})
    text = p.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"p": None, "r": [1.0, None, [2, None]], "n": 3, "s": "nan"}


def test_a_job_summary_shows_an_undefined_figure_as_n_a(capsys):
    """A headline NaN (mAP of a split without balls) prints as n/a, other figures to 4 digits."""
    from vlink.jobs import print_summary

    print_summary("t", {"report": "r.json"}, {"mAP50": float("nan"), "loss": 0.123456, "n": 3})
    lines = capsys.readouterr().out.splitlines()
    assert lines[1:] == [
        "== t ==",
        f"  {'mAP50':<28} n/a",
        f"  {'loss':<28} 0.1235",
        f"  {'n':<28} 3",
        f"  {'report':<28} r.json",
    ]


def test_output_path_that_is_a_file_is_refused(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(DataError, match=r"cannot create output folder|not a folder"):
        write_json(f / "sub" / "x.json", {})


def test_cli_help_and_unknown_job(capsys):
    assert cli.main(["--help"]) == 0
    assert "synth" in capsys.readouterr().out
    assert cli.main(["nosuchjob"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("vlink: error: unknown job 'nosuchjob'") and "\n" not in err
    assert cli.main([]) == 2  # no job: the usage on stderr
    assert "synth" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("job", "module", "says"),
    [
        ("synth", "vlink.data.synth_job", "run the same command again to resume"),
        ("train", "vlink.training.train_job", "add --resume to the same command"),
        ("eval-loc", "vlink.localizer.eval_job", "this job does not resume: run it again"),
        ("run", "vlink.study.run_job", "run the same command again to resume (a --record"),
        ("experiment", "vlink.study.experiment_job", "finished episodes are kept"),
    ],
)
def test_ctrl_c_says_how_the_job_goes_on(job, module, says, monkeypatch, capsys):
    """synth and the studies resume on a plain rerun, train with --resume (a plain rerun is
    refused); the reports write at the end and start again."""
    import importlib

    def stopped(argv):
        raise KeyboardInterrupt

    monkeypatch.setattr(importlib.import_module(module), "main", stopped)
    assert cli.main([job]) == 130
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"vlink {job}: interrupted; ") and says in err and "\n" not in err


def test_a_full_or_read_only_disk_is_one_line_and_other_os_errors_are_not_hidden(
    monkeypatch, capsys
):
    import errno

    import vlink.data.synth_job as job

    def full(argv):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), "/data/balls/train/rgb/x.png")

    monkeypatch.setattr(job, "main", full)
    assert cli.main(["synth", "--out", "/data/balls"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith("vlink synth: error: No space left on device (/data/balls/train/rgb")
    assert "make room; finished frames are kept: run the same command again" in err

    def read_only(argv):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr(job, "main", read_only)
    assert cli.main(["synth", "--out", "/data/balls"]) == 2
    assert "give an --out on a writable disk; finished frames" in capsys.readouterr().err

    def bug(argv):
        raise OSError(errno.EBADF, "Bad file descriptor")

    monkeypatch.setattr(job, "main", bug)
    with pytest.raises(OSError, match="Bad file descriptor"):
        cli.main(["synth", "--out", "/data/balls"])


def test_a_config_that_is_not_yaml_text_is_one_line(tmp_path, capsys):
    """A model given as the positional CONFIG (forgetting --model) and a broken YAML file."""
    binary = tmp_path / "m.onnx"
    binary.write_bytes(bytes(range(256)) * 4)
    broken = tmp_path / "c.yaml"
    broken.write_text("a: [1, 2\nb: {x: 1\n  - y\n")
    for path, message in ((binary, "is not a text file"), (broken, "is not valid YAML at line")):
        for job in ("val", "synth", "train", "eval-loc", "run"):
            out = ["--out", str(tmp_path / "o")] if job in ("synth", "run") else []
            assert cli.main([job, str(path), *out]) == 2
            err = capsys.readouterr().err.strip()
            assert message in err and str(path) in err and len(err.splitlines()) == 1, (job, err)


def test_cli_entry_point_runs():
    out = subprocess.run(
        [sys.executable, "-m", "vlink.cli", "--version"], capture_output=True, text=True
    )
    assert out.returncode == 0 and out.stdout.strip() == vlink.__version__


def test_public_names_import():
    for name in vlink.__all__:
        assert hasattr(vlink, name)
    assert issubclass(vlink.ConfigError, vlink.VlinkError)


def test_atomic_files_get_the_usual_mode(tmp_path):
    write_json(tmp_path / "x.json", {"a": 1})
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "x.json").stat().st_mode & 0o777 == 0o666 & ~umask


def test_durable_write_fsyncs_before_the_rename(tmp_path, monkeypatch):
    calls = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(os, "fsync", lambda fd: (calls.append("fsync"), real_fsync(fd))[1])
    monkeypatch.setattr(
        os, "replace", lambda a, b: (calls.append("replace"), real_replace(a, b))[1]
    )
    vio.write_bytes(tmp_path / "a.bin", b"x")
    assert calls == ["fsync", "replace"]
    calls.clear()
    vio.write_bytes(tmp_path / "b.bin", b"y", durable=False)
    assert calls == ["replace"]
    assert (tmp_path / "a.bin").read_bytes() == b"x"


def _pid_gone(pid: int) -> bool:
    """Ended: no such process, or a zombie that nobody reaps (pid 1 of a container)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def test_the_workers_of_a_killed_job_end_with_it(tmp_path):
    """A SIGKILLed synth or experiment had left its pool's workers (200-500 MB each, their
    pybullet clients open) blocked on the task queue for good."""
    import signal
    import time

    pids = tmp_path / "pids"
    (tmp_path / "pidnote.py").write_text(  # the workers' initializer, importable by them
        "import os\n\ndef note(path):\n    with open(path, 'a') as f:\n"
        "        f.write(f'{os.getpid()}\\n')\n"
    )
    code = (
        "import time\n"
        "from pidnote import note\n"
        "from vlink.jobs import worker_pool\n"
        "if __name__ == '__main__':\n"
        f"    with worker_pool(2, note, ({str(pids)!r},)) as pool:\n"
        "        list(pool.map(time.sleep, [0.1, 0.1]))\n"
        "        print('ready', flush=True)\n"
        "        pool.submit(time.sleep, 600)\n"
        "        time.sleep(600)\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])}
    job = subprocess.Popen(
        [sys.executable, "-c", code], cwd=tmp_path, env=env, stdout=subprocess.PIPE, text=True
    )
    assert job.stdout.readline().strip() == "ready"
    workers = [int(p) for p in pids.read_text().split()]
    assert len(workers) == 2 and not any(_pid_gone(p) for p in workers)
    job.send_signal(signal.SIGKILL)
    job.wait()
    deadline = time.monotonic() + 10.0
    while not all(_pid_gone(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert all(_pid_gone(p) for p in workers)
