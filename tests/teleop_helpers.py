"""What the teleop tests share: a session served on a free port, a scenes file, steering."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from vlink.teleop.config import SessionConfig

#: start and goal 0.40 m apart along +y, a ball of 5 cm 3 cm off the straight line
SCENE = {
    "start": [0.50, -0.30, 0.45],
    "goal": [0.50, 0.10, 0.45],
    "obstacles": [{"center": [0.53, -0.10, 0.45], "radius": 0.05}],
    "name": "past the ball",
}


#: the tests' control rate [Hz] and lateness limit [s]: the shared 2-core VM, with chromium
#: and the render workers beside the loop (and other jobs), does not hold 500 Hz
#: (benchmarks/bench_teleop.py measures that), and the loop stops the arm when it falls
#: behind; here behaviour, not timing, is tested, so a slow loop only moves the arm slower
TEST_RATE_HZ = 125.0
TEST_LATENESS_S = 60.0


def session_config(tmp: Path, **over: Any) -> SessionConfig:
    """A small, quick session on a free port with :data:`SCENE` (``over``: top-level keys),
    its loop at :data:`TEST_RATE_HZ`, lateness and worker limits that a loaded VM meets."""
    from vlink.study.scenes_file import with_scenes

    f = tmp / "scenes.yaml"
    f.write_text(yaml.safe_dump({"scenes": [SCENE]}))
    over = {
        "loop": {"rate_hz": TEST_RATE_HZ, "stop_after_s": TEST_LATENESS_S},
        "screens": {"worker_timeout_s": 60.0},
        "sim": {"episode": {"time_limit_s": 120.0}},
        **over,
    }
    base = SessionConfig.model_validate({"server": {"port": 0}, **over})
    sim = with_scenes(base.sim, f)
    return SessionConfig.model_validate({**base.model_dump(), "sim": sim.model_dump()})


@contextlib.contextmanager
def served(cfg: SessionConfig, out: Path, workers: bool = True) -> Iterator[tuple[Any, Any]]:
    """``(session, server)`` running; both closed at the end."""
    from vlink.teleop.server import TeleopServer
    from vlink.teleop.session import Session

    s = Session(cfg, out, workers=workers)
    try:
        srv = TeleopServer(s, cfg.server.port).start()
        try:
            yield s, srv
        finally:
            srv.close()
    finally:
        s.close()


def keys_towards(e: np.ndarray, sliding: bool = False, tol: float = 0.006) -> list[str]:
    """The keys (``KeyboardEvent.code``) that move the tool along the error ``e`` (3,) [m]
    (the keyboard map), Shift
    for fine motion within 4 cm. ``sliding`` (the virtual link holds the tool on its
    sphere): only the key of the largest error, as a person leans on the ball's side and
    lets the avoidance slide the tool round it."""
    keys = []
    main = int(np.argmax(np.abs(e)))
    for axis, (pos, neg) in enumerate((("ArrowUp", "ArrowDown"), ("ArrowLeft", "ArrowRight"),
                                       ("KeyR", "KeyF"))):  # fmt: skip
        if sliding and axis != main:
            continue
        if e[axis] > tol:
            keys.append(pos)
        elif e[axis] < -tol:
            keys.append(neg)
    if float(np.linalg.norm(e)) < 0.04:
        keys.append("ShiftLeft")
    return keys


def drive_to_goal(driver: Any, timeout_s: float = 40.0) -> dict:
    """Press and release keys in the page, steering the tool (as the page shows it) to the
    goal, until the trial ends; the last state."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    names = {
        "ArrowUp": Keys.ARROW_UP, "ArrowDown": Keys.ARROW_DOWN, "ArrowLeft": Keys.ARROW_LEFT,
        "ArrowRight": Keys.ARROW_RIGHT, "ShiftLeft": Keys.SHIFT, "KeyR": "r", "KeyF": "f",
    }  # fmt: skip
    held: set[str] = set()
    end = time.monotonic() + timeout_s
    st = driver.execute_script("return window.vlink.state")
    try:
        while time.monotonic() < end:
            st = driver.execute_script("return window.vlink.state")
            if st["mode"] != "running":
                time.sleep(0.2)  # the state after the trial ended
                st = driver.execute_script("return window.vlink.state")
                break
            e = np.array(st["goal"]) - np.array(st["tool"])
            want = set(keys_towards(e, sliding=st["avoidance"]["active"]))
            chain = ActionChains(driver)
            for k in held - want:
                chain.key_up(names[k])
            for k in want - held:
                chain.key_down(names[k])
            if want != held:
                chain.perform()
            held = want
            time.sleep(0.03)
    finally:
        chain = ActionChains(driver)
        for k in held:
            chain.key_up(names[k])
        chain.perform()
    return st


def start_trial(driver: Any, url: str) -> None:
    """Open the page as the controlling tab and press Start; the trial is running."""
    from browser import wait_for

    driver.get(url)
    wait_for(driver, "window.vlink.role === 'control' && window.vlink.state")
    wait_for(driver, "window.vlink.state.message === 'press Start (Enter) to begin' || "
             "window.vlink.state.mode === 'idle'")  # fmt: skip
    driver.find_element("id", "start").click()
    st = wait_for(driver, "window.vlink.state.mode !== 'idle' && window.vlink.state")
    assert st["mode"] == "running", st["message"]
