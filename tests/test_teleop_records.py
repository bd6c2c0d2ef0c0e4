"""A live session's records: the trials table and summary (a study episode's fields, one
row per trial, kept across sessions in one folder) and the LeRobotDataset of its trials."""

from __future__ import annotations

import csv
import dataclasses
import json
import time

import numpy as np
import pytest
from teleop_helpers import keys_towards, served, session_config

from vlink.study.episode import EpisodeResult

pytestmark = pytest.mark.slow


def _drive(session, timeout_s: float = 60.0) -> None:
    """Steer the tool to the goal through the browser input, as a page's keys would."""
    session.inbox.attach()
    session.inbox.on_keys([], 1)
    time.sleep(0.1)
    session.command("start")
    assert session.mode == "running", session.message
    end = time.monotonic() + timeout_s
    while session.mode == "running" and time.monotonic() < end:
        st = session.state()
        e = np.array(st["goal"]) - np.array(st["tool"])
        session.inbox.on_keys(keys_towards(e, st["avoidance"]["active"]), session.inbox.seq + 1)
        time.sleep(0.03)


def test_trials_append_to_the_table_and_the_lerobot_dataset(tmp_path) -> None:
    from vlink.study.recorder import load_dataset

    cfg = session_config(tmp_path)
    out, rec = tmp_path / "out", tmp_path / "rec"
    with served(cfg, out) as (session, _):
        session.recorder = None  # this session: the table only
        _drive(session)
        assert session.mode == "done"
    # a second session in the same folder appends its trials, and records them
    from vlink.teleop.session import Session

    s = Session(cfg, out, record=rec)
    try:
        _drive(s)
        assert s.mode == "done" and s.trial.outcome == "success"
        s.command("reset")
        for _ in range(6):  # the page's heartbeat
            s.inbox.on_keys([], s.inbox.seq + 1)
            time.sleep(0.05)
        s.command("start")
        s.inbox.on_keys(["ArrowLeft"], s.inbox.seq + 1)
        time.sleep(0.3)
        s.command("stop")  # a stopped trial is a row too
    finally:
        s.close()
    summary = json.loads((out / "summary.json").read_text())
    rows = summary["episodes"]
    assert [r["outcome"] for r in rows] == ["success", "success", "stopped"]
    assert [r["index"] for r in rows] == [0, 1, 2]
    fields = {f.name for f in dataclasses.fields(EpisodeResult)} - {"trajectory"}
    assert fields <= set(rows[0]) and rows[0]["operator"] == "person"
    with (out / "trials.csv").open() as f:
        table = list(csv.DictReader(f))
    assert len(table) == 3 and table[1]["success"] == "True" and table[2]["success"] == "False"
    assert json.loads(table[0]["goal_xyz"]) == pytest.approx(cfg.sim.scenes[0].goal)
    ds = load_dataset(rec)
    assert ds.meta.total_episodes == 2  # the success and the stopped trial
    frame = ds[0]
    assert tuple(frame["observation.images.kinect"].shape[-2:]) == (212, 256)
    states = np.stack([ds[i]["observation.state"].numpy() for i in range(len(ds))])
    assert np.ptp(states, axis=0).max() > 0.1  # the arm moved across the recorded frames
    assert "reach the goal" in frame["task"]
