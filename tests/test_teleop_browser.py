"""The live session's page in a real headless chromium: the screens update, and keys drive
the tool past the ball to the goal with the avoidance on."""

from __future__ import annotations

import json
import time

import pytest
from browser import chromium, wait_for
from teleop_helpers import drive_to_goal, served, session_config

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def browser():
    yield from chromium()


def test_keys_drive_past_the_ball_to_the_goal_and_the_screens_update(browser, tmp_path) -> None:
    cfg = session_config(tmp_path)
    with served(cfg, tmp_path / "out") as (session, srv):
        browser.get(srv.url)
        wait_for(browser, "window.vlink.role === 'control'")
        # the three screens and the experimenter's view update
        f0 = wait_for(browser, "window.vlink.frames[0] > 0 && window.vlink.frames[1] > 0 && "
                      "window.vlink.frames[2] > 0 && window.vlink.frames[3] > 0 && "
                      "Object.assign({}, window.vlink.frames)")  # fmt: skip
        time.sleep(2.0)
        f1 = browser.execute_script("return Object.assign({}, window.vlink.frames)")
        assert all(f1[k] > f0[k] + 3 for k in ("0", "1", "2")), (f0, f1)
        for name, width in (("kinect", 256), ("hand_left", 192), ("hand_right", 192)):
            wait_for(browser, f"document.getElementById('{name}').naturalWidth === {width}")
        # the experimenter's view orbits with a drag, and a participant's tab hides it
        from selenium.webdriver.common.action_chains import ActionChains

        view = browser.find_element("id", "experimenter")
        ActionChains(browser).click_and_hold(view).move_by_offset(60, 20).release().perform()
        yaw, pitch, _ = session.orbit
        assert yaw == pytest.approx(0.6 - 0.6) and pitch == pytest.approx(0.5 + 0.2)
        browser.find_element("id", "show_experimenter").click()
        time.sleep(0.5)
        n3 = browser.execute_script("return window.vlink.frames[3]")
        time.sleep(1.5)
        assert browser.execute_script("return window.vlink.frames[3]") == n3
        assert not session.experimenter  # no tab shows it: the worker renders it no more
        browser.find_element("id", "start").click()
        st = wait_for(browser, "window.vlink.state.mode !== 'idle' && window.vlink.state")
        assert st["mode"] == "running", st["message"]
        st = drive_to_goal(browser)
        assert st["avoidance"]["enabled"]
        assert st["mode"] == "done", (st["mode"], st["message"], st["tool"], st["trial"])
        st = browser.execute_script("return window.vlink.state")
        assert st["trial"]["outcome"] == "success" and st["trial"]["collisions"] == 0, (
            st["tool"],
            st["message"],
            st["avoidance"],
        )
        assert browser.find_element("id", "collisions").text == "0"
    rows = json.loads((tmp_path / "out" / "summary.json").read_text())["episodes"]
    assert len(rows) == 1 and rows[0]["success"] and not rows[0]["collided"]
    assert rows[0]["active_time_s"] > 0  # the virtual link took the tool round the ball
    assert rows[0]["min_link_obstacle_m"] > 0 and rows[0]["completion_time_s"] > 1.0
    table = (tmp_path / "out" / "trials.csv").read_text().splitlines()
    assert len(table) == 2 and table[0].startswith("operator,avoidance,")
