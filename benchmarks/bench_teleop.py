"""Benchmark of a live session (``vlink teleop``) with its page open in headless chromium.

    .venv/bin/python benchmarks/bench_teleop.py [--seconds 20] [--perception detector]
        [--presses 30] [--frames 30] [--realtime PRIO]

0. each camera of the screens rendered alone, with and without the shadow pass, and its
   JPEG encode (what the screens cost before anything else shares the CPU);

Then one session on a free port, the page open in Debian's chromium (Selenium, as the tests),
a trial started and the tool driven back and forth with the keyboard for ``--seconds``:

1. the control loop at 500 Hz (:func:`vlink.study.loop.teleop_loop`): each tick's start
   lateness (median / p99 [ms]) and the overruns (ticks starting more than one period late)
   as a fraction of the trial's ticks;
2. the Kinect frame (+ the detector with ``--perception detector``): frames per second
   delivered, and the worker's cost per frame (render, detect) median / p99 [ms];
3. the screens: frames per second each screen reached the page (the page counts them),
   and the screens worker's cost per frame (both hand-eye cameras; the experimenter view);
4. input-to-screen latency, measured in the browser: from a key's ``keydown`` to the first
   hand-eye frame rendered from a state that had that key (median / p99 [ms] over
   ``--presses`` presses).

The machine is shared: other jobs load the CPU, so figures vary from run to run; the
load average is printed with them.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _args import positive_int

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))


def _ms(x: list[float]) -> str:
    a = 1000.0 * np.asarray(x, dtype=float)
    return f"{np.median(a):.2f} / {np.percentile(a, 99):.2f} ms" if a.size else "-"


def camera_costs(cfg, n: int) -> list[str]:
    """Each camera's render alone in this process (no loop, no browser), ``n`` frames:
    median / p99, with and without the shadow pass, and the JPEG encode."""
    from vlink.data.render import KinectCamera, Light, connect
    from vlink.data.scene import add_ball, build_workspace, set_arm
    from vlink.data.workspace import kinect_T_world_cam
    from vlink.teleop.cameras import hand_eye_poses, orbit_pose, pinhole
    from vlink.teleop.vision import jpeg

    client = connect(cfg.screens.renderer)
    wsp = build_workspace(client)
    q = np.array([0.3, 0.6, 0.0, -1.2, 0.0, 1.0, 0.0])
    set_arm(wsp, q)
    add_ball(client, np.array([0.53, -0.1, 0.45]), 0.05, (0.05, 0.2, 0.85, 1.0), 4)
    from vlink.controller.kinematics import ArmModel

    p, R = ArmModel().tool_pose(q)
    s = cfg.screens
    cams = {
        "Kinect 512x424 (the detector's)": (KinectCamera.kinect_v2(), kinect_T_world_cam()),
        f"Kinect {s.kinect_size[0]}x{s.kinect_size[1]} (oracle)": (
            pinhole(s.kinect_size, 70.6), kinect_T_world_cam()),
        f"hand-eye {s.hand_eye_size[0]}x{s.hand_eye_size[1]} (one of 2)": (
            pinhole(s.hand_eye_size, s.hand_eye_fov_deg), hand_eye_poses(p, R)[0]),
        f"experimenter {s.experimenter_size[0]}x{s.experimenter_size[1]}": (
            pinhole(s.experimenter_size, 55.0, near=0.1), orbit_pose(0.6, 0.5, 2.2)),
    }  # fmt: skip
    out = []
    for name, (cam, T) in cams.items():
        row = []
        for shadow in (False, True):
            light = Light(shadow=shadow)
            cam.render(client, T, light, segmentation=False)
            ts = []
            for _ in range(n):
                t0 = time.perf_counter()
                rgb, _, _ = cam.render(client, T, light, segmentation=False)
                ts.append(time.perf_counter() - t0)
            row.append(_ms(ts))
        t0 = time.perf_counter()
        for _ in range(n):
            jpeg(rgb, s.jpeg_quality)
        row.append(f"{1000 * (time.perf_counter() - t0) / n:.2f} ms")
        out.append(f"   {name}: {row[0]} (with shadows {row[1]}); JPEG {row[2]}")
    client.disconnect()
    return [f"0. each camera alone ({client.renderer}), median / p99:", *out]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=positive_int, default=20)
    ap.add_argument("--perception", choices=["oracle", "detector"], default="detector")
    ap.add_argument("--presses", type=positive_int, default=30)
    ap.add_argument("--frames", type=positive_int, default=30, help="frames per camera in 0.")
    ap.add_argument(
        "--realtime",
        type=int,
        default=0,
        metavar="PRIO",
        help="loop.realtime_priority (SCHED_FIFO 1-99; 0: an ordinary thread)",
    )
    args = ap.parse_args()
    from browser import open_browser, wait_for
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys
    from teleop_helpers import served, session_config

    tmp = Path(tempfile.mkdtemp(prefix="vlink-bench-teleop-"))
    # the session's own 500 Hz loop and worker limits (session_config's are the tests'),
    # kept running when late (its overruns counted, not its safe stop)
    cfg = session_config(tmp, sim={"perception_kind": args.perception,
                                   "episode": {"time_limit_s": 600}},
                         loop={"stop_after_s": 600, "realtime_priority": args.realtime},
                         screens={})  # fmt: skip
    costs = camera_costs(cfg, args.frames)
    driver = open_browser()
    try:
        with served(cfg, tmp / "out") as (s, srv):
            driver.get(srv.url)
            wait_for(driver, "window.vlink.state && window.vlink.state.mode === 'idle'", 60)
            time.sleep(0.5)
            driver.find_element("id", "start").click()
            wait_for(driver, "window.vlink.state.mode === 'running'")
            wait_for(driver, "window.vlink.state.avoidance.controller_mode !== 'waiting'", 60)
            # measure from here: the workers warm, the trial running
            for v in s.timings.values():
                v.clear()
            steps0 = s.steps
            k0 = len(s.links["kinect"].round_trips)
            f0 = driver.execute_script("return Object.assign({}, window.vlink.frames)")
            t0 = time.monotonic()
            keys = [Keys.ARROW_UP, Keys.ARROW_DOWN]
            n = 0
            driver.execute_script("window.vlink.latency = []")
            while time.monotonic() - t0 < args.seconds or n < args.presses:
                key = keys[n % 2]
                ActionChains(driver).key_down(key).perform()
                time.sleep(0.25)
                ActionChains(driver).key_up(key).perform()
                time.sleep(0.1)
                n += 1
            wall = time.monotonic() - t0
            f1 = driver.execute_script("return Object.assign({}, window.vlink.frames)")
            lat = driver.execute_script("return window.vlink.latency")
            kin = len(s.links["kinect"].round_trips) - k0
            timings = dict(s.timings)
            mode, msg, k_aim = s.mode, s.message, s._kinect_rate()
            s.command("stop")  # the trial's loop returns its report: overruns, lateness
            wait_for(driver, "window.vlink.state.mode !== 'running'")
            time.sleep(0.2)
            # the whole trial's ticks (from Start, warm-up included)
            steps, over, late_s = s.steps, s.overruns, list(s.lateness_s)
    finally:
        driver.quit()
    load = os.getloadavg()
    print(f"vlink teleop benchmark: {wall:.1f} s, perception {args.perception}, "
          f"loop priority {'SCHED_FIFO ' + str(args.realtime) if args.realtime else 'ordinary'}, "
          f"{os.cpu_count()} CPUs, load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}; "
          f"session ended {mode}{': ' + msg if msg else ''}")  # fmt: skip
    print("\n".join(costs))
    rate = cfg.loop.rate_hz
    share = 100 * over / max(steps, 1)
    print(f"1. control loop at {rate:g} Hz (study.loop.teleop_loop, wall clock): "
          f"{(s.steps - steps0) / wall:.0f} ticks/s while measured; tick start lateness "
          f"{_ms(late_s)}; overruns {over} of {steps} ticks ({share:.2f} %, aim < 0.1 %)"
          )  # fmt: skip
    print(f"2. Kinect{' + detector' if args.perception == 'detector' else ''}: "
          f"{kin / wall:.1f} frames/s (aim {k_aim:g}); render "
          f"{_ms(timings.get('render', []))}, detect+localise+track "
          f"{_ms(timings.get('detect', []))}")  # fmt: skip
    fps = {k: (f1[k] - f0[k]) / wall for k in f1}
    print(f"3. screens at the page: Kinect {fps['0']:.1f}, hand-eye {fps['1']:.1f} / "
          f"{fps['2']:.1f}, experimenter {fps['3']:.1f} frames/s (aim {cfg.screens.rate_hz:g}); "
          f"both hand-eye renders {_ms(timings.get('hand_eye', []))}, experimenter "
          f"{_ms(timings.get('experimenter', []))}")  # fmt: skip
    print(
        f"4. input to screen in the browser: {_ms([x / 1000 for x in lat])} over "
        f"{len(lat)} key changes (aim <= 100 ms)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
