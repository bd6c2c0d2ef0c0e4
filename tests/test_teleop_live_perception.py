"""The live session's detector perception across a trial's start: the Kinect worker's replies
(the real worker, run in this process) reach :class:`vlink.teleop.session.LivePerception`,
and the arm holds until the tracker, reset for the trial, has confirmed what it sees."""

from __future__ import annotations

import time

import numpy as np
import pytest
from teleop_helpers import session_config

from vlink.teleop.session import Session
from vlink.teleop.vision import KinectWorker


def _hold(session: Session, keys: list[str], seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        session.inbox.on_keys(keys, session.inbox.seq + 1)
        time.sleep(0.02)


@pytest.fixture
def live(tmp_path):
    cfg = session_config(
        tmp_path, sim={"perception_kind": "detector"}, screens={"renderer": "tiny",
                                                                "worker_timeout_s": 60.0}
    )  # fmt: skip
    session = Session(cfg, None, workers=False)
    try:
        yield session, KinectWorker(cfg)
    finally:
        session.close()


def test_the_arm_holds_until_the_reset_tracker_confirms_the_ball(live) -> None:
    session, worker = live
    session.inbox.attach()
    _hold(session, [], 0.1)
    for _ in range(3):  # idle: the worker's tracker confirms the ball
        session._on_reply(worker.handle(session._request("kinect")))
    in_flight = session._request("kinect")  # sent while idle, answered after Start
    session.command("start")
    assert session.mode == "running", session.message
    session._on_reply(worker.handle(in_flight))
    assert not session.perception.delivered  # the reply of the epoch before the start
    first = worker.handle(session._request("kinect"))
    assert first["frames"] == 1 and first["obstacles"] == []  # reset: the ball is tentative
    session._on_reply(first)
    assert not session.perception.delivered
    p0 = np.array(session.state()["tool"])
    _hold(session, ["ArrowLeft"], 1.5)  # the detector at under 1 fps; the operator pushes
    assert session.mode == "running", session.message
    moved = float(np.linalg.norm(np.array(session.state()["tool"]) - p0))
    assert moved < 1e-6, f"the arm moved {moved * 1e3:.1f} mm with no confirmed track"
    second = worker.handle(session._request("kinect"))
    assert second["frames"] == 2 and len(second["obstacles"]) == 1
    session._on_reply(second)
    assert session.perception.delivered
    _hold(session, ["ArrowLeft"], 2.5)  # towards the ball, now known
    tr = session.trial
    assert np.array(session.state()["tool"])[1] > p0[1] + 0.1
    assert tr.collisions == 0 and tr.min_link_m > 0.0, (tr.min_link_m, tr.closest_link)
