"""Master devices of a live session, registered in one place (:data:`DEVICES`).

Each is a :class:`~vlink.controller.protocols.MasterDevice`: ``keyboard`` and ``gamepad``
through the browser (:mod:`.browser`), ``spacemouse`` through pyspacemouse
(:mod:`.spacemouse`), ``forcedimension`` through forcedimension-core
(:mod:`.forcedimension`). A config picks one by its ``type:``
(:data:`vlink.teleop.config.DeviceConfig`); :func:`make_master_device` builds it.
"""

from __future__ import annotations

from collections.abc import Callable

from vlink.controller.protocols import MasterDevice
from vlink.errors import ConfigError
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

#: ``type:`` -> (config class, builder(cfg, inbox, period_s))
DEVICES: dict[str, tuple[type, Callable[..., MasterDevice]]] = {
    "keyboard": (KeyboardConfig, lambda c, inbox, dt: KeyboardMaster(c, inbox)),
    "gamepad": (GamepadConfig, lambda c, inbox, dt: GamepadMaster(c, inbox)),
    "spacemouse": (SpaceMouseConfig, lambda c, inbox, dt: SpaceMouseMaster(c)),
    "forcedimension": (ForceDimensionConfig, lambda c, inbox, dt: ForceDimensionMaster(c, dt)),
}


def make_master_device(
    cfg: DeviceConfig, inbox: BrowserInput | None = None, period_s: float = 0.002
) -> MasterDevice:
    """The device of ``cfg`` (not yet connected). ``inbox``: the browser's input, which
    the keyboard and the gamepad read; ``period_s``: the control period [s]."""
    entry = DEVICES.get(cfg.type)
    if entry is None or not isinstance(cfg, entry[0]):
        raise ConfigError(f"unknown device type {cfg.type!r}; choose {', '.join(DEVICES)}")
    return entry[1](cfg, inbox if inbox is not None else BrowserInput(), period_s)


__all__ = ["DEVICES", "BrowserInput", "make_master_device"]
