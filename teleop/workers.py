"""The session's end of a rendering worker (:mod:`vlink.teleop.vision`): a process and the
thread that paces it.

:class:`WorkerLink` starts ``vision.worker_main`` in a ``spawn`` process, waits for its
greeting (a worker that fails to build says why, one line), then, on its own thread,
every ``1 / rate_hz`` seconds asks ``make_request()`` for a request (None: skip this
tick), sends it, waits for the reply and hands it to ``on_reply``. A worker that dies
(killed, crashed) or does not answer within ``timeout_s`` is reported once through
``on_dead(why)`` and the thread ends. ``priority``: the thread's SCHED_FIFO priority
(:mod:`vlink.teleop.realtime`; 0 an ordinary thread).
"""

from __future__ import annotations

import multiprocessing
import threading
import time
from collections.abc import Callable
from typing import Any

from vlink.controller.protocols import DeviceError


class WorkerLink:
    """One worker process and its pacing thread (module docstring)."""

    def __init__(
        self,
        role: str,
        cfg_json: str,
        rate_hz: float,
        make_request: Callable[[], dict | None],
        on_reply: Callable[[dict], None],
        on_dead: Callable[[str], None],
        timeout_s: float = 5.0,
        start_timeout_s: float = 120.0,
        priority: int = 0,
    ) -> None:
        from vlink.teleop.vision import worker_main

        self.role, self.rate_hz, self.timeout_s, self.priority = role, rate_hz, timeout_s, priority
        self.make_request, self.on_reply, self.on_dead = make_request, on_reply, on_dead
        ctx = multiprocessing.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(
            target=worker_main, args=(child, role, cfg_json), name=f"vlink-{role}", daemon=True
        )
        self.proc.start()
        child.close()
        if not self.conn.poll(start_timeout_s):
            self.proc.kill()
            raise DeviceError(f"the {role} worker did not start within {start_timeout_s:g} s")
        try:
            hello = self.conn.recv()
        except (EOFError, OSError):
            raise DeviceError(
                f"the {role} worker ended while starting (exit code {self.proc.exitcode})"
            ) from None
        if "error" in hello:
            raise DeviceError(f"the {role} worker failed to start: {hello['error']}")
        self.pid = int(hello["ready"])
        #: seconds per request-reply round trip, the latest first (the benchmark reads it)
        self.round_trips: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"vlink-{role}-link", daemon=True)
        self._thread.start()

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def _run(self) -> None:
        from vlink.teleop.realtime import paced, set_fifo

        set_fifo(self.priority, f"the {self.role} link")  # (vlink.teleop.realtime)
        for _ in paced(self._stop, self.rate_hz):
            req = self.make_request()
            if req is None:
                continue
            t0 = time.monotonic()
            gone = False
            try:
                self.conn.send(req)
                ok = self.conn.poll(self.timeout_s)
                reply: Any = self.conn.recv() if ok else None
            except (EOFError, OSError, BrokenPipeError):  # the pipe's far end closed
                reply, gone = None, True
            if reply is None:
                if self._stop.is_set():
                    return
                if gone:
                    self.proc.join(timeout=2)  # reap it: its exit code says how it ended
                    why = f"the {self.role} process ended (exit code {self.proc.exitcode})"
                else:
                    why = f"the {self.role} process did not answer within {self.timeout_s:g} s"
                self.on_dead(why)
                return
            self.round_trips.append(time.monotonic() - t0)
            del self.round_trips[:-2000]
            self.on_reply(reply)

    def close(self) -> None:
        """Stop the thread and the process (politely, then by force)."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=self.timeout_s + 1)
        try:
            self.conn.send(None)
        except (OSError, BrokenPipeError):
            pass
        self.proc.join(timeout=3)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(timeout=3)
        self.conn.close()
