"""The camera's clock on the simulation time line, and the release queue of its estimates.

Frame ``k`` is taken at ``t_k = k / rate_hz`` and its estimates are released at
``t_k + latency_s``; a caller that skips time (a control step longer than a frame) gets
only the newest frame of the skipped ones. An entry of the queue is the estimates or the
Future of the worker thread that makes them (collected, in order, when due).

``delivered`` turns True with the ``settle``-th frame released since the reset: a tracker
that confirms a track after ``confirm_hits`` hits can report nothing before its
``confirm_hits``-th frame, so an earlier empty list is no news, not free space.
"""

from __future__ import annotations

from concurrent.futures import Future

from vlink.controller.perception import ObstacleEstimate


class Ticks:
    """Frame stamps due by a time, and the estimates current at a time (module docstring)."""

    def __init__(self, rate_hz: float, latency_s: float, settle: int = 1) -> None:
        self.rate_hz, self.latency_s, self.settle = rate_hz, latency_s, settle
        self.reset()

    def reset(self) -> None:
        self.k = 0
        #: (release time, estimates or the Future of the worker that makes them)
        self.pending: list[tuple[float, list[ObstacleEstimate] | Future]] = []
        self.current: list[ObstacleEstimate] = []
        #: frames released since the reset
        self.released = 0
        #: whether ``settle`` frames' estimates have been released (before: no news)
        self.delivered = False

    def due(self, t: float) -> list[float]:
        """Stamps of the frames taken up to ``t`` (only the newest if the caller skipped)."""
        out = []
        while self.k / self.rate_hz <= t + 1e-12:
            stamp = self.k / self.rate_hz
            self.k += 1
            if stamp >= t - 1.0 / self.rate_hz:
                out.append(stamp)
        return out

    def release(self, stamp: float, est: list[ObstacleEstimate] | Future) -> None:
        self.pending.append((stamp + self.latency_s, est))

    def current_at(self, t: float) -> list[ObstacleEstimate]:
        while self.pending and self.pending[0][0] <= t + 1e-12:
            est = self.pending.pop(0)[1]
            self.deliver(est.result() if isinstance(est, Future) else est)
        return self.current

    def deliver(self, est: list[ObstacleEstimate]) -> None:
        """One frame's estimates released: they are current (module docstring: ``settle``)."""
        self.current = est
        self.released += 1
        self.delivered = self.delivered or self.released >= self.settle

    def wait_all(self) -> None:
        """Block until every frame handed to a worker is processed (results kept queued)."""
        for _, est in self.pending:
            if isinstance(est, Future):
                est.result()
