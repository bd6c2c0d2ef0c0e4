"""Attacks on the wall-clock loop's perception thread: the first report and a reset while the
inner perception is busy (:class:`vlink.study.perception_thread.BackgroundPerception`)."""

from __future__ import annotations

import threading
import time

import numpy as np

from vlink.controller.perception import ObstacleEstimate, WorldState
from vlink.study.perception_thread import BackgroundPerception

BALL = ObstacleEstimate(np.array([0.6, -0.1, 0.45]), 0.05, 0.0)


class GatedPerception:
    """A detector-like perception at the vendor boundary: ``delivered`` turns True inside
    ``estimates`` (as the camera's release queue does) and the call returns only when the
    test opens ``gate``."""

    def __init__(self, answer: list[ObstacleEstimate]) -> None:
        self.answer = answer
        self.gate = threading.Event()
        self.entered = threading.Event()
        self.delivered = False
        self.calls = 0

    def reset(self) -> None:
        self.delivered = False

    def estimates(self, t: float, world: WorldState) -> list[ObstacleEstimate]:
        self.calls += 1
        answer = list(self.answer)  # what this frame shows
        self.delivered = True
        self.entered.set()
        self.gate.wait(10.0)
        return answer


def _world(t: float) -> WorldState:
    return WorldState(t, np.zeros(7), ())


def _wait(flag: threading.Event) -> None:
    assert flag.wait(5.0), "the worker never called the inner perception"


def test_delivered_comes_with_the_list_it_was_released_with() -> None:
    inner = GatedPerception([BALL])
    perc = BackgroundPerception(inner, stall_s=30.0)
    try:
        assert perc.estimates(0.0, _world(0.0)) == []
        _wait(inner.entered)  # the inner has released its report; the worker still holds it
        for k in range(20):
            ests = perc.estimates(0.002 * k, _world(0.002 * k))
            # an empty list once reported is free space: it must not be the one reported
            assert not (perc.delivered and ests == []), "delivered with no estimate"
            time.sleep(0.002)
        inner.gate.set()
        deadline = time.monotonic() + 5.0
        while not perc.delivered and time.monotonic() < deadline:
            time.sleep(0.002)
        assert perc.delivered and len(perc.estimates(1.0, _world(1.0))) == 1
    finally:
        inner.gate.set()
        perc.close()


def test_a_worker_left_busy_by_a_reset_hands_nothing_to_the_next_episode() -> None:
    inner = GatedPerception([BALL])
    perc = BackgroundPerception(inner, stall_s=30.0)
    try:
        perc.estimates(0.0, _world(0.0))
        _wait(inner.entered)
        perc.reset()  # the busy worker is not joined in time and is left behind
        inner.answer = []
        inner.delivered = False
        inner.gate.set()  # the old episode's call returns [BALL] now
        time.sleep(0.2)
        assert perc.estimates(0.0, _world(0.0)) == []
        assert not perc.delivered or inner.calls > 1
        deadline = time.monotonic() + 5.0
        while not perc.delivered and time.monotonic() < deadline:
            perc.estimates(0.01, _world(0.01))
            time.sleep(0.005)
        assert perc.delivered and perc.estimates(0.02, _world(0.02)) == []
    finally:
        inner.gate.set()
        perc.close()
