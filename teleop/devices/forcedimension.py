"""A Force Dimension haptic master (Omega.3/6/7) through ``forcedimension-core``.

The SDK (``libdrd``/``libdhd``, from the vendor) is reached through
``forcedimension_core.dhd``: ``openID`` at connect, ``getPosition`` [m] and
``getButton(0)`` at each read, ``setForce`` [N] for eq. (6), ``close`` at the end (force
off first). Where the SDK is not installed, importing the package fails; that is one
:class:`~vlink.controller.protocols.DeviceError` line.

Rate mode (the paper's use, position to velocity): with ``x`` the handle's offset from
its centre [m], ``v = gain (|x| − deadband_m) x/|x|`` [m/s] outside the deadband; the
rendered force is eq. (6)'s damper force plus a centring spring ``−k_center x``,
saturated to ``f_max_n`` as a whole. Position mode: while button 0 is held (the clutch)
the tool's velocity is ``position_scale`` times the handle's displacement since the last
read, divided by the period; released, the handle moves freely and the tool holds.

A failed call (a return below 0, the SDK's "error") or a position that is not finite or
beyond 0.5 m is a fault: the loop stops the arm.
"""

from __future__ import annotations

import contextlib
import importlib
import io

import numpy as np
from numpy.typing import NDArray

from vlink.controller.protocols import DeviceDisconnected, DeviceError, MasterReading
from vlink.teleop.config import ForceDimensionConfig
from vlink.teleop.devices.rate import twist

F64 = NDArray[np.float64]

#: positions beyond this [m] from the centre are garbage: no Omega's workspace is so wide
MAX_OFFSET_M = 0.5


def load_dhd():
    """``forcedimension_core.dhd``, or a DeviceError naming what is missing."""
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            return importlib.import_module("forcedimension_core.dhd")
    except ModuleNotFoundError:
        raise DeviceError(
            "forcedimension: forcedimension-core is not installed (pip install vlink[devices])"
        ) from None
    except ImportError:
        raise DeviceError(
            "forcedimension: the Force Dimension SDK (libdrd) was not found: install it and "
            "set FDSDK to its folder"
        ) from None


def shaped_force(force: F64, x: F64, cfg: ForceDimensionConfig, rate: bool) -> F64:
    """The force (3,) [N] to render: eq. (6)'s ``force`` plus, in rate mode, the centring
    spring ``−k_center x``; saturated to ``f_max_n`` keeping its direction."""
    f = np.asarray(force, dtype=np.float64).reshape(3)
    if rate:
        f = f - cfg.k_center * np.asarray(x, dtype=np.float64)
    n = float(np.linalg.norm(f))
    return f * (cfg.f_max_n / n) if n > cfg.f_max_n else f


class ForceDimensionMaster:
    """A Force Dimension device (module docstring)."""

    name = "forcedimension"

    def __init__(self, cfg: ForceDimensionConfig, period_s: float = 0.002) -> None:
        self.cfg, self.period_s = cfg, period_s
        self._dhd = None
        self._id = -1
        self._x = np.zeros(3)
        self._last: F64 | None = None

    def connect(self) -> None:
        dhd = load_dhd()
        n = dhd.getDeviceCount()
        if n <= self.cfg.device_index:
            raise DeviceError(
                f"forcedimension: no device at index {self.cfg.device_index} ({max(n, 0)} "
                "connected)"
            )
        ident = dhd.openID(self.cfg.device_index)
        if ident < 0:
            raise DeviceError(f"forcedimension: could not open the device: {dhd.errorGetLastStr()}")
        self._dhd, self._id = dhd, ident
        dhd.enableForce(True, ID=ident)

    def close(self) -> None:
        if self._dhd is not None:
            with contextlib.suppress(Exception):
                self._dhd.setForce([0.0, 0.0, 0.0], ID=self._id)
                self._dhd.close(ID=self._id)
        self._dhd, self._id = None, -1

    @property
    def connected(self) -> bool:
        return self._dhd is not None

    def _position(self) -> F64:
        out = [0.0, 0.0, 0.0]
        if self._dhd.getPosition(out, ID=self._id) < 0:
            why = self._dhd.errorGetLastStr()
            self.close()
            raise DeviceDisconnected(f"forcedimension: the device stopped answering ({why})")
        x = np.asarray(out, dtype=np.float64)
        if not np.all(np.isfinite(x)) or float(np.linalg.norm(x)) > MAX_OFFSET_M:
            raise DeviceError(
                f"forcedimension: the handle reads {x.tolist()} m, not a position within "
                f"{MAX_OFFSET_M:g} m: the arm was stopped (a device sending garbage)"
            )
        return x

    def read(self, t: float) -> MasterReading:
        if self._dhd is None:
            raise DeviceDisconnected("forcedimension: not connected (unplugged, or never opened)")
        x = self._x = self._position()
        button = self._dhd.getButton(0, ID=self._id) == 1
        c = self.cfg
        if c.mode == "rate":
            n = float(np.linalg.norm(x))
            v = (c.gain * (n - c.deadband_m) / n) * x if n > c.deadband_m else np.zeros(3)
            return MasterReading(twist(v), True)
        last, self._last = self._last, (x if button else None)
        if not button or last is None:
            return MasterReading(np.zeros(6), clutch=button)
        return MasterReading(twist(c.position_scale * (x - last) / self.period_s), True)

    def apply_force(self, force: F64) -> None:
        if self._dhd is None:
            return
        f = shaped_force(force, self._x, self.cfg, self.cfg.mode == "rate")
        if self._dhd.setForce([float(v) for v in f], ID=self._id) < 0:
            why = self._dhd.errorGetLastStr()
            self.close()
            raise DeviceDisconnected(f"forcedimension: setting the force failed ({why})")
