"""The study's protocol and folder: counterbalancing, seeded goals, atomic per-participant
files, resuming a killed session, and the bad-input cases."""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from vlink.config import validate_config
from vlink.errors import ConfigError, DataError, VlinkError
from vlink.userstudy.config import UserStudyConfig
from vlink.userstudy.protocol import balanced_latin_square, make_plan
from vlink.userstudy.session import pending, run_session
from vlink.userstudy.store import StudyStore, TrialRecord
from vlink.userstudy.tlx import PAIRS, SUBSCALES, TLXAnswer, pair_key

ROOT = Path(__file__).resolve().parent.parent


def _cfg(n=4, **kw) -> UserStudyConfig:
    ps = [{"id": f"P{i:02d}", "skill": "skilled" if i % 2 else "non-skilled"} for i in range(n)]
    return UserStudyConfig.model_validate({"participants": ps, **kw})


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])
def test_balanced_latin_square(n):
    rows = balanced_latin_square(n)
    assert len(rows) == (n if n % 2 == 0 else 2 * n)
    for row in rows:
        assert sorted(row) == list(range(n))
    for col in range(n):  # each condition equally often in each position
        counts = np.bincount([r[col] for r in rows], minlength=n)
        assert len(set(counts)) == 1
    if n > 1:  # first-order carry-over: each ordered pair (a then b) equally often
        follows = np.zeros((n, n), int)
        for r in rows:
            for a, b in itertools.pairwise(r):
                follows[a, b] += 1
        off = follows[~np.eye(n, dtype=bool)]
        assert len(set(off)) == 1 and off[0] >= 1


def test_plans_counterbalance_and_draw_goals_from_the_participants_generator():
    cfg = _cfg(4, trials=30, practice_trials=2)
    plans = [make_plan(cfg, i) for i in range(4)]
    assert [p.order for p in plans] == [("without", "with"), ("with", "without")] * 2
    for p in plans:
        assert len(p.trials) == 2 * 32
        assert [t.condition for t in p.trials[:32]] == [p.order[0]] * 32
        assert [t.practice for t in p.trials[:32]] == [True] * 2 + [False] * 30
        assert {t.goal for t in p.trials} == set(cfg.goals)  # 64 draws cover 3 goals
    # the plan of a participant depends on its index and the seed only
    assert make_plan(cfg, 2) == make_plan(_cfg(9, trials=30, practice_trials=2), 2)
    assert make_plan(cfg, 2) != make_plan(_cfg(4, trials=30, practice_trials=2, seed=1), 2)
    rng = np.random.default_rng([cfg.seed, 1])
    first = plans[1].trials[0]
    assert first.goal == cfg.goals[int(rng.integers(3))]
    assert first.scene_seed == int(rng.integers(2**31))


def _one_line(data) -> str:
    with pytest.raises(ConfigError) as e:
        validate_config(UserStudyConfig, data, source="study.yaml")
    assert "\n" not in str(e.value)
    return str(e.value)


def test_bad_input_duplicate_id_and_unknown_condition():
    two = [{"id": "P01", "skill": "skilled"}, {"id": "P01", "skill": "non-skilled"}]
    assert "participant id 'P01' is given twice" in _one_line({"participants": two})
    two[1]["id"] = "p01"
    assert "'p01' is given twice (as 'P01' too" in _one_line({"participants": two})
    msg = _one_line({"participants": two[:1], "conditions": ["without", "assisted"]})
    assert "conditions: unknown condition 'assisted'; known: without, with" in msg
    msg = _one_line({"participants": [{"id": "Jane Doe", "skill": "skilled"}]})
    assert "participants.0.id" in msg and "pseudonym" in msg
    assert "participants.0.skill" in _one_line({"participants": [{"id": "P1", "skill": "pro"}]})


def _fake_trial(spec, pid="P00", skill="non-skilled"):
    return TrialRecord(
        pid,
        skill,
        spec.condition,
        spec.index,
        spec.practice,
        spec.goal,
        spec.scene_seed,
        "scripted-for-test",
        True,
        0,
        10.0 + spec.index,
        0.1,
        0.6,
    )


def _tlx(condition, records):
    return TLXAnswer(dict.fromkeys(SUBSCALES, 50), {pair_key(a, b): a for a, b in PAIRS})


def test_setup_writes_private_files_and_refuses_another_config(tmp_path):
    cfg = _cfg(2)
    store = StudyStore.setup(cfg, tmp_path / "s")
    assert (tmp_path / "s" / "study.yaml").is_file()
    for p in cfg.participants:
        d = store.participant_dir(p.id)
        assert json.loads((d / "session.json").read_text())["participant"] == p.id
        assert os.stat(d).st_mode & 0o077 == 0
    assert os.stat(tmp_path / "s").st_mode & 0o077 == 0
    StudyStore.setup(cfg, tmp_path / "s")  # the same config again: nothing changes
    StudyStore.setup(_cfg(3), tmp_path / "s")  # a participant added after the others
    with pytest.raises(ConfigError, match="set up with another config"):
        StudyStore.setup(_cfg(3, trials=5), tmp_path / "s")
    with pytest.raises(ConfigError, match="unknown participant 'P09'; this study has: P00"):
        StudyStore.open(tmp_path / "s").plan("P09")


def test_a_corrupt_session_file_is_one_line_naming_it(tmp_path):
    store = StudyStore.setup(_cfg(2), tmp_path / "s")
    path = store.participant_dir("P01") / "session.json"
    path.write_text('{"participant": "P01", "trials": [')
    with pytest.raises(DataError) as e:
        store.plan("P01")
    msg = str(e.value)
    assert str(path) in msg and "corrupt" in msg and "\n" not in msg
    path.write_text('{"participant": "P01"}')
    with pytest.raises(DataError, match=r"session file .* is corrupt .*bad entry"):
        store.plan("P01")
    # a trial file that is not JSON, through the session runner
    store2 = StudyStore.setup(_cfg(1), tmp_path / "t")
    spec = store2.plan("P00").trials[0]
    store2.save_trial(_fake_trial(spec))
    bad = store2.trial_path("P00", spec.key)
    bad.write_bytes(b"\xff\xfe")
    with pytest.raises(DataError, match=r"trial file .* is corrupt") as e:
        run_session(store2, "P00", _fake_trial, _tlx)
    assert isinstance(e.value, VlinkError) and str(bad) in str(e.value)


def test_a_session_runs_every_trial_once_then_the_tlx(tmp_path):
    store = StudyStore.setup(_cfg(1, trials=2, practice_trials=1), tmp_path / "s")
    seen = []
    ran = run_session(store, "P00", lambda s: seen.append(s.key) or _fake_trial(s), _tlx)
    plan = store.plan("P00")
    assert seen == [t.key for t in plan.trials] and ran == {"trials": 6, "tlx": 2}
    assert pending(store, "P00") == ([], [])
    assert set(store.tlx(store.cfg.participants[0].id)) == {"with", "without"}
    assert run_session(store, "P00", _fake_trial, _tlx) == {"trials": 0, "tlx": 0}


_KILLED = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    sys.path.insert(0, {tests!r})
    from test_userstudy_protocol import _fake_trial, _tlx
    from vlink.userstudy.session import run_session
    from vlink.userstudy.store import StudyStore
    store = StudyStore.open({folder!r})
    def trial(spec):
        if spec.key == {stuck!r}:
            Path({marker!r}).write_text("in trial")
            time.sleep(60)
        return _fake_trial(spec)
    run_session(store, "P00", trial, _tlx)
""")


def test_a_session_killed_mid_trial_loses_only_that_trial_and_resumes(tmp_path):
    store = StudyStore.setup(_cfg(1, trials=3, practice_trials=0), tmp_path / "s")
    plan = store.plan("P00")
    stuck = plan.trials[4].key  # in the second condition, after the first TLX
    marker = tmp_path / "marker"
    code = _KILLED.format(
        tests=str(ROOT / "tests"), folder=str(store.folder), stuck=stuck, marker=str(marker)
    )
    proc = subprocess.Popen([sys.executable, "-c", code])
    try:
        deadline = time.monotonic() + 60
        while not marker.exists():
            assert proc.poll() is None, "the session ended before the stuck trial"
            assert time.monotonic() < deadline
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(10)
    done = [r.key for r in store.trials("P00")]
    assert done == [t.key for t in plan.trials[:4]]
    assert set(store.tlx("P00")) == {plan.order[0]}
    leftovers = [p for p in store.folder.rglob("*") if p.name.startswith(".tmp-")]
    assert not leftovers
    seen = []
    ran = run_session(store, "P00", lambda s: seen.append(s.key) or _fake_trial(s), _tlx)
    assert seen == [t.key for t in plan.trials[4:]] and ran == {"trials": 2, "tlx": 1}
    assert [r.key for r in store.trials("P00")] == [t.key for t in plan.trials]


def test_same_scenes_pairs_the_conditions_trial_by_trial():
    plan = make_plan(_cfg(2, trials=4, practice_trials=1, same_scenes=True), 1)
    by = {c: [(t.practice, t.index, t.goal, t.scene_seed) for t in plan.trials
              if t.condition == c] for c in plan.order}  # fmt: skip
    assert by["with"] == by["without"] and len(by["with"]) == 5
    assert len({s for *_, s in by["with"]}) == 5
    free = make_plan(_cfg(2, trials=4, practice_trials=1), 1)
    assert [t.scene_seed for t in free.trials if t.condition == "with"] != [
        t.scene_seed for t in free.trials if t.condition == "without"
    ]


def test_the_shipped_config_sets_every_key_to_its_default():
    import yaml

    from vlink.config import load_config

    path = ROOT / "configs" / "study" / "userstudy.yaml"
    cfg = load_config(UserStudyConfig, path)
    assert cfg == UserStudyConfig(participants=cfg.participants)
    raw = yaml.safe_load(path.read_text())
    assert set(raw) == set(UserStudyConfig.model_fields)
    for section in ("human", "answers"):
        assert set(raw[section]) == set(type(getattr(cfg, section)).model_fields)
    assert len(cfg.participants) == 8 and [p.skill for p in cfg.participants].count("skilled") == 4
