"""``faults.extra_latency_s`` and the latency through the constructors a study uses.

The perception is built as ``vlink run`` builds it, ``make_perception("detector",
cfg.perception, rng)`` on a validated :class:`TeleopConfig`, and its latency is *measured*:
the estimates are read every millisecond of sim time, and the age of a frame's estimate at
the first read that returns it is the latency that was applied. In process that is
``latency_s + extra_latency_s`` (with ``perception.delay_s`` standing for ``latency_s``
where the detector mapping does not set it); over TCP the controller's end applies it on
the simulation clock, whatever the server's wall-clock speed.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from vlink.controller.kinematics import ArmModel
from vlink.controller.perception import BallState, WorldState
from vlink.runtime.perception import DetectorPerception, RemotePerception
from vlink.runtime.protocol import EstimateMsg, ObstacleMsg
from vlink.runtime.transport import EstimateServer
from vlink.study.config import TeleopConfig
from vlink.study.perception import make_perception

STEP_S = 1e-3  #: sim time between two reads of the estimates
BALL = BallState(np.array([0.55, -0.15, 0.30]), 0.06)


def _measured_latencies(perception, t_end: float) -> list[float]:
    """Read ``perception`` every STEP_S up to ``t_end`` on a still blue ball; for each new
    frame stamp, the sim time of its first read minus the stamp [s]."""
    q = ArmModel().q_home
    perception.reset()
    seen: set[float] = set()
    ages = []
    for k in range(round(t_end / STEP_S) + 1):
        t = k * STEP_S
        for e in perception.estimates(t, WorldState(t, q, (BALL,), ())):
            if e.stamp_s not in seen:
                seen.add(e.stamp_s)
                ages.append(t - e.stamp_s)
    return ages


def _study(detector: dict, **perception) -> TeleopConfig:
    return TeleopConfig.model_validate(
        {"perception": {**perception, "detector": {"detector_kind": "color", **detector}}}
    )


@pytest.mark.parametrize(
    ("section", "detector", "expected_s"),
    [
        ({}, {"faults": {"extra_latency_s": 0.1}}, 0.05 + 0.1),
        ({"delay_s": 0.08}, {"faults": {"extra_latency_s": 0.04}}, 0.08 + 0.04),
        ({}, {"latency_s": 0.0, "faults": {"extra_latency_s": 0.07}}, 0.07),
    ],
    ids=["default+extra", "delay_s+extra", "extra_only"],
)
def test_the_in_process_perception_applies_latency_plus_extra(section, detector, expected_s):
    cfg = _study(detector, **section)
    p = make_perception("detector", cfg.perception, np.random.default_rng(0))
    try:
        assert isinstance(p, DetectorPerception)
        ages = _measured_latencies(p, 0.7)
    finally:
        p.close()
    assert len(ages) >= 10, ages  # frames 1.. (a track is confirmed on its 2nd hit)
    assert all(expected_s - 1e-9 <= a < expected_s + STEP_S + 1e-9 for a in ages), ages


class _EchoServer:
    """A stand-in for ``vlink perceive``: answers each scene at once with one obstacle seen
    in that very frame (so an estimate's age is the controller end's latency alone)."""

    def __init__(self) -> None:
        self.server = EstimateServer(port=0)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            scene = self.server.next_scene(0.02)
            if scene is None:
                continue
            seen = ObstacleMsg((0.55, -0.15, 0.30), 0.06, 0.003, "blue_ball", 0.9, 0, scene.stamp_s)
            self.server.publish(
                EstimateMsg(scene.seq, scene.stamp_s, scene.stamp_s, (seen,), scene.episode)
            )

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.server.close()


def test_the_tcp_perception_applies_latency_plus_extra_latency_on_the_sim_clock():
    """latency_s 0 + extra_latency_s 0.02, below the 1/30 s frame period: each frame's
    estimate is awaited before the next scene is sent, so none is skipped (the server keeps
    the newest scene only) and every frame is measured."""
    echo = _EchoServer()
    try:
        transport = {"port": echo.server.port, "frame_timeout_s": 10, "reconnect_s": 0.02}
        cfg = _study(
            {"mode": "tcp", "transport": transport, "latency_s": 0.0,
             "faults": {"extra_latency_s": 0.02}}
        )  # fmt: skip
        p = make_perception("detector", cfg.perception, np.random.default_rng(0))
        try:
            assert isinstance(p, RemotePerception)
            assert p.client.wait_connected(10)
            ages = _measured_latencies(p, 0.5)
            timeouts = p.stats.timeouts
            link = (p.client.stats, p.client.last_error)
        finally:
            p.close()
    finally:
        echo.close()
    assert timeouts == 0 and len(ages) == 15, (timeouts, link, ages)  # frames 0..14 of 0.5 s
    assert all(0.02 - 1e-9 <= a < 0.02 + STEP_S + 1e-9 for a in ages), ages
