"""A ball seen for 1 s, then hidden for 1 s: the held track keeps the stamp of the frame that
last saw it, in process and over TCP, so ``stale_policy: stop`` stops the arm.

The ball is hidden the way the arm or a person hides it: from ``T_HIDE`` on, a white ball
(not an obstacle class) stands 0.3 m in front of it on the camera's line of sight. The depth
there is then the occluder's, in front of the ball's centre, so the tracker must hold the
obstacle's track (forgetting a hidden obstacle is the dangerous mistake) and report it with
its old stamp; an obstacle stamped with the current frame instead looks fresh for ever and
the controller keeps the arm in shared mode next to a ball it has not seen for a second.

The detector is the shipped ONNX model when it exists, else the colour detector (as in
test_runtime_closed_loop.py); the TCP server is ``vlink perceive`` as a subprocess with a
frame timeout long enough that no frame is lost to a slow machine (checked), so the age of
the estimate comes from the tracker alone.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from vlink.controller.kinematics import ArmModel
from vlink.controller.perception import BallState, WorldState
from vlink.data.workspace import kinect_T_world_cam
from vlink.jobs import default_path
from vlink.runtime.perception import DetectorPerception, RemotePerception, RuntimePerceptionConfig
from vlink.study.config import TeleopConfig
from vlink.study.episode import run_episode
from vlink.study.scene import sample_scene
from vlink.study.sim import SimWorld

pytestmark = pytest.mark.slow

MODEL = Path(os.environ.get("VLINK_TEST_MODEL") or default_path("models/yolov2_balls.onnx"))
KIND = "onnx" if MODEL.is_file() else "color"
SCENE_SEED = 1  # the ball is in the operator's way: the tool is near it at T_HIDE
T_HIDE, T_END = 1.0, 2.0
RATE_HZ = 30.0  # the runtime's default
#: the last frame before T_HIDE: the one that last saw the ball
LAST_SEEN_S = (np.ceil(T_HIDE * RATE_HZ) - 1) / RATE_HZ


def _occluder(ball: BallState) -> BallState:
    """A white ball of radius 0.1 m, 0.3 m from ``ball``'s centre towards the Kinect: it
    covers the ball's whole image (angular radius 0.1 / 1.2 against 0.08 / 1.5 rad here),
    lies outside the tracker's association gate and merge distance, and its depth is in
    front of the ball's centre (no free space seen: the track is held, not forgotten)."""
    cam = kinect_T_world_cam()[:3, 3]
    c = np.asarray(ball.center_world, dtype=np.float64)
    towards = (cam - c) / np.linalg.norm(cam - c)
    return BallState(c + 0.3 * towards, 0.1, class_name="white_ball")


class HideAt:
    """Wraps a perception: from sim time ``t_hide`` on, the world it sees has an occluder in
    front of every obstacle (the controller's world is left alone). Records what it returns."""

    def __init__(self, inner, t_hide: float) -> None:
        self.inner, self.t_hide = inner, t_hide
        self.returned: list[tuple[float, list]] = []

    def reset(self) -> None:
        self.inner.reset()
        self.returned.clear()

    def estimates(self, t: float, world: WorldState) -> list:
        if t >= self.t_hide - 1e-12:
            world = replace(world, others=(*world.others, *map(_occluder, world.obstacles)))
        est = self.inner.estimates(t, world)
        self.returned.append((t, est))
        return est

    def figures(self):
        return self.inner.figures()


def _seen_then_hidden(perception) -> HideAt:
    """Query ``perception`` every 10 ms of sim time for T_END s on a still world: one blue
    ball (scene SCENE_SEED's) in front of the arm at home, hidden from T_HIDE on."""
    cfg = TeleopConfig.model_validate({})
    scene = sample_scene(cfg.scene, np.random.default_rng(SCENE_SEED), SCENE_SEED)
    ball = BallState(scene.obstacles[0].center_world, scene.obstacles[0].radius)
    q = ArmModel().q_home
    hide = HideAt(perception, T_HIDE)
    hide.reset()
    for k in range(round(T_END * 100) + 1):
        t = k / 100
        hide.estimates(t, WorldState(t, q, (ball,), ()))
    return hide


def _check_held_with_its_old_stamp(hide: HideAt, latency_s: float) -> None:
    """Seen: fresh (age within a frame period of the latency). Hidden: the same track, still
    reported, stamped LAST_SEEN_S, so its age at T_END is about a second."""
    seen = [(t, e) for t, e in hide.returned if 0.3 <= t < T_HIDE]
    hidden = [(t, e) for t, e in hide.returned if t >= T_HIDE + latency_s + 1e-9]
    assert seen and all(len(e) == 1 for _, e in seen), seen[:3]
    track = seen[-1][1][0].track_id
    for t, (e,) in seen:
        assert latency_s - 1e-9 <= t - e.stamp_s <= latency_s + 1 / RATE_HZ + 0.01 + 1e-9
    assert hidden and all(len(e) == 1 for _, e in hidden), hidden[-1]
    assert {e[0].track_id for _, e in hidden} == {track}  # held, not forgotten
    stamps = sorted({e[0].stamp_s for _, e in hidden})
    assert stamps == pytest.approx([LAST_SEEN_S], abs=1e-9), stamps[-3:]
    t_end, (e_end,) = hide.returned[-1]
    assert t_end - e_end.stamp_s > 0.9  # about a second old: stale for any stale_after_s < 0.9


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def detector():
    if KIND == "onnx":
        from vlink.detector import OnnxDetector

        return OnnxDetector(MODEL, threads=1)
    from vlink.runtime.color_detector import ColorDetector

    return ColorDetector()


@pytest.fixture(scope="module")
def sim():
    world = SimWorld()
    yield ArmModel(), world
    world.close()


@pytest.fixture(scope="module")
def perceive_port():
    """A ``vlink perceive`` subprocess (pybullet is not thread-safe) on a free port."""
    port = _free_port()
    cmd = [
        sys.executable, "-m", "vlink.cli", "perceive", f"transport.port={port}",
        f"perception.detector_kind={KIND}", f"perception.model={MODEL}", "progress=false",
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        yield port
    finally:
        if proc.poll() is None:
            proc.terminate()
        proc.communicate(timeout=30)


#: below the frame period: the estimate of frame k is awaited before frame k + 1 is sent,
#: so the server's one scene slot never holds two (it keeps the newest and skips the other)
TCP_LATENCY_S = 0.02


def _remote(port: int) -> RemotePerception:
    """The controller's end, waiting up to 30 s (wall clock) for each frame's estimate: on a
    loaded machine a slow frame is late, never lost, so only the tracker ages an estimate."""
    transport = {"port": port, "frame_timeout_s": 30, "reconnect_s": 0.05}
    rc = RuntimePerceptionConfig.model_validate(
        {"mode": "tcp", "latency_s": TCP_LATENCY_S, "transport": transport}
    )
    remote = RemotePerception(rc)
    assert remote.client.wait_connected(60), "vlink perceive did not start"
    # the server serves one controller: until the last test's connection is gone it greets
    # this one busy and closes it; the episode starts once it is greeted as the controller
    deadline = time.monotonic() + 60
    while not (remote.client.connected and (h := remote.client.hello) and not h.busy):
        assert time.monotonic() < deadline, "vlink perceive never greeted this controller"
        remote.client.wait_connected(1.0)
        time.sleep(0.02)
    return remote


def _stop_episode(sim, perception):
    """Scene SCENE_SEED under ``stale_policy: stop`` for T_END s with the ball hidden from
    T_HIDE; returns the result, the steps' (t, mode, tool position), and the wrapper."""
    arm, world = sim
    cfg = TeleopConfig.model_validate(
        {"episode": {"time_limit_s": T_END}, "controller": {"stale_policy": "stop"}}
    )
    scene = sample_scene(cfg.scene, np.random.default_rng(SCENE_SEED), SCENE_SEED)
    hide = HideAt(perception, T_HIDE)
    steps: list[tuple[float, str, np.ndarray]] = []
    res = run_episode(
        cfg, scene, "direct", True, hide, "detector", np.random.default_rng(100 + SCENE_SEED),
        world, arm, seed=SCENE_SEED,
        on_step=lambda t, q, x, r: steps.append((t, r.mode, r.p_tool.copy())),
    )  # fmt: skip
    return cfg, scene, res, steps


def _check_the_arm_stops(cfg, scene, res, steps) -> None:
    """Shared or free while the ball is seen; "stopped" at every step once the held
    estimate is older than stale_after_s, the tool near the ball and never nearer."""
    t_stale = LAST_SEEN_S + cfg.controller.stale_after_s
    assert not res.collided, res
    before = [m for t, m, _ in steps if t < T_HIDE]
    assert before and "stopped" not in before
    late = [(t, m, p) for t, m, p in steps if t > t_stale + 1e-6]
    assert len(late) > 100
    assert {m for _, m, _ in late} == {"stopped"}, sorted({m for _, m, _ in late})
    tool = np.array([p for _, _, p in late])
    # the arm holds still, or moves only away from the ball: the operator's command is
    # followed only where it backs away from every stale ball, and the whole-arm
    # protection may open its margin as the estimate ages
    gap = np.linalg.norm(tool - scene.obstacles[0].center_world, axis=1)
    assert np.all(np.diff(gap) >= -1e-9)
    near = np.linalg.norm(tool[0] - scene.obstacles[0].center_world)
    assert near < 2 * cfg.controller.threshold_m  # the stop rule concerns near obstacles


def test_in_process_a_hidden_ball_keeps_the_stamp_of_the_frame_that_last_saw_it(detector):
    p = DetectorPerception(RuntimePerceptionConfig(), np.random.default_rng(0), detector)
    try:
        hide = _seen_then_hidden(p)
    finally:
        p.close()
    assert p.stats.frames == round(T_END * RATE_HZ) + 1  # every frame analysed: none lost
    _check_held_with_its_old_stamp(hide, p.cfg.latency_s)


def test_in_process_a_ball_seen_then_hidden_stops_the_arm_under_stale_policy_stop(sim, detector):
    p = DetectorPerception(RuntimePerceptionConfig(), np.random.default_rng(0), detector)
    try:
        _check_the_arm_stops(*_stop_episode(sim, p))
    finally:
        p.close()


def test_over_tcp_a_hidden_ball_keeps_the_stamp_of_the_frame_that_last_saw_it(perceive_port):
    remote = _remote(perceive_port)
    try:
        hide = _seen_then_hidden(remote)
    finally:
        remote.close()
    # every frame answered (the last, taken at T_END, is due after it)
    assert remote.stats.timeouts == 0 and remote.stats.frames == round(T_END * RATE_HZ)
    _check_held_with_its_old_stamp(hide, TCP_LATENCY_S)


def test_over_tcp_a_ball_seen_then_hidden_stops_the_arm_under_stale_policy_stop(sim, perceive_port):
    remote = _remote(perceive_port)
    try:
        cfg, scene, res, steps = _stop_episode(sim, remote)
    finally:
        remote.close()
    assert remote.stats.timeouts == 0  # every frame answered: the age is the tracker's
    _check_the_arm_stops(cfg, scene, res, steps)
