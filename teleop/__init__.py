"""vlink.teleop: a live session (paper, sec. 4.2, Figs. 7-8): a person at a keyboard,
gamepad, SpaceMouse or Force Dimension master drives the simulated iiwa through the shared
controller in real time, watching the three screens in a browser page.

Importing this package does not import pybullet or aiohttp: the names below load on first
use. docs/teleop.md describes the session, the page and the devices.
"""

from __future__ import annotations

from vlink.lazy import lazy_exports

_EXPORTS = {
    "SessionConfig": "vlink.teleop.config",
    "DeviceConfig": "vlink.teleop.config",
    "DEVICES": "vlink.teleop.devices",
    "make_master_device": "vlink.teleop.devices",
    "BrowserInput": "vlink.teleop.devices.browser",
    "Session": "vlink.teleop.session",
    "TeleopServer": "vlink.teleop.server",
    "PortTaken": "vlink.teleop.server",
    "Trial": "vlink.teleop.trial",
    "TrialRecords": "vlink.teleop.records",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
