"""Real-time scheduling for the session's threads (Linux ``SCHED_FIFO``), opt-in.

On a loaded machine an ordinary thread shares the cores with every runnable process, and
a 500 Hz loop misses its ticks. ``loop.realtime_priority`` puts the loop's thread under
``SCHED_FIFO`` at that priority, ahead of every ordinary process, and the threads of the
session's process that may hold Python's lock when the loop wants it (the web server, the
workers' links, the rerun view) one below it, so that none of them is preempted by an
ordinary process while holding it. The render workers stay ordinary (``nice +5``). It needs root,
``CAP_SYS_NICE`` or an ``rtprio`` limit; refused, it is one warning and ordinary threads.
"""

from __future__ import annotations

import os
import threading
import time
import warnings
from collections.abc import Iterator


def set_fifo(priority: int, who: str) -> bool:
    """Put the calling thread under ``SCHED_FIFO`` at ``priority`` (1-99); 0 does nothing.
    Whether it took; a refusal warns once per call, naming ``who``."""
    if priority <= 0:
        return False
    try:  # pid 0: the calling thread (Linux schedules threads)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as e:
        warnings.warn(
            f"loop.realtime_priority: the OS refused SCHED_FIFO for {who} ({e}); it runs as "
            "an ordinary thread",
            RuntimeWarning,
            stacklevel=2,
        )
        return False
    return True


def paced(stop: threading.Event, rate_hz: float) -> Iterator[None]:
    """Yield once a period of ``rate_hz`` [Hz] until ``stop`` is set (waiting on it, so a
    stop ends the wait at once); a late tick makes the next one a period from now, not a
    burst of the missed ones."""
    period = 1.0 / rate_hz
    next_t = time.monotonic()
    while not stop.is_set():
        now = time.monotonic()
        if now < next_t:
            stop.wait(next_t - now)
            continue
        next_t = max(next_t + period, now)
        yield
