"""Typed config of a live session (``vlink teleop``): devices, screens, server, trials.

Every key is documented in ``configs/teleop/session.yaml``. The simulated world, the
shared controller and the perception are the study's :class:`~vlink.study.config.
TeleopConfig` under ``sim``; what only a live session has lives beside it. Validation
happens once, at load; the models are frozen afterwards.

Master devices are a discriminated union on ``type:`` (:data:`DeviceConfig`), built by
:func:`vlink.teleop.devices.make_master_device`.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Discriminator, Field, Tag, model_validator

from vlink.config import Config
from vlink.errors import ConfigError
from vlink.study.config import TeleopConfig
from vlink.study.robot_kinematic import KinematicRobotConfig


class RateControl(Config):
    """Rate control: a deflection ``a`` in [-1, 1] per axis sets the tool's velocity
    ``v = scale_mps * sign(a) * (|a| - deadband) / (1 - deadband)`` where ``|a| > deadband``
    and 0 inside it [m/s, world frame]."""

    scale_mps: float = Field(0.12, gt=0, le=0.5)
    deadband: float = Field(0.1, ge=0, lt=1)


class KeyboardConfig(Config):
    """The browser's key events: arrows / WASD move in x-y, R/F (or PageUp/PageDown) in z.
    A key held is full deflection on its axis. ``timeout_s``: no message from the
    controlling tab for this long is a disconnect (the arm stops)."""

    type: Literal["keyboard"] = "keyboard"
    rate: RateControl = RateControl(scale_mps=0.12, deadband=0.0)
    timeout_s: float = Field(1.0, gt=0, le=10)


class GamepadConfig(Config):
    """The browser's Gamepad API (standard mapping): left stick x-y, right stick's y for
    z; button 9 (Start) starts a trial, button 8 (Back) stops it. Rumble
    (``vibrationActuator``) renders the feedback force's magnitude over ``rumble_full_n``."""

    type: Literal["gamepad"] = "gamepad"
    rate: RateControl = RateControl(scale_mps=0.15, deadband=0.12)
    rumble_full_n: float = Field(12.0, gt=0, le=100)
    timeout_s: float = Field(1.0, gt=0, le=10)


class SpaceMouseConfig(Config):
    """A 3Dconnexion SpaceMouse through ``pyspacemouse`` (hidapi): its x, y, z deflection
    ([-1, 1] each, the HID_Z_UP convention) is rate-controlled. Left button: clutch
    toggle is not used; button 0 starts a trial, button 1 stops it."""

    type: Literal["spacemouse"] = "spacemouse"
    rate: RateControl = RateControl(scale_mps=0.15, deadband=0.1)
    device_index: int = Field(0, ge=0, le=16)
    #: axis map: world axis i takes the device's axis ``axes[i]`` times ``signs[i]``
    axes: tuple[int, int, int] = (0, 1, 2)
    signs: tuple[float, float, float] = (1.0, 1.0, 1.0)


class ForceDimensionConfig(Config):
    """A Force Dimension haptic master (Omega.3/6/7) through ``forcedimension-core``.

    ``mode: rate``: the handle's offset ``x`` [m] from its centre maps to the tool's
    velocity ``v = gain (|x| - deadband_m) x/|x|`` [m/s] outside the deadband, and eq. (6)'s
    force is rendered (saturated to ``f_max_n``) plus a centring spring ``k_center``
    [N/m]. ``mode: position``: while the button is held (the clutch), the tool follows the
    handle's displacement times ``position_scale`` (the velocity that closes the gap in
    one control period, capped at the controller's command limit)."""

    type: Literal["forcedimension"] = "forcedimension"
    mode: Literal["rate", "position"] = "rate"
    gain: float = Field(4.0, gt=0, le=50)
    deadband_m: float = Field(0.004, ge=0, le=0.05)
    position_scale: float = Field(2.0, gt=0, le=20)
    k_center: float = Field(50.0, ge=0, le=2000)
    f_max_n: float = Field(12.0, gt=0, le=100)
    device_index: int = Field(0, ge=0, le=16)


def _device_type(value: object) -> str | None:
    """The ``type:`` of a device mapping or config (the union's discriminator)."""
    if isinstance(value, dict):
        return value.get("type")
    return getattr(value, "type", None)


#: every master device's config, chosen by ``type:`` (pydantic's callable discriminator:
#: vlink's base Config validates every field first, which a plain ``discriminator="type"``
#: refuses)
DeviceConfig = Annotated[
    Annotated[KeyboardConfig, Tag("keyboard")]
    | Annotated[GamepadConfig, Tag("gamepad")]
    | Annotated[SpaceMouseConfig, Tag("spacemouse")]
    | Annotated[ForceDimensionConfig, Tag("forcedimension")],
    Discriminator(
        _device_type,
        custom_error_type="device_type",
        custom_error_message="device.type must be keyboard, gamepad, spacemouse or forcedimension",
    ),
]


class ScreensConfig(Config):
    """The rendered screens (Fig. 8): sizes [px] (width, height), rates [Hz], JPEG quality.

    Hand-eye cameras ride on the tool; the Kinect view is the frame the perception saw
    (scaled to ``kinect_size``); the experimenter's view is a camera that orbits the table.
    No shadow pass anywhere (it costs more than the frame)."""

    renderer: Literal["auto", "egl", "tiny"] = "auto"
    hand_eye_size: tuple[int, int] = (192, 144)
    kinect_size: tuple[int, int] = (256, 212)
    experimenter_size: tuple[int, int] = (320, 240)
    rate_hz: float = Field(15.0, gt=0, le=60)
    experimenter_rate_hz: float = Field(5.0, ge=0, le=60)
    jpeg_quality: int = Field(70, ge=20, le=95)
    hand_eye_fov_deg: float = Field(70.0, gt=10, lt=170)
    #: a worker silent this long [s] is dead (with the detector: the arm stops)
    worker_timeout_s: float = Field(5.0, gt=0, le=600)
    #: ticks logged per second at most to the rerun view (``--viewer``; the loop's 500 Hz
    #: decimated, :mod:`vlink.teleop.live_view`)
    viewer_rate_hz: float = Field(30.0, gt=0, le=120)


class ServerConfig(Config):
    """The session's web page: served on 127.0.0.1 only (``port: 0`` picks a free one)."""

    port: int = Field(8765, ge=0, le=65535)
    #: the first tab controls; later ones watch (``watch``) or are turned away (``refuse``)
    extra_tabs: Literal["watch", "refuse"] = "watch"


class TrialsConfig(Config):
    """Trials: goals from ``schedule`` (names of ``sim.scene.goals``, in order, then
    again) or drawn at random (``schedule: []``); the timer runs from the first motion
    (the tool faster than ``motion_mps``) to the tool within the goal tolerance."""

    schedule: tuple[str, ...] = ()
    motion_mps: float = Field(0.005, gt=0, le=0.2)
    seed: int = Field(0, ge=0)


class LoopConfig(Config):
    """The control loop on the wall clock: rate [Hz] and what a late step is."""

    rate_hz: float = Field(500.0, ge=50, le=2000)
    #: a step this late [s] stops the arm (the loop lost control of it for that long)
    stop_after_s: float = Field(0.25, gt=0, le=3600)
    #: the wall clock spins (no sleep) this long before each tick [s]: on 2 cores a short
    #: spin, as the screens' workers need the other core
    spin_s: float = Field(0.0003, ge=0, le=0.002)
    #: 1-99: run the loop's thread under SCHED_FIFO at this priority and the session
    #: process's other threads one below (Linux; root or CAP_SYS_NICE / an rtprio limit),
    #: ahead of every ordinary process (:mod:`vlink.teleop.realtime`); 0: ordinary threads.
    #: Refused by the OS: one warning line, and ordinary threads
    realtime_priority: int = Field(0, ge=0, le=99)


class SessionConfig(Config):
    """``vlink teleop``: one live session (module docstring)."""

    sim: TeleopConfig = TeleopConfig()
    device: DeviceConfig = KeyboardConfig()
    #: the arm, by ``type:`` from the study's robot registry (:data:`vlink.study.registry.
    #: ROBOTS`): the simulated iiwa; a real arm's driver is one more entry
    robot: KinematicRobotConfig = KinematicRobotConfig()
    avoidance: bool = True
    screens: ScreensConfig = ScreensConfig()
    server: ServerConfig = ServerConfig()
    trials: TrialsConfig = TrialsConfig()
    loop: LoopConfig = LoopConfig()
    #: a tab may hide the experimenter's view (a participant's screen); ``false`` hides it
    #: from every tab
    experimenter_view: bool = True

    @model_validator(mode="after")
    def _schedule_names_goals(self) -> SessionConfig:
        unknown = [g for g in self.trials.schedule if g not in self.sim.scene.goals]
        if unknown:
            raise ConfigError(
                f"trials.schedule names goals {unknown} that sim.scene.goals does not have "
                f"({', '.join(self.sim.scene.goals)})"
            )
        return self
