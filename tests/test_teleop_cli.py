"""``vlink teleop`` from the console, and the trial's timer."""

from __future__ import annotations

import re
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import yaml
from teleop_helpers import session_config

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_the_console_job_serves_the_page_on_localhost_and_writes_its_outputs(tmp_path) -> None:
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "vlink.cli", "teleop", "server.port=0", "--out", str(out),
         "--duration", "30", "--no-avoidance"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )  # fmt: skip
    try:
        line = proc.stdout.readline()
        m = re.search(r"open (http://127\.0\.0\.1:(\d+)/) \(device keyboard, perception oracle, "
                      r"avoidance off\)", line)  # fmt: skip
        assert m, line
        page = urllib.request.urlopen(m.group(1), timeout=10).read().decode()
        assert '<img id="kinect"' in page and "/static/app.js" in page
        js = urllib.request.urlopen(m.group(1) + "static/app.js", timeout=10).read().decode()
        assert "new WebSocket" in js and "http" not in js.replace("location.host", "")
        proc.terminate()  # as Ctrl-C: the session ends, closes its workers, prints its summary
        rest, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
        assert re.search(r"trials +0\n", rest) and str(out / "trials.csv") in rest
    finally:
        if proc.poll() is None:
            proc.kill()
    saved = yaml.safe_load((out / "config.yaml").read_text())
    assert saved["avoidance"] is False and saved["device"]["type"] == "keyboard"
    assert "Traceback" not in err


def test_the_timer_runs_from_the_first_motion_not_from_start(tmp_path) -> None:
    from vlink.teleop.session import Session

    s = Session(session_config(tmp_path), tmp_path / "out", workers=False)
    try:
        s.inbox.attach()
        s.inbox.on_keys([], 1)
        time.sleep(0.1)
        s.command("start")
        for _ in range(8):  # running, the hand still
            s.inbox.on_keys([], s.inbox.seq + 1)
            time.sleep(0.05)
        st = s.state()
        assert st["mode"] == "running" and not st["trial"]["started"]
        assert st["trial"]["elapsed_s"] == 0.0
        t0 = time.monotonic()
        for _ in range(8):
            s.inbox.on_keys(["ArrowLeft"], s.inbox.seq + 1)
            time.sleep(0.05)
        st = s.state()
        # the timer is on the loop's clock, which the wall's bounds (plus a tick or two)
        assert st["trial"]["started"]
        assert 0 < st["trial"]["elapsed_s"] <= time.monotonic() - t0 + 0.05
        assert np.array(st["tool"])[1] > -0.30
    finally:
        s.close()


def test_realtime_priority_puts_the_calling_thread_under_fifo_or_warns(recwarn) -> None:
    import os
    import threading

    from vlink.teleop.realtime import set_fifo

    assert set_fifo(0, "nothing") is False
    seen: dict[str, object] = {}

    def body() -> None:
        seen["took"] = set_fifo(3, "a test thread")
        seen["policy"] = os.sched_getscheduler(0)

    t = threading.Thread(target=body)
    t.start()
    t.join()
    if seen["took"]:
        assert seen["policy"] == os.SCHED_FIFO
        assert os.sched_getscheduler(0) != os.SCHED_FIFO  # that thread only, not this one
    else:
        assert any("refused SCHED_FIFO for a test thread" in str(w.message) for w in recwarn)
