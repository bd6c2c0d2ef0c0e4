"""A live session in rerun (``vlink teleop --viewer rerun[:FILE.rrd]``).

:class:`LiveView` owns a :class:`~vlink.runtime.viewer.RerunView` and a thread of its own
(with ``loop.realtime_priority``, under ``SCHED_FIFO`` one below the loop, as the workers'
links: :mod:`vlink.teleop.realtime`): every ``1 / rate_hz``
seconds it asks ``sample()`` for the tick the loop booked last and, when that tick is new,
logs it (:meth:`~vlink.runtime.viewer.RerunView.teleop_tick`; the arm's joint origins and
tool point by Pinocchio's forward kinematics of the tick's joints, on a ``pinocchio.Data``
of its own, so the loop's model data is never touched). The 500 Hz loop only stamps its
tick (``wall_s``): the view costs it nothing else, and a view that falls behind logs fewer
ticks, never more. Kinect screens (:meth:`kinect`, called on the worker link's thread) are
queued there and logged on the view's thread, at the worker's rate.

A view is optional: any failure of it (the viewer does not spawn, the file cannot be
written, a log call raises) is said once, in one line on stderr, and the session goes on
without it; the arm is never stopped for it.
"""

from __future__ import annotations

import collections
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from vlink.runtime.viewer import RerunView, ViewerSpec

#: Kinect screens waiting for the view's thread at most (older ones are dropped)
MAX_PENDING_SCREENS = 8


class LiveView:
    """The rerun view of one session (module docstring).

    Args:
        spec: where the view goes.
        sample: the latest tick as a dict (``wall_s``: ``time.perf_counter()`` when it was
            booked; ``q`` (n,) [rad], ``p`` (3,) [m], ``res`` the controller's
            :class:`~vlink.controller.shared.StepResult`, ``balls`` (name, centre, radius),
            ``ests`` the estimates), or None while there is none.
        rate_hz: ticks logged per second at most.
        arm: the arm's :class:`~vlink.controller.kinematics.ArmModel` (None: no
            ``teleop/arm``).
        box_scale: (sx, sy) from the Kinect frame's pixels to its screen's.
        t0: ``time.perf_counter()`` at the session's start (``session_time`` 0).
        priority: the thread's SCHED_FIFO priority (0: an ordinary thread).
    """

    def __init__(
        self,
        spec: ViewerSpec,
        sample: Callable[[], dict | None],
        rate_hz: float,
        arm: Any = None,
        box_scale: tuple[float, float] = (1.0, 1.0),
        t0: float | None = None,
        priority: int = 0,
        app_id: str = "vlink teleop",
    ) -> None:
        self.sample, self.rate_hz, self.box_scale = sample, float(rate_hz), box_scale
        self.t0 = time.perf_counter() if t0 is None else t0
        self.priority = priority
        self.failed = False
        #: ticks and Kinect screens logged
        self.ticks = self.screens = 0
        self._screens: collections.deque = collections.deque(maxlen=MAX_PENDING_SCREENS)
        self._stop = threading.Event()
        self._wall: float | None = None
        self._arm = arm
        self._data = arm.model.createData() if arm is not None else None
        self._thread: threading.Thread | None = None
        try:
            self.view: RerunView | None = RerunView(spec, app_id)
        except Exception as e:
            self.view = None
            self._fail(e)
            return
        self._thread = threading.Thread(target=self._run, name="vlink-teleop-view", daemon=True)
        self._thread.start()

    def _fail(self, e: BaseException) -> None:
        """Say once why the view is gone and drop it."""
        self.failed = True
        print(f"vlink teleop: the rerun view failed ({type(e).__name__}: {e}); the session "
              "goes on without it", file=sys.stderr, flush=True)  # fmt: skip
        view, self.view = self.view, None
        if view is not None:
            try:
                view.close()
            except Exception:  # already reported: the view is gone either way
                pass

    def kinect(self, reply: dict) -> None:
        """Queue a kinect worker's reply that carries the Kinect screen (any thread)."""
        if self.failed or 0 not in reply.get("jpegs", {}):
            return
        self._screens.append((time.perf_counter() - self.t0, reply["jpegs"][0], reply["boxes"]))

    def _run(self) -> None:
        from vlink.teleop.realtime import paced, set_fifo

        set_fifo(self.priority, "the rerun view")
        for _ in paced(self._stop, self.rate_hz):
            try:
                self.log_once()
            except Exception as e:
                self._fail(e)
                return

    def arm_points(self, q: np.ndarray) -> np.ndarray:
        """The joint origins (base first) and the tool point at ``q``, (njoints + 1, 3) [m]."""
        import pinocchio as pin

        model, data = self._arm.model, self._data
        pin.forwardKinematics(model, data, np.asarray(q, np.float64))
        tool = pin.updateFramePlacement(model, data, self._arm.tool_frame).translation
        return np.array([*(M.translation for M in data.oMi), tool])

    def log_once(self) -> None:
        """Log the Kinect screens queued and the latest tick if it is new (the thread's
        step)."""
        view = self.view
        if view is None:
            return
        while self._screens:
            at, data, boxes = self._screens.popleft()
            view.kinect_screen(at, data, boxes, self.box_scale)
            self.screens += 1
        s = self.sample()
        if s is None or s["wall_s"] == self._wall:
            return
        self._wall = s["wall_s"]
        res = s["res"]
        active = res.mode == "shared"
        arm = self.arm_points(s["q"]) if self._arm is not None else None
        view.teleop_tick(
            s["wall_s"] - self.t0, s["p"], active, float(np.linalg.norm(res.force)),
            res.tips, s["balls"], s["ests"], arm,
        )  # fmt: skip
        self.ticks += 1

    def close(self) -> None:
        """Stop the thread, log what is queued and the last tick, end the recording."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        if self.view is None:
            return
        try:
            if self._thread is None or not self._thread.is_alive():
                self.log_once()
            self.view.close()
        except Exception as e:
            self._fail(e)
        self.view = None
