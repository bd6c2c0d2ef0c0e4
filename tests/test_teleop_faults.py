"""A live session's faults, each stopping the arm or refusing to start with one line: the
port taken, the detector process killed, the controlling tab closed (in the browser)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from browser import chromium, wait_for
from teleop_helpers import served, session_config

from vlink.teleop.server import PortTaken, reserve_port

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def browser():
    yield from chromium()


def test_a_taken_port_is_one_line_before_any_work(tmp_path) -> None:
    held = socket.socket()
    held.bind(("127.0.0.1", 0))
    held.listen(1)
    port = held.getsockname()[1]
    try:
        with pytest.raises(PortTaken, match=f"port {port} on 127.0.0.1 is already taken"):
            reserve_port(port)
        t0 = time.monotonic()
        r = subprocess.run(
            [sys.executable, "-m", "vlink.cli", "teleop", f"server.port={port}", "--out",
             str(tmp_path / "out"), "--duration", "60"],
            capture_output=True, text=True, cwd=ROOT, timeout=120,
        )  # fmt: skip
        took = time.monotonic() - t0
    finally:
        held.close()
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert lines == [
        f"vlink teleop: error: port {port} on 127.0.0.1 is already taken (another vlink "
        "teleop?): give server.port=PORT, or server.port=0 for any free one"
    ], r.stderr
    assert took < 45  # refused before the session started, not after its --duration
    assert not (tmp_path / "out" / "summary.json").exists()


def _hold(session, keys: list[str], seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        session.inbox.on_keys(keys, session.inbox.seq + 1)
        time.sleep(0.05)


def test_the_detector_process_killed_mid_trial_stops_the_arm(tmp_path) -> None:
    cfg = session_config(
        tmp_path, sim={"perception_kind": "detector", "episode": {"time_limit_s": 120.0}}
    )
    with served(cfg, tmp_path / "out") as (session, _):
        session.inbox.attach()
        _hold(session, [], 0.3)
        session.command("start")
        assert session.mode == "running", session.message
        deadline = time.monotonic() + 30
        while not session.perception.delivered and time.monotonic() < deadline:
            _hold(session, [], 0.1)  # the arm waits for the detector's first report
        assert session.perception.delivered
        p0 = np.array(session.state()["tool"])
        _hold(session, ["ArrowLeft"], 0.6)
        assert np.array(session.state()["tool"])[1] > p0[1] + 0.02  # driving, detector in loop
        os.kill(session.links["kinect"].pid, signal.SIGKILL)
        end = time.monotonic() + 10
        while session.mode == "running" and time.monotonic() < end:
            _hold(session, ["ArrowLeft"], 0.05)
        assert session.mode == "fault"
        assert session.message == (
            "the detector process ended (exit code -9): the arm was stopped"
        ), session.message
        q = session.robot.read().q
        _hold(session, ["ArrowLeft"], 0.4)  # the operator still pushes: nothing moves
        assert np.array_equal(session.robot.read().q, q)
    row = json.loads((tmp_path / "out" / "summary.json").read_text())["episodes"][0]
    assert row["outcome"] == "fault" and row["perception"] == "detector", (
        row["notes"],
        row["min_link_obstacle_m"],
        row["closest_link"],
        row["min_tool_obstacle_m"],
    )


def test_the_controlling_tab_closed_mid_trial_stops_the_arm_and_a_second_tab_watches(
    browser, tmp_path
) -> None:
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    cfg = session_config(tmp_path)
    with served(cfg, tmp_path / "out", workers=False) as (session, srv):
        browser.get(srv.url)
        wait_for(browser, "window.vlink.state && window.vlink.state.mode === 'idle'")
        first = browser.current_window_handle
        browser.switch_to.new_window("tab")
        browser.get(srv.url)
        assert wait_for(browser, "window.vlink.role") == "watch"
        wait_for(browser, "window.vlink.state")
        assert browser.find_element("id", "start").get_attribute("disabled") == "true"
        browser.switch_to.window(first)
        time.sleep(0.3)
        browser.find_element("id", "start").click()
        wait_for(browser, "window.vlink.state.mode === 'running'")
        browser.switch_to.window(browser.window_handles[1])
        ActionChains(browser).key_down(Keys.ARROW_UP).perform()  # a watcher's keys do nothing
        time.sleep(0.3)
        ActionChains(browser).key_up(Keys.ARROW_UP).perform()
        assert abs(session.state()["tool"][0] - cfg.sim.scenes[0].start[0]) < 1e-3
        browser.switch_to.window(first)
        ActionChains(browser).key_down(Keys.ARROW_LEFT).perform()
        time.sleep(0.6)
        assert session.state()["tool"][1] > cfg.sim.scenes[0].start[1] + 0.02
        assert session.mode == "running", session.message
        browser.close()  # the controlling tab, mid-trial, a key held
        end = time.monotonic() + 5
        while session.mode == "running" and time.monotonic() < end:
            time.sleep(0.05)
        assert session.mode == "fault" and "tab closed" in session.message
        q = session.robot.read().q
        time.sleep(0.5)
        assert np.array_equal(session.robot.read().q, q)
        browser.switch_to.window(browser.window_handles[0])
        st = wait_for(browser, "window.vlink.state.mode === 'fault' && window.vlink.state")
        assert st["trial"]["outcome"] == "fault"
    row = json.loads((tmp_path / "out" / "summary.json").read_text())["episodes"][0]
    assert row["outcome"] == "fault" and "tab closed" in " ".join(row["notes"])


def test_a_second_tab_is_refused_where_the_config_says_so(browser, tmp_path) -> None:
    cfg = session_config(tmp_path, server={"port": 0, "extra_tabs": "refuse"})
    with served(cfg, tmp_path / "out", workers=False) as (session, srv):
        browser.get(srv.url)
        wait_for(browser, "window.vlink.role === 'control'")
        browser.switch_to.new_window("tab")
        browser.get(srv.url)
        wait_for(browser, "window.vlink.refused && window.vlink.closed")
        assert "refused" in browser.find_element("id", "role").text
        browser.close()
        browser.switch_to.window(browser.window_handles[0])
        assert browser.execute_script("return window.vlink.role") == "control"
        assert session.inbox.attached
