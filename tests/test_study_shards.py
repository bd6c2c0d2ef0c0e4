"""Studies cut into shards by scene index, merged by ``vlink merge``, and resumed after a kill:
the merged and the resumed folders hold the bytes of the study run in one piece.

Short episodes (0.5 s of simulated time on the paper's scenes) keep this module quick; the
bytes compared are every output a study writes (summary.json, report.md, both plots).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vlink.cli import main as cli
from vlink.study.store import EPISODES, MANIFEST

ROOT = Path(__file__).resolve().parents[1]
FILES = ("summary.json", "report.md", "top_view.png", "completion_times.png")
#: one study: 5 scenes x (direct, with and without the avoidance), 0.5 s episodes
ARGS = ["--episodes", "5", "--seed", "4", "workers=1", "episode.time_limit_s=0.5",
        "avoidance=[true,false]"]  # fmt: skip


def run(out: Path, *extra: str, args: list[str] | None = None) -> int:
    return cli(["run", "--out", str(out), *(args or ARGS), *extra])


def same_bytes(a: Path, b: Path, files=FILES) -> None:
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f


@pytest.fixture(scope="module")
def whole(tmp_path_factory) -> Path:
    """The study run in one piece."""
    out = tmp_path_factory.mktemp("whole") / "run"
    assert run(out) == 0
    return out


def test_the_summary_holds_what_the_episodes_gave_in_memory(whole) -> None:
    """Episodes written to files and read back are the figures the runner returned."""
    from vlink.config import load_config
    from vlink.study.config import TeleopConfig
    from vlink.study.experiment import Condition, run_conditions

    cfg = load_config(TeleopConfig, whole / "config.yaml")
    conds = [Condition("direct", True), Condition("direct", False)]
    mem = run_conditions(cfg, conds, cfg.episodes, cfg.seed)
    summary = json.loads((whole / "summary.json").read_text())
    assert summary["episodes"] == json.loads(json.dumps([e.to_dict() for e in mem]))
    assert len({e["min_link_obstacle_m"] for e in summary["episodes"]}) > 3  # not all alike


def test_three_shards_merged_equal_the_unsharded_run_byte_for_byte(whole, tmp_path, capsys):
    parts = [tmp_path / f"part{i}" for i in range(3)]
    for i, p in enumerate(parts):
        assert run(p, "--shard", f"{i}/3") == 0
        assert not (p / "summary.json").exists()  # a part: the merge writes the summary
        held = {json.loads(f.read_text())["index"] for f in (p / EPISODES).glob("0*.json")}
        assert held == set(range(i, 5, 3))
    assert "vlink merge" in capsys.readouterr().out
    merged = tmp_path / "merged"
    assert cli(["merge", str(merged), *map(str, reversed(parts))]) == 0
    same_bytes(whole, merged)
    # the merged folder is the study's own: running it again finds every episode done
    assert run(merged) == 0
    same_bytes(whole, merged)


def test_the_fig9a_episode_of_the_other_condition_comes_from_the_shard_of_scene_0(tmp_path):
    """One condition: the top view needs one more episode, without the avoidance, on scene 0;
    the shard holding scene 0 runs it, and the merge plots it as the whole study does."""
    one = ["--episodes", "4", "workers=1", "episode.time_limit_s=0.3", "--seed", "6"]
    assert run(tmp_path / "whole", args=one) == 0
    parts = [tmp_path / f"p{i}" for i in range(3)]
    for i, p in enumerate(parts):
        assert run(p, "--shard", f"{i}/3", args=one) == 0
    extra = [sorted(f.name for f in (p / EPISODES).glob("extra.*")) for p in parts]
    assert extra == [["extra.000000.direct.without.json"], [], []]
    assert cli(["merge", str(tmp_path / "m"), *map(str, parts)]) == 0
    same_bytes(tmp_path / "whole", tmp_path / "m")


def test_the_merge_refuses_what_is_not_one_whole_study_in_one_line(tmp_path, capsys) -> None:
    small = ["--episodes", "3", "workers=1", "episode.time_limit_s=0.2", "plot=false"]
    parts = [tmp_path / f"p{i}" for i in range(3)]
    for i, p in enumerate(parts):
        assert run(p, "--shard", f"{i}/3", args=small) == 0
    other_seed, other_cfg = tmp_path / "seed", tmp_path / "cfg"
    assert run(other_seed, "--shard", "2/3", "--seed", "9", args=small) == 0
    assert run(other_cfg, "--shard", "2/3", "controller.threshold_m=0.2", args=small) == 0
    other_code = tmp_path / "code"
    shutil.copytree(parts[2], other_code)
    m = json.loads((other_code / MANIFEST).read_text())
    (other_code / MANIFEST).write_text(json.dumps(m | {"vlink_version": "9.9"}))
    other_commit = tmp_path / "commit"
    shutil.copytree(parts[2], other_commit)
    (other_commit / MANIFEST).write_text(json.dumps(m | {"commits": ["0" * 40]}))
    unfinished = tmp_path / "unfinished"
    shutil.copytree(parts[2], unfinished)
    next((unfinished / EPISODES).glob("*.json")).unlink()
    halves = [tmp_path / f"h{i}" for i in range(2)]
    for i, h in enumerate(halves):
        assert run(h, "--shard", f"{i}/2", args=small) == 0
    p0, p1 = map(str, parts[:2])
    for dirs, says in (
        ([p0, p1, str(other_seed)], "seed 9 against 0"),
        ([p0, p1, str(other_cfg)], "not shards of one study: config "),
        ([p0, p1, str(other_code)], "vlink version 9.9 against 0.1.0"),
        ([p0, p1, str(other_commit)], "commits 0000000000 against"),
        ([p0, p1], "1 of 3 scenes are in none of the folders (first: scene 2, of shard 2/3)"),
        ([p0, p1, p1], "both hold scene 1"),
        ([p0, p1, str(parts[2]), str(halves[1])], "(shard 1/2) and"),
        ([p0, p1, str(unfinished)], "is unfinished: 1 of its 1 episodes are missing"),
        ([p0, p1, str(tmp_path)], "is not a study folder (no study.json)"),
    ):
        capsys.readouterr()
        assert cli(["merge", str(tmp_path / "m"), *dirs]) == 2, says
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and says in err, err
        assert err.startswith("vlink merge: error: ")
    assert not (tmp_path / "m" / "summary.json").exists()
    assert cli(["merge", str(tmp_path / "m"), *map(str, halves)]) == 0  # 2 shards are whole too
    # the unfinished shard, run again, finishes: its merge is the halves' to the byte
    assert run(unfinished, "--shard", "2/3", args=small) == 0
    assert cli(["merge", str(tmp_path / "m3"), p0, p1, str(unfinished)]) == 0
    same_bytes(tmp_path / "m", tmp_path / "m3", ("summary.json", "report.md"))


@pytest.mark.slow
def test_a_killed_study_resumes_from_its_episodes_to_the_same_bytes(whole, tmp_path) -> None:
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "vlink.cli", "run", "--out", str(out), *ARGS]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while len(list((out / EPISODES).glob("*.json"))) < 3:
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            assert time.monotonic() < deadline
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(30)
    kept = sorted(p.name for p in (out / EPISODES).glob("*.json"))
    assert 3 <= len(kept) < 11  # 10 episodes and Fig. 9a's none: stopped mid-way
    assert not (out / "summary.json").exists()
    before = {n: (out / EPISODES / n).stat().st_mtime_ns for n in kept}
    assert run(out) == 0
    same_bytes(whole, out)
    assert all((out / EPISODES / n).stat().st_mtime_ns == t for n, t in before.items())  # kept


def test_another_config_in_a_study_folder_is_refused_in_one_line(whole, tmp_path, capsys):
    out = tmp_path / "again"
    shutil.copytree(whole, out)
    capsys.readouterr()
    assert run(out, "episode.time_limit_s=0.4", args=ARGS[:4]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "holds episodes of another study (config " in err, err
    assert run(out, "--shard", "1/2") == 2
    assert "(shard [0, 1] there, [1, 2] here)" in capsys.readouterr().err
    same_bytes(whole, out)  # untouched
