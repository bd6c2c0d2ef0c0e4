"""A 3Dconnexion SpaceMouse as a master device, through ``pyspacemouse`` (hidapi).

``pyspacemouse.open(device_index=..., axis_convention=HID_Z_UP)`` opens the device
(``easyhid`` over hidapi underneath); every :meth:`SpaceMouseMaster.read` calls the
device's non-blocking ``read()``, whose ``x, y, z`` in about [-1, 1] are the deflections
(world axis i takes device axis ``axes[i]`` times ``signs[i]``), rate-controlled
(:mod:`vlink.teleop.devices.rate`). Button 0 starts a trial, button 1 stops it. A value
past ±2 (garbage from the HID layer) or a failed read (the device unplugged) raises; the
loop stops the arm. No SpaceMouse, or no ``pyspacemouse``, is one
:class:`~vlink.controller.protocols.DeviceError` line. The device has no actuators: the
force is shown on the page only.
"""

from __future__ import annotations

import contextlib
import warnings

import numpy as np
from numpy.typing import NDArray

from vlink.controller.protocols import DeviceDisconnected, DeviceError, MasterReading
from vlink.teleop.config import SpaceMouseConfig
from vlink.teleop.devices.rate import checked_deflection, rate_velocity, twist

F64 = NDArray[np.float64]


class SpaceMouseMaster:
    """A SpaceMouse (module docstring)."""

    name = "spacemouse"

    def __init__(self, cfg: SpaceMouseConfig) -> None:
        self.cfg = cfg
        self._dev = None
        self._buttons = (False, False)
        self.force = np.zeros(3)

    def connect(self) -> None:
        try:
            import pyspacemouse
        except ImportError:
            raise DeviceError(
                "spacemouse: pyspacemouse is not installed (pip install vlink[devices])"
            ) from None
        try:
            found = pyspacemouse.get_connected_devices()
        except Exception as e:  # hidapi missing or unreadable: the library's own words
            raise DeviceError(f"spacemouse: the HID layer failed: {e}") from None
        if len(found) <= self.cfg.device_index:
            raise DeviceError(
                f"spacemouse: no SpaceMouse at index {self.cfg.device_index} "
                f"({len(found)} connected{': ' + ', '.join(found) if found else ''})"
            )
        with warnings.catch_warnings(), contextlib.redirect_stdout(None):
            warnings.simplefilter("ignore", DeprecationWarning)
            try:
                self._dev = pyspacemouse.open(
                    device_index=self.cfg.device_index,
                    axis_convention=pyspacemouse.AxisConvention.HID_Z_UP,
                )
            except Exception as e:
                raise DeviceError(f"spacemouse: could not open {found[0]}: {e}") from None

    def close(self) -> None:
        if self._dev is not None:
            with contextlib.suppress(Exception):
                self._dev.close()
        self._dev = None

    @property
    def connected(self) -> bool:
        return self._dev is not None

    def read(self, t: float) -> MasterReading:
        if self._dev is None:
            raise DeviceDisconnected("spacemouse: not connected (unplugged, or never opened)")
        try:
            s = self._dev.read()
        except Exception as e:  # easyhid's HIDException, OSError: the device went away
            self.close()
            raise DeviceDisconnected(f"spacemouse: the device stopped answering ({e})") from None
        raw = checked_deflection("spacemouse", [s.x, s.y, s.z], limit=2.0)
        c = self.cfg
        a = np.array([c.signs[i] * raw[c.axes[i]] for i in range(3)])
        buttons = list(getattr(s, "buttons", []) or [])
        press = tuple(len(buttons) > i and bool(buttons[i]) for i in (0, 1))
        start, stop = press[0] and not self._buttons[0], press[1] and not self._buttons[1]
        self._buttons = press  # type: ignore[assignment]
        return MasterReading(twist(rate_velocity(a, c.rate)), True, start, stop)

    def apply_force(self, force: F64) -> None:
        self.force = np.asarray(force, dtype=np.float64).reshape(3).copy()
