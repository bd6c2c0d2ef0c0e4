"""Perception as its own process over TCP: garbage on the socket, the process killed, staleness.

The detector is the shipped ONNX model when it exists, else the colour detector (as in
test_runtime_closed_loop.py). Episodes are real; the server is ``vlink perceive``'s own
as a subprocess (pybullet is not thread-safe), SIGKILLed mid-episode where it dies.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vlink.controller.kinematics import ArmModel
from vlink.jobs import default_path
from vlink.runtime.perception import RemotePerception, RuntimePerceptionConfig
from vlink.study.config import TeleopConfig
from vlink.study.episode import run_episode
from vlink.study.scene import sample_scene
from vlink.study.sim import SimWorld

pytestmark = pytest.mark.slow

MODEL = Path(os.environ.get("VLINK_TEST_MODEL") or default_path("models/yolov2_balls.onnx"))
KIND = "onnx" if MODEL.is_file() else "color"
SCENE_SEED = 1


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def sim():
    world = SimWorld()
    yield ArmModel(), world
    world.close()


def _cfg(time_limit: float, policy: str = "hold") -> TeleopConfig:
    return TeleopConfig.model_validate(
        {"episode": {"time_limit_s": time_limit}, "controller": {"stale_policy": policy}}
    )


def _remote(port: int, timeout: float = 0.5) -> RemotePerception:
    rc = RuntimePerceptionConfig.model_validate(
        {
            "mode": "tcp",
            "transport": {"port": port, "frame_timeout_s": timeout, "reconnect_s": 0.05},
        }
    )
    return RemotePerception(rc)


def _episode(sim, cfg, perception, record_every=0):
    arm, world = sim
    scene = sample_scene(cfg.scene, np.random.default_rng(SCENE_SEED), SCENE_SEED)
    res = run_episode(
        cfg, scene, "direct", True, perception, "detector-tcp",
        np.random.default_rng(100 + SCENE_SEED), world, arm, seed=SCENE_SEED,
        record_every=record_every,
    )  # fmt: skip
    return scene, res


def _spawn(*overrides: str) -> tuple[subprocess.Popen, int]:
    """Start ``vlink perceive`` on a free port (pybullet is not thread-safe: a process)."""
    port = _free_port()
    cmd = [
        sys.executable, "-m", "vlink.cli", "perceive", f"transport.port={port}",
        f"perception.detector_kind={KIND}", f"perception.model={MODEL}", "progress=false",
        *overrides,
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    return proc, port


def _stop(proc: subprocess.Popen) -> str:
    if proc.poll() is None:
        proc.terminate()
    out, _ = proc.communicate(timeout=30)
    return out


def test_garbage_on_the_socket(sim):
    from vlink.study.preflight import check_study_perception

    proc, port = _spawn("perception.faults.garbage_frac=0.15")
    # a frame slow to come on a busy machine is late, not lost (a drop or a stall of the
    # stream, 1 s, ends a wait sooner)
    remote = _remote(port, timeout=3.0)
    try:
        study = TeleopConfig.model_validate(
            {"perception_kind": "detector", "workers": 1, "perception": {"detector": {
                "mode": "tcp", "transport": {"port": port, "connect_wait_s": 60}}}}
        )  # fmt: skip
        check_study_perception(study)  # waits for the server as a study does, then passes
        assert remote.client.connected, "vlink perceive did not start"
        _, res = _episode(sim, _cfg(12.0), remote)
    finally:
        remote.close()
        out = _stop(proc)
    assert not res.collided and res.outcome == "success", res
    st = remote.client.stats
    assert st.malformed + st.disconnects > 0, out  # the client saw the garbage and lived
    # of the scenes that reached the server most came back as estimates: lost are the
    # garbled ones (15 %) and the one or two in flight when a garbled stream is dropped.
    # Scenes not sent while the client reconnects are not counted: how many there are is
    # the wall time of a reconnect over the speed of the simulation, not the link's doing
    assert remote.stats.frames >= 0.5 * st.sent, (remote.stats.frames, st)


class _KillAt:
    """Wraps a perception; at sim time ``t_kill`` the perception process is SIGKILLed."""

    def __init__(self, inner, t_kill, kill):
        self.inner, self.t_kill, self.kill = inner, t_kill, kill
        self.killed_at = None
        self.after: list[tuple[float, list]] = []

    def reset(self):
        self.inner.reset()

    def estimates(self, t, world):
        if self.killed_at is None and t >= self.t_kill:
            self.kill()
            self.killed_at = t
        est = self.inner.estimates(t, world)
        if self.killed_at is not None:
            self.after.append((t, est))
        return est


def test_perception_process_killed_mid_episode_hold(sim):
    """``stale_policy: hold``: the last estimate is kept (stale) and still avoided."""
    proc, port = _spawn()
    remote = _remote(port)
    try:
        assert remote.client.wait_connected(60), "vlink perceive did not start"
        wrapped = _KillAt(remote, 1.0, lambda: (proc.kill(), proc.wait(30)))
        _, res = _episode(sim, _cfg(12.0, "hold"), wrapped)
    finally:
        remote.close()
        _stop(proc)
    assert proc.returncode == -9  # it was killed, not crashed
    assert not res.collided and res.outcome == "success", res
    # after the kill the held estimate never gets younger: stale from 0.25 s on
    stamps = [max(e.stamp_s for e in est) for _, est in wrapped.after if est]
    assert stamps and max(stamps) <= wrapped.killed_at
    assert remote.stats.timeouts > 0


def test_perception_dies_stop_policy_holds_the_arm(sim):
    """``stale_policy: stop``: once the estimate of a near obstacle is stale, the arm stops."""
    proc, port = _spawn()
    remote = _remote(port)
    cfg = _cfg(3.0, "stop")
    t_kill = 1.0
    try:
        assert remote.client.wait_connected(60), "vlink perceive did not start"
        wrapped = _KillAt(remote, t_kill, lambda: (proc.kill(), proc.wait(30)))
        scene, res = _episode(sim, cfg, wrapped, record_every=10)
    finally:
        remote.close()
        _stop(proc)
    assert not res.collided and res.outcome == "timeout", res
    traj = np.array(res.trajectory)  # rows: t, x, y, z, shared
    # stale once the last frame's age passes stale_after_s (+ latency and a frame period)
    t_stop = t_kill + cfg.controller.stale_after_s + 0.05 + 1 / 30
    late = traj[traj[:, 0] > t_stop + 0.01]
    assert len(late) > 10
    assert np.ptp(late[:, 1:4], axis=0).max() < 1e-3  # the tool holds still
    near = np.linalg.norm(late[0, 1:4] - scene.obstacles[0].center_world)
    assert near < 2 * cfg.controller.threshold_m  # the stop rule concerns near obstacles
