"""The gamepad path through the real browser: a scripted Gamepad API in the page (the
browser's own API replaced, nothing of vlink's), sticks, buttons, rumble and bad values."""

from __future__ import annotations

import time

import numpy as np
import pytest
from browser import chromium, inject, wait_for
from teleop_helpers import SCENE, served, session_config

pytestmark = pytest.mark.slow

#: navigator.getGamepads() returns window.__pad, a standard-mapping pad the test moves;
#: its vibrationActuator records every effect it is asked to play
PAD = """
window.__rumble = [];
window.__pad = {
  id: "scripted pad (STANDARD GAMEPAD)", index: 0, connected: true, mapping: "standard",
  timestamp: 0, axes: [0, 0, 0, 0],
  buttons: Array.from({length: 17}, () => ({pressed: false, touched: false, value: 0})),
  vibrationActuator: {type: "dual-rumble", playEffect(kind, p) {
    window.__rumble.push([kind, p.strongMagnitude]); return Promise.resolve("complete"); }},
};
navigator.getGamepads = () => [window.__pad.connected ? window.__pad : null];
window.__press = (i, v) => {
  window.__pad.buttons[i] = {pressed: v > 0.5, touched: v > 0, value: v}; };
"""


@pytest.fixture(scope="module")
def browser():
    yield from chromium()


def _tool(session) -> np.ndarray:
    return np.array(session.state()["tool"])


def test_sticks_drive_start_button_starts_rumble_follows_the_force(browser, tmp_path) -> None:
    inject(browser, PAD)
    cfg = session_config(tmp_path, device={"type": "gamepad"})
    with served(cfg, tmp_path / "out", workers=False) as (session, srv):
        browser.get(srv.url)
        wait_for(browser, "window.vlink.role === 'control'")
        wait_for(browser, "window.vlink.state && window.vlink.state.mode === 'idle'")
        time.sleep(0.3)
        browser.execute_script("window.__press(9, 1)")  # Start
        wait_for(browser, "window.vlink.state.mode === 'running'")
        browser.execute_script("window.__press(9, 0)")
        p0 = _tool(session)
        browser.execute_script("window.__pad.axes = [-1, 0, 0, 0]")  # left stick left: +y
        time.sleep(0.4)
        p1 = _tool(session)
        assert p1[1] - p0[1] > 0.02 and abs(p1[0] - p0[0]) < 0.5 * (p1[1] - p0[1])  # +y mostly
        # on to the ball: the avoidance's damper force shows on the page and rumbles the pad
        wait_for(browser, "window.vlink.state.avoidance.active", timeout_s=10)
        wait_for(browser, "window.vlink.state.force_n > 0.5")
        wait_for(browser, "window.__rumble.length > 0")
        kind, strength = browser.execute_script("return window.__rumble[window.__rumble.length-1]")
        assert kind == "dual-rumble" and 0 < strength <= 1
        browser.execute_script("window.__pad.axes = [0, 0, 0, 0]")
        time.sleep(0.3)
        still = _tool(session)
        time.sleep(0.3)
        assert np.linalg.norm(_tool(session) - still) < 0.004  # inside the deadband: held
        assert session.mode == "running"
        browser.execute_script("window.__press(8, 1)")  # Back: stop
        wait_for(browser, "window.vlink.state.mode === 'stopped'")


def _start_pushing(browser, url: str) -> None:
    """Open the page with the scripted pad, press Start, and push the left stick."""
    browser.get(url)
    wait_for(browser, "window.vlink.state && window.vlink.state.mode === 'idle'")
    time.sleep(0.3)
    browser.find_element("id", "start").click()
    wait_for(browser, "window.vlink.state.mode === 'running'")
    browser.execute_script("window.__pad.axes = [-1, 0, 0, 0]")


@pytest.mark.parametrize("bad", ["NaN", "1e9"])
def test_nan_or_huge_stick_values_stop_the_arm(browser, tmp_path, bad) -> None:
    inject(browser, PAD)
    cfg = session_config(tmp_path, device={"type": "gamepad"})
    with served(cfg, tmp_path / "out", workers=False) as (session, srv):
        _start_pushing(browser, srv.url)
        time.sleep(0.5)
        browser.execute_script(f"window.__pad.axes = [-1, {bad}, 0, 0]")
        st = wait_for(browser, "window.vlink.state.mode === 'fault' && window.vlink.state")
        assert "gamepad: axis 1 reads" in st["message"] and "stopped" in st["message"]
        q = session.robot.read().q
        time.sleep(0.4)
        assert np.array_equal(session.robot.read().q, q)
        assert abs(session.state()["tool"][1] - SCENE["start"][1]) > 0.02  # it had moved


def test_pad_unplugged_mid_trial_stops_the_arm(browser, tmp_path) -> None:
    inject(browser, PAD)
    cfg = session_config(tmp_path, device={"type": "gamepad"})
    with served(cfg, tmp_path / "out", workers=False) as (session, srv):
        _start_pushing(browser, srv.url)
        time.sleep(0.4)
        browser.execute_script("window.__pad.connected = false")  # unplugged: no pad at all
        st = wait_for(browser, "window.vlink.state.mode === 'fault' && window.vlink.state")
        assert st["message"].startswith("gamepad: no input from the controlling tab")
        q = session.robot.read().q
        time.sleep(0.3)
        assert np.array_equal(session.robot.read().q, q)
        assert st["trial"]["outcome"] == "fault"
