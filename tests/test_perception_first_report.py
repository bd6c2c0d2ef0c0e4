"""A detector perception's first report of an episode: the tracker, reset, confirms a ball
only at its ``confirm_hits``-th frame, so the frames before are no news (the arm holds), not
free space. The real detector on the simulated Kinect, at a camera rate of 2 Hz. And the
estimates' stamps are on the controller's clock whatever clock the camera stamps its frames
on, so their age (staleness, inflation) is judged right."""

from __future__ import annotations

import numpy as np
import pytest

from vlink.controller.kinematics import ArmModel
from vlink.controller.perception import BallState, WorldState
from vlink.runtime.caches import shared_view
from vlink.runtime.config import RuntimePerceptionConfig
from vlink.runtime.detector_perception import DetectorPerception
from vlink.runtime.sources import Frame
from vlink.runtime.sources.kinect_sim import KinectSimSource
from vlink.runtime.ticks import Ticks
from vlink.study.scene import R_TOOL_DOWN

START = np.array([0.50, -0.30, 0.45])
BALL = BallState(np.array([0.50, -0.15, 0.45]), 0.05)


@pytest.fixture(scope="module")
def perception():
    cfg = RuntimePerceptionConfig.model_validate({"rate_hz": 2.0, "latency_s": 0.05})
    p = DetectorPerception(cfg, np.random.default_rng(0))
    yield p
    p.close()


def test_the_frames_before_the_first_confirmed_track_are_no_news(perception) -> None:
    q = ArmModel().solve_ik(START, R_TOOL_DOWN)
    perception.reset()
    hits = perception.cfg.tracking.confirm_hits
    assert hits == 2
    seen = []
    for t in (0.0, 0.05, 0.3, 0.55):  # frames at 0 and 0.5 s, each released 50 ms later
        ests = perception.estimates(t, WorldState(t, q, (BALL,)))
        seen.append((t, len(ests), perception.delivered))
    # frame 0's tracker holds a tentative track: its empty list is not free space
    assert seen[:3] == [(0.0, 0, False), (0.05, 0, False), (0.3, 0, False)], seen
    assert seen[3] == (0.55, 1, True), seen
    est = perception.estimates(0.6, WorldState(0.6, q, (BALL,)))[0]
    assert np.linalg.norm(est.center_world - BALL.center_world) < 0.02


def test_ticks_settle_after_that_many_released_frames() -> None:
    ticks = Ticks(10.0, 0.0, settle=3)
    for k in range(3):
        for stamp in ticks.due(k / 10.0):
            ticks.release(stamp, [])
        ticks.current_at(k / 10.0)
        assert ticks.released == k + 1 and ticks.delivered == (k == 2)
    ticks.reset()
    assert ticks.released == 0 and not ticks.delivered


class DeviceClockSource(KinectSimSource):
    """The simulated Kinect stamping its frames on a camera's own clock (a RealSense's
    global time [s]), as a live camera or its recording does."""

    OFFSET_S = 1.7e9

    def read(self) -> Frame:
        f = super().read()
        return Frame(f.stamp_s + self.OFFSET_S, f.rgb, f.depth_m, f.K, f.T_world_cam)


def test_estimates_of_a_camera_on_its_own_clock_are_stamped_on_the_controllers() -> None:
    cfg = RuntimePerceptionConfig.model_validate({"rate_hz": 10.0, "latency_s": 0.05})
    src = DeviceClockSource(shared_view("auto", True, False), np.random.default_rng(1))
    p = DetectorPerception(cfg, np.random.default_rng(0), source=src)
    try:
        q = ArmModel().solve_ik(START, R_TOOL_DOWN)
        p.reset()
        ages = []
        for k in range(12):
            t = 0.05 * k
            for e in p.estimates(t, WorldState(t, q, (BALL,))):
                ages.append(t - e.stamp_s)
        assert ages, "no estimate in 0.55 s"
        # the age the controller judges staleness by: within latency + one frame period
        assert 0.0 <= min(ages) and max(ages) <= 0.05 + 0.1 + 1e-9, (min(ages), max(ages))
    finally:
        p.close()
