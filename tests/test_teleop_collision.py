"""The live session's page in a real headless chromium: without the avoidance, keys driving
straight at the goal through the ball record a collision."""

from __future__ import annotations

import json

import pytest
from browser import chromium, wait_for
from teleop_helpers import drive_to_goal, served, session_config, start_trial

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def browser():
    yield from chromium()


def test_without_avoidance_straight_at_the_goal_records_a_collision(browser, tmp_path) -> None:
    cfg = session_config(tmp_path, avoidance=False)
    with served(cfg, tmp_path / "out") as (_, srv):
        start_trial(browser, srv.url)
        st = drive_to_goal(browser)
        assert st["mode"] == "done", (st["mode"], st["message"], st["tool"], st["trial"])
        wait_for(browser, "document.getElementById('collisions').textContent !== '0'")
        assert not browser.execute_script("return window.vlink.state.avoidance.enabled")
    row = json.loads((tmp_path / "out" / "summary.json").read_text())["episodes"][0]
    assert row["collided"] and row["outcome"] == "collision" and row["min_link_obstacle_m"] < 0
    assert row["active_time_s"] == 0
