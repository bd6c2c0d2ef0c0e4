"""The browser's keyboard and gamepad as master devices, fed by the session's websocket.

The page (``vlink/teleop/static/app.js``) sends, from the controlling tab only:

- ``{"type": "keys", "down": [code, ...], "seq": n}`` on every key press and release and
  every 100 ms while the tab is open (``code`` is ``KeyboardEvent.code``, the physical
  key: Shift does not turn ``f`` into ``F``, so a key released under Shift is released);
- ``{"type": "gamepad", "axes": [...], "buttons": [...], "seq": n}`` at 60 Hz while a pad
  is connected (the Gamepad API's standard mapping; ``buttons`` are pressed values 0..1).

:class:`BrowserInput` holds the latest of each, with the wall time it arrived; the server
writes it from its thread, the loop reads it from its own. A controlling tab that closes,
or goes quiet for the device's ``timeout_s``, is a
:class:`~vlink.controller.protocols.DeviceDisconnected`: the loop stops the arm.

Keyboard map (world frame, the robot's base): ArrowUp/W +x, ArrowDown/S −x, ArrowLeft/A
+y, ArrowRight/D −y, R/PageUp +z, F/PageDown −z; Shift slows to ``FINE``; Enter starts a
trial, Escape stops it. Gamepad: left stick up +x, left +y; right stick up +z; Start (9)
starts, Back (8) stops. The force of eq. (6) is kept for the page (a cue; the pad's
rumble).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from vlink.controller.protocols import DeviceDisconnected, DeviceError, MasterReading
from vlink.teleop.config import GamepadConfig, KeyboardConfig
from vlink.teleop.devices.rate import checked_deflection, rate_velocity, twist

F64 = NDArray[np.float64]

#: key -> (axis, sign) of the keyboard map (module docstring)
KEY_AXES: dict[str, tuple[int, float]] = {
    "ArrowUp": (0, 1.0), "KeyW": (0, 1.0), "ArrowDown": (0, -1.0), "KeyS": (0, -1.0),
    "ArrowLeft": (1, 1.0), "KeyA": (1, 1.0), "ArrowRight": (1, -1.0), "KeyD": (1, -1.0),
    "KeyR": (2, 1.0), "PageUp": (2, 1.0), "KeyF": (2, -1.0), "PageDown": (2, -1.0),
}  # fmt: skip
SHIFT = frozenset({"ShiftLeft", "ShiftRight"})
START_KEYS = frozenset({"Enter", "NumpadEnter"})
STOP_KEYS = frozenset({"Escape"})
#: the deflection while Shift is held
FINE = 0.3
#: gamepad buttons (standard mapping)
START_BUTTON, STOP_BUTTON = 9, 8


@dataclass
class BrowserInput:
    """The latest input of the controlling tab (module docstring); thread-safe."""

    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)
    #: whether a tab holds control
    attached: bool = False
    keys: frozenset[str] = frozenset()
    keys_at: float = 0.0
    axes: tuple[float, ...] = ()
    buttons: tuple[float, ...] = ()
    pad_at: float = 0.0
    pad_connected: bool = False
    #: the page's sequence number of the latest input message (for the latency figure)
    seq: int = 0
    #: the force (3,) [N] the loop rendered last (shown on the page, rumbled on a pad)
    force: F64 = field(default_factory=lambda: np.zeros(3))

    def attach(self) -> None:
        with self.lock:
            self.attached, self.keys, self.axes, self.buttons = True, frozenset(), (), ()
            self.keys_at = self.pad_at = time.monotonic()

    def detach(self) -> None:
        with self.lock:
            self.attached, self.keys, self.axes, self.buttons = False, frozenset(), (), ()
            self.pad_connected = False

    def on_keys(self, down: list[str], seq: int) -> None:
        with self.lock:
            self.keys, self.keys_at = frozenset(str(k) for k in down), time.monotonic()
            self.seq = max(self.seq, int(seq))

    def on_gamepad(
        self, axes: list[float], buttons: list[float], seq: int, connected: bool = True
    ) -> None:
        """Store a pad sample as sent (NaN and huge values are the device's read to refuse)."""
        with self.lock:
            self.axes = tuple(float(a) for a in axes)
            self.buttons = tuple(float(b) for b in buttons)
            self.pad_at, self.pad_connected = time.monotonic(), bool(connected)
            self.seq = max(self.seq, int(seq))

    def snapshot(self) -> BrowserInput:
        with self.lock:
            return BrowserInput(
                attached=self.attached, keys=self.keys, keys_at=self.keys_at,
                axes=self.axes, buttons=self.buttons, pad_at=self.pad_at,
                pad_connected=self.pad_connected, seq=self.seq,
            )  # fmt: skip


class _BrowserMaster:
    """What the keyboard and the gamepad share: attach, heartbeat, the force cue."""

    name = "browser"

    def __init__(self, inbox: BrowserInput, timeout_s: float) -> None:
        self.inbox, self.timeout_s = inbox, timeout_s
        self._open = False

    def connect(self) -> None:
        self._open = True

    def close(self) -> None:
        self.apply_force(np.zeros(3))
        self._open = False

    @property
    def connected(self) -> bool:
        return self._open and self.inbox.attached

    def apply_force(self, force: F64) -> None:
        with self.inbox.lock:
            self.inbox.force = np.asarray(force, dtype=np.float64).reshape(3).copy()

    def _live(self, pad: bool) -> BrowserInput:
        s = self.inbox.snapshot()
        if not self._open:
            raise DeviceError(f"{self.name}: read before connect()")
        if not s.attached:
            raise DeviceDisconnected(f"{self.name}: the controlling browser tab closed")
        quiet = time.monotonic() - (s.pad_at if pad else s.keys_at)
        if quiet > self.timeout_s:
            raise DeviceDisconnected(
                f"{self.name}: no input from the controlling tab for {quiet:.2f} s "
                f"(timeout_s {self.timeout_s:g})"
            )
        return s


class KeyboardMaster(_BrowserMaster):
    """The browser's keys (module docstring) under rate control."""

    name = "keyboard"

    def __init__(self, cfg: KeyboardConfig, inbox: BrowserInput) -> None:
        super().__init__(inbox, cfg.timeout_s)
        self.cfg = cfg
        self._held: frozenset[str] = frozenset()

    def read(self, t: float) -> MasterReading:
        s = self._live(pad=False)
        a = np.zeros(3)
        for k in s.keys:
            if k in KEY_AXES:
                axis, sign = KEY_AXES[k]
                a[axis] += sign
        a = np.clip(a, -1.0, 1.0) * (FINE if s.keys & SHIFT else 1.0)
        new = s.keys - self._held
        self._held = s.keys
        v = rate_velocity(a, self.cfg.rate)
        return MasterReading(twist(v), True, bool(new & START_KEYS), bool(new & STOP_KEYS))


class GamepadMaster(_BrowserMaster):
    """The browser's Gamepad API (module docstring) under rate control, rumble as the cue."""

    name = "gamepad"

    def __init__(self, cfg: GamepadConfig, inbox: BrowserInput) -> None:
        super().__init__(inbox, cfg.timeout_s)
        self.cfg = cfg
        self._pressed: tuple[bool, bool] = (False, False)

    def read(self, t: float) -> MasterReading:
        s = self._live(pad=True)
        if not s.pad_connected:
            raise DeviceDisconnected("gamepad: the pad was disconnected from the browser")
        if len(s.axes) < 4:
            raise DeviceError(f"gamepad: {len(s.axes)} axes; the standard mapping has 4")
        ax = checked_deflection("gamepad", s.axes[:4])
        btn = checked_deflection("gamepad buttons", s.buttons or [0.0]) if s.buttons else []
        # standard mapping: axis 1 / 3 are the sticks' vertical, down positive
        a = np.array([-ax[1], -ax[0], -ax[3]])
        v = rate_velocity(a, self.cfg.rate)
        press = tuple(len(btn) > i and btn[i] > 0.5 for i in (START_BUTTON, STOP_BUTTON))
        start, stop = press[0] and not self._pressed[0], press[1] and not self._pressed[1]
        self._pressed = press  # type: ignore[assignment]
        return MasterReading(twist(v), True, start, stop)

    def rumble(self) -> float:
        """The rumble strength in [0, 1] of the last force rendered."""
        with self.inbox.lock:
            f = float(np.linalg.norm(self.inbox.force))
        return min(f / self.cfg.rumble_full_n, 1.0)
