"""A bug inside a live trial (an exception that is no vlink error) stops the arm, and the
session says so (mode ``fault``) instead of showing a trial that nothing runs."""

from __future__ import annotations

import time

import numpy as np
from teleop_helpers import session_config


def test_a_bug_in_the_step_faults_the_session_and_stops_the_arm(tmp_path, capsys) -> None:
    from vlink.teleop.session import Session

    s = Session(session_config(tmp_path), tmp_path / "out", workers=False)
    try:
        real, calls = s.ctl.step, []

        def step(*a, **k):
            calls.append(1)
            if len(calls) > 20:
                raise ZeroDivisionError("a planted bug")
            return real(*a, **k)

        s.ctl.step = step
        s.inbox.attach()  # a controlling tab, as the page's websocket gives
        s.inbox.on_keys([], 1)
        time.sleep(0.1)
        s.command("start")
        assert s.mode == "running", s.message
        s.inbox.on_keys(["ArrowUp"], s.inbox.seq + 1)
        deadline = time.monotonic() + 30
        while s.mode == "running" and time.monotonic() < deadline:
            s.inbox.on_keys(["ArrowUp"], s.inbox.seq + 1)
            time.sleep(0.02)
        assert s.mode == "fault", s.message
        assert s.message.startswith("internal error, the arm was stopped: ZeroDivisionError")
        assert not np.any(s.robot.read().qdot)
        assert s.trial.outcome == "fault"
    finally:
        s.close()
    assert "ZeroDivisionError: a planted bug" in capsys.readouterr().err
