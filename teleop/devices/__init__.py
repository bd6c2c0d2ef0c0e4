"""Master devices of a live session, registered in one place (:data:`DEVICES`).

Each is a :class:`~vlink.controller.protocols.MasterDevice`: ``keyboard`` and ``gamepad``
through the browser (:mod:`.browser`), ``spacemouse`` through pyspacemouse
(:mod:`.spacemouse`), ``forcedimension`` through forcedimension-core
(:mod:`.forcedimension`). A config picks one by its ``type:``
(:data:`vlink.teleop.config.DeviceConfig`, the same classes as the registry's entries);
:func:`make_master_device` builds it. A new device is one file and one ``register`` line.
"""

from __future__ import annotations

from vlink.controller.protocols import MasterDevice
from vlink.registry import Registry
from vlink.teleop.config import (
    DeviceConfig,
    ForceDimensionConfig,
    GamepadConfig,
    KeyboardConfig,
    SpaceMouseConfig,
)
from vlink.teleop.devices.browser import BrowserInput, GamepadMaster, KeyboardMaster
from vlink.teleop.devices.forcedimension import ForceDimensionMaster
from vlink.teleop.devices.spacemouse import SpaceMouseMaster


def _keyboard(cfg: KeyboardConfig, inbox: BrowserInput, period_s: float) -> MasterDevice:
    return KeyboardMaster(cfg, inbox)


def _gamepad(cfg: GamepadConfig, inbox: BrowserInput, period_s: float) -> MasterDevice:
    return GamepadMaster(cfg, inbox)


def _spacemouse(cfg: SpaceMouseConfig, inbox: BrowserInput, period_s: float) -> MasterDevice:
    return SpaceMouseMaster(cfg)


def _forcedimension(
    cfg: ForceDimensionConfig, inbox: BrowserInput, period_s: float
) -> MasterDevice:
    return ForceDimensionMaster(cfg, period_s)


#: every master device: ``make(cfg, inbox, period_s)`` (:class:`vlink.registry.Registry`)
DEVICES: Registry[MasterDevice] = Registry("master device")
DEVICES.register(KeyboardConfig, _keyboard)
DEVICES.register(GamepadConfig, _gamepad)
DEVICES.register(SpaceMouseConfig, _spacemouse)
DEVICES.register(ForceDimensionConfig, _forcedimension)


def make_master_device(
    cfg: DeviceConfig, inbox: BrowserInput | None = None, period_s: float = 0.002
) -> MasterDevice:
    """The device of ``cfg`` (not yet connected). ``inbox``: the browser's input, which
    the keyboard and the gamepad read; ``period_s``: the control period [s]."""
    return DEVICES.make(cfg, inbox if inbox is not None else BrowserInput(), period_s)


__all__ = ["DEVICES", "BrowserInput", "make_master_device"]
