"""``import pybullet`` without its C-level banner (it would land in job output and errors).

Every vlink module imports pybullet as ``from vlink.data._bullet import p``; the EGL plugin's
chatter (GL strings on load, a line on disconnect) is silenced with :func:`quiet_c_output`.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def quiet_c_output() -> Iterator[None]:
    """Send C-level stdout and stderr to /dev/null for the block (C buffers flushed first)."""
    fds = []
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
            fds.append(stream.fileno())
        except (AttributeError, OSError, ValueError):
            pass
    saved = [os.dup(fd) for fd in fds]
    try:
        with open(os.devnull, "wb") as null:
            for fd in fds:
                os.dup2(null.fileno(), fd)
        yield
    finally:
        with contextlib.suppress(Exception):
            ctypes.CDLL(None).fflush(None)
        for fd, s in zip(fds, saved, strict=True):
            os.dup2(s, fd)
            os.close(s)


with quiet_c_output():
    import pybullet as p

__all__ = ["p", "quiet_c_output"]
