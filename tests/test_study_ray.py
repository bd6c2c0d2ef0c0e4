"""The studies' Ray backend on a local Ray instance of 2 CPUs: the same bytes as the local
pool, also when a Ray worker is killed in the middle of an episode (Ray runs it again) and
when it finishes a study another backend began; a missing Ray is one line."""

from __future__ import annotations

import os
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

import pytest

from vlink.cli import main as cli
from vlink.study.store import EPISODES

ray = pytest.importorskip("ray")
pytestmark = pytest.mark.slow  # a Ray instance starts (about 10 s), and its workers

FILES = ("summary.json", "report.md", "top_view.png", "completion_times.png")
ARGS = ["--episodes", "3", "--seed", "5", "episode.time_limit_s=0.5",
        "operators=[direct,careful]"]  # fmt: skip


def same_bytes(a: Path, b: Path) -> None:
    for f in FILES:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f


@pytest.fixture(scope="module")
def local_ray():
    from vlink.study.ray_pool import local_ray

    local_ray(2)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def pooled(tmp_path_factory) -> Path:
    """The study on the local pool (in this process)."""
    out = tmp_path_factory.mktemp("local") / "run"
    assert cli(["run", "--out", str(out), *ARGS, "workers=1"]) == 0
    return out


def episode_workers() -> list[int]:
    """Pids of the Ray workers running an episode now (their title names the task)."""
    pids = []
    for pid in os.listdir("/proc"):
        try:
            if pid.isdigit() and Path(f"/proc/{pid}/cmdline").read_bytes().startswith(
                b"ray::run_task"
            ):
                pids.append(int(pid))
        except OSError:
            continue
    return pids


def test_ray_gives_the_local_pools_bytes(local_ray, pooled, tmp_path) -> None:
    out = tmp_path / "ray"
    assert cli(["run", "--out", str(out), *ARGS, "--backend", "ray"]) == 0
    same_bytes(pooled, out)


def test_a_killed_ray_worker_s_episode_is_run_again_with_the_same_result(
    local_ray, pooled, tmp_path
) -> None:
    out = tmp_path / "killed"
    rc: list[int] = []
    job = threading.Thread(
        target=lambda: rc.append(cli(["run", "--out", str(out), *ARGS, "--backend", "ray"]))
    )
    job.start()
    killed = None
    deadline = time.monotonic() + 60
    while killed is None and job.is_alive() and time.monotonic() < deadline:
        # once the workers are warm (an episode written), kill one in its next episode
        if list((out / EPISODES).glob("0*.json")) and (pids := episode_workers()):
            time.sleep(0.1)  # well inside the episode (about 0.5 s of simulation)
            os.kill(pids[0], signal.SIGKILL)
            killed = pids[0]
        time.sleep(0.01)
    job.join(120)
    assert killed is not None, "no episode was running to kill"
    assert (
        not Path(f"/proc/{killed}").exists()
        or b"ray::run_task" not in Path(f"/proc/{killed}/cmdline").read_bytes()
    )
    assert rc == [0]
    same_bytes(pooled, out)


def test_ray_resumes_a_study_the_local_pool_began(local_ray, pooled, tmp_path) -> None:
    out = tmp_path / "resumed"
    shutil.copytree(pooled, out)
    for f in ("summary.json", "report.md"):
        (out / f).unlink()
    gone = sorted((out / EPISODES).glob("*.json"))[::2]
    for f in gone:
        f.unlink()
    assert cli(["run", "--out", str(out), *ARGS, "--backend", "ray"]) == 0
    same_bytes(pooled, out)


def test_a_missing_ray_is_one_line(monkeypatch, tmp_path, capsys) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` fails as if not installed
    assert cli(["run", "--out", str(tmp_path / "r"), *ARGS, "--backend", "ray"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pip install -e '.[ray]'" in err, err
    assert not (tmp_path / "r").exists()  # refused before any work
    assert cli(["run", "--out", str(tmp_path / "r"), *ARGS, "--address", "x:1"]) == 2
    assert "give it with --backend ray" in capsys.readouterr().err


def test_no_cluster_at_the_address_is_one_line_before_any_work(tmp_path, capsys) -> None:
    for address, says in (("127.0.0.1:1", "no Ray cluster at --address '127.0.0.1:1'"),
                          ("nonsense", "give host:port or ray://host:port")):  # fmt: skip
        argv = ["run", "--out", str(tmp_path / "r"), *ARGS, "--backend", "ray"]
        assert cli([*argv, "--address", address]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and says in err, err
    assert not (tmp_path / "r").exists()
