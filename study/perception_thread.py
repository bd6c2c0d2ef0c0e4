"""A perception in its own thread, so a wall-clock loop never waits for a camera frame.

:class:`BackgroundPerception` wraps any
:class:`vlink.controller.perception.ObstaclePerception`. Its worker thread calls the inner
perception with the newest (t, world) the loop handed over, as often as the inner one
can answer; :meth:`BackgroundPerception.estimates` returns at once with the newest list.
The estimates keep the stamps the inner perception gave them, so the controller judges
their age (``stale_after_s``) as it does in process.

Faults reach the loop as :class:`vlink.controller.protocols.DeviceError`, which stops the
arm (:func:`vlink.study.loop.teleop_loop`): the inner perception raised (the message names
its error), or it has not answered for ``stall_s`` [s] (a camera that stopped sending).
The thread is a daemon and :meth:`close` joins it.

``delivered`` is the inner perception's, taken with the list it came with: it turns True
only once :meth:`estimates` returns that first report (never while the worker still holds
it). A worker that :meth:`close` could not join in time keeps its own stop flag and hands
nothing more over (an old episode's estimates never reach a new one).
"""

from __future__ import annotations

import threading
import time

from vlink.controller.perception import ObstacleEstimate, ObstaclePerception, WorldState
from vlink.controller.protocols import DeviceError


class BackgroundPerception:
    """``inner`` run in a worker thread (see the module docstring).

    Args:
        inner: the perception to run (its ``estimates`` may take tens of ms).
        stall_s: the longest the inner perception may take for one answer [s].
        idle_s: the worker's pause when there is no new world to look at [s].
    """

    def __init__(
        self, inner: ObstaclePerception, stall_s: float = 0.5, idle_s: float = 0.001
    ) -> None:
        self.inner, self.stall_s, self.idle_s = inner, stall_s, idle_s
        self._lock = threading.Lock()
        self._world: WorldState | None = None
        self._current: list[ObstacleEstimate] = []
        self._delivered = False
        self._error: BaseException | None = None
        self._busy_since: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def delivered(self) -> bool:
        """Whether the inner perception's first report is the list :meth:`estimates` gives."""
        with self._lock:
            return self._delivered

    def reset(self) -> None:
        """Stop the worker, reset the inner perception, and start a fresh worker."""
        self.close()
        self.inner.reset()
        with self._lock:
            self._world, self._current, self._error, self._busy_since = None, [], None, None
            self._delivered = False
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._work, args=(self._stop,), name="vlink-perception", daemon=True
        )
        self._thread.start()

    def estimates(self, t: float, world: WorldState) -> list[ObstacleEstimate]:
        """The newest estimates; hands ``world`` to the worker. Raises DeviceError when
        the inner perception failed or has been busy for more than ``stall_s``."""
        if self._thread is None:
            self.reset()
        with self._lock:
            self._world = world
            err, busy, current = self._error, self._busy_since, self._current
        if err is not None:
            raise DeviceError(f"perception failed: {type(err).__name__}: {err}")
        if busy is not None and time.perf_counter() - busy > self.stall_s:
            raise DeviceError(f"perception stalled: no answer for more than {self.stall_s:g} s")
        return current

    def close(self) -> None:
        """Stop and join the worker (the inner perception is not closed)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def _work(self, stop: threading.Event) -> None:
        seen: WorldState | None = None
        while not stop.is_set():
            with self._lock:
                world = self._world
            if world is None or world is seen:
                time.sleep(self.idle_s)
                continue
            seen = world
            with self._lock:
                self._busy_since = time.perf_counter()
            try:
                out = list(self.inner.estimates(world.t, world))
            except BaseException as e:
                with self._lock:
                    if not stop.is_set():
                        self._error, self._busy_since = e, None
                return
            delivered = bool(getattr(self.inner, "delivered", True))
            with self._lock:
                if stop.is_set():
                    return
                self._current, self._delivered, self._busy_since = out, delivered, None
