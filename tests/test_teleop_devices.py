"""Master devices against their vendors' Python APIs, faked only below them: the SpaceMouse's
HID layer (easyhid's enumeration and device, under the real pyspacemouse), and the Force
Dimension SDK's C library (a libdrd built here from C, under the real forcedimension-core).
Plus the registry, rate control and the absent-device line."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path
from typing import get_args

import numpy as np
import pytest

from vlink.config import load_config
from vlink.controller.protocols import DeviceDisconnected, DeviceError, MasterDevice
from vlink.errors import ConfigError
from vlink.teleop.config import (
    DeviceConfig,
    ForceDimensionConfig,
    RateControl,
    SessionConfig,
    SpaceMouseConfig,
)
from vlink.teleop.devices import DEVICES, BrowserInput, make_master_device
from vlink.teleop.devices.rate import rate_velocity

ROOT = Path(__file__).resolve().parent.parent


# -- registry and rate control ------------------------------------------------------------
def test_every_registered_device_is_built_from_its_config_and_is_a_master_device() -> None:
    types = DEVICES.names()
    assert types == ["keyboard", "gamepad", "spacemouse", "forcedimension"]
    union = {a.__args__[0] for a in get_args(get_args(DeviceConfig)[0])}  # Annotated[cls, Tag]
    assert union == {DEVICES.config_class(n) for n in types}  # the config union is the registry
    for name in types:
        cfg = SessionConfig.model_validate({"device": {"type": name}}).device
        assert cfg.type == name
        dev = make_master_device(cfg, BrowserInput())
        assert isinstance(dev, MasterDevice) and not dev.connected
    with pytest.raises(ConfigError, match=r"device\.type must be keyboard, gamepad, spacemouse"):
        load_config(SessionConfig, None, ["device.type=wiimote"])


def test_rate_control_has_a_deadband_and_reaches_the_scale_at_full_deflection() -> None:
    rc = RateControl(scale_mps=0.2, deadband=0.1)
    v = rate_velocity(np.array([0.05, -0.1, 1.0]), rc)
    assert v[0] == 0 and v[1] == 0 and v[2] == pytest.approx(0.2)
    assert rate_velocity(np.array([-0.55]), rc)[0] == pytest.approx(-0.1)  # half-way, signed


# -- SpaceMouse: real pyspacemouse over a fake HID layer ----------------------------------
class FakeHID:
    """easyhid's device as pyspacemouse uses it: a SpaceNavigator's reports, then unplugged."""

    vendor_id, product_id = 0x46D, 0xC626
    path = "/dev/hidraw-fake"
    product_string, manufacturer_string, release_number, serial_number = "SN", "3Dx", 1, "7"

    def __init__(self) -> None:
        self.reports: list[bytes] = []
        self.unplugged = False

    def open(self) -> None:
        pass

    def close(self) -> None:
        pass

    def set_nonblocking(self, flag: bool) -> None:
        pass

    def read(self, size: int, timeout: int = 0) -> bytes:
        import easyhid

        if self.unplugged:
            raise easyhid.HIDException("device disconnected")
        return self.reports.pop(0) if self.reports else b""

    def push(self, x: int = 0, y: int = 0, z: int = 0, buttons: int = 0) -> None:
        """A translation report (channel 1: int16 little-endian x, y, z) and a button one."""
        le = b"".join(int(v).to_bytes(2, "little", signed=True) for v in (x, y, z))
        self.reports += [bytes([1]) + le, bytes([3, buttons])]


@pytest.fixture
def spacemouse(monkeypatch):
    pyspacemouse = pytest.importorskip("pyspacemouse")
    hid = FakeHID()

    class Enumeration:
        def find(self, **kw):
            return [] if hid.unplugged else [hid]

        device_list = property(find)

    monkeypatch.setattr(pyspacemouse.api, "Enumeration", Enumeration)
    return hid


def test_spacemouse_deflection_drives_and_its_buttons_start_and_stop(spacemouse) -> None:
    cfg = SpaceMouseConfig(rate=RateControl(scale_mps=0.15, deadband=0.1))
    dev = make_master_device(cfg)
    dev.connect()
    assert dev.connected
    spacemouse.push(x=350)  # full deflection along the device's x
    r = dev.read(0.0)
    r = dev.read(0.0)  # the button report after the axes
    assert r.twist[0] == pytest.approx(0.15) and np.allclose(r.twist[1:], 0)
    spacemouse.push(z=-175, buttons=0b01)  # half-way down, left button pressed
    dev.read(0.1)
    r = dev.read(0.1)
    assert r.start and not r.stop
    assert r.twist[2] == pytest.approx(0.15 * (0.5 - 0.1) / 0.9 * np.sign(r.twist[2]))
    assert abs(r.twist[2]) > 0
    spacemouse.push(z=-175, buttons=0b01)  # still held: no second start
    dev.read(0.2)
    assert not dev.read(0.2).start
    dev.close()


def test_spacemouse_unplugged_mid_trial_and_garbage_values_raise(spacemouse) -> None:
    dev = make_master_device(SpaceMouseConfig())
    dev.connect()
    spacemouse.push(x=30000)  # 85 times full deflection: not a hand
    with pytest.raises(DeviceError, match="spacemouse: axis 0 reads"):
        dev.read(0.0)
    spacemouse.unplugged = True
    with pytest.raises(DeviceDisconnected, match="spacemouse: the device stopped answering"):
        dev.read(0.1)
    assert not dev.connected
    with pytest.raises(DeviceDisconnected, match="not connected"):
        dev.read(0.2)


def test_spacemouse_unplugged_in_a_session_stops_the_arm(spacemouse, tmp_path) -> None:
    import time

    from vlink.teleop.session import Session

    cfg = SessionConfig.model_validate({"device": {"type": "spacemouse"}})
    s = Session(cfg, tmp_path, workers=False)
    try:
        for _ in range(40):
            spacemouse.push(y=350)  # leaning on the cap
        s.command("start")
        deadline = time.monotonic() + 2
        while s.mode != "running" and time.monotonic() < deadline:  # the first read is good
            time.sleep(0.01)
            s.command("start")
        assert s.mode == "running"
        time.sleep(0.2)
        spacemouse.unplugged = True
        while s.mode == "running" and time.monotonic() < deadline + 2:
            time.sleep(0.01)
        assert s.mode == "fault" and "spacemouse: the device stopped answering" in s.message
        q = s.robot.read().q
        time.sleep(0.2)
        assert np.array_equal(s.robot.read().q, q)
    finally:
        s.close()


# -- Force Dimension: real forcedimension-core over a C fake of libdrd --------------------
FAKE_C = r"""
#include <string.h>
static double pos[3] = {0, 0, 0}, force[3] = {0, 0, 0};
static int button = 0, plugged = 1, forces_on = 0;
void fake_set(double x, double y, double z, int b) {
  pos[0] = x; pos[1] = y; pos[2] = z; button = b; }
void fake_unplug(void) { plugged = 0; }
void fake_force(double *out) { memcpy(out, force, sizeof force); }
int fake_forces_on(void) { return forces_on; }
int dhdGetSDKVersion(int *a, int *b, int *c, int *d) { *a = 3; *b = 16; *c = 0; *d = 0; return 0; }
int dhdGetDeviceCount(void) { return plugged; }
int dhdOpenID(char id) { return plugged ? 0 : -1; }
int dhdEnableForce(unsigned char on, char id) { forces_on = on; return 0; }
int dhdClose(char id) { return 0; }
const char *dhdErrorGetLastStr(void) { return plugged ? "no error" : "communication error"; }
int dhdGetPosition(double *x, double *y, double *z, char id) {
  if (!plugged) return -1; *x = pos[0]; *y = pos[1]; *z = pos[2]; return 0; }
int dhdGetButton(int i, char id) { return button; }
int dhdSetForce(double x, double y, double z, char id) {
  if (!plugged) return -1; force[0] = x; force[1] = y; force[2] = z; return 0; }
"""


@pytest.fixture(scope="module")
def fdsdk(tmp_path_factory):
    """The Python package's C library, built here: every symbol the package binds (0), and
    the calls a master makes with a settable handle."""
    import ctypes
    import platform
    import shutil

    pkg = pytest.importorskip("importlib.util").find_spec("forcedimension_core")
    if pkg is None or shutil.which("gcc") is None:
        pytest.skip("forcedimension-core or gcc is not installed")
    src_dir = Path(pkg.origin).parent
    names = set()
    for f in src_dir.rglob("*.py"):
        names |= set(re.findall(r"_lib(?:dhd|drd)\.(\w+)", f.read_text(encoding="utf-8")))
    done = set(re.findall(r"\b(dhd\w+|drd\w+)\(", FAKE_C))
    stubs = "".join(f"int {n}(void) {{ return 0; }}\n" for n in sorted(names - done))
    root = tmp_path_factory.mktemp("fdsdk")
    lib_dir = root / "lib" / "release" / f"lin-{platform.machine()}-gcc"
    lib_dir.mkdir(parents=True)
    (root / "fake.c").write_text(FAKE_C + stubs)
    lib = lib_dir / "libdrd.so.3.16.0"
    subprocess.run(["gcc", "-shared", "-fPIC", "-o", str(lib), str(root / "fake.c")], check=True)
    old = os.environ.get("FDSDK")
    os.environ["FDSDK"] = str(root)
    try:
        yield ctypes.CDLL(str(lib))
    finally:
        if old is None:
            os.environ.pop("FDSDK", None)
        else:
            os.environ["FDSDK"] = old


def test_force_dimension_rate_mode_maps_position_to_velocity_and_renders_eq6(fdsdk) -> None:
    import ctypes

    cfg = ForceDimensionConfig(gain=4.0, deadband_m=0.004, k_center=50.0, f_max_n=12.0)
    dev = make_master_device(cfg)
    dev.connect()
    assert dev.connected and fdsdk.fake_forces_on() == 1
    fdsdk.fake_set(ctypes.c_double(0.0), ctypes.c_double(0.014), ctypes.c_double(0.0), 0)
    r = dev.read(0.0)
    assert r.twist[1] == pytest.approx(4.0 * (0.014 - 0.004)) and r.twist[0] == 0
    dev.apply_force(np.array([0.0, -3.0, 0.0]))  # eq. (6)'s damper force, against the motion
    out = (ctypes.c_double * 3)()
    fdsdk.fake_force(out)
    assert list(out) == pytest.approx([0.0, -3.0 - 50.0 * 0.014, 0.0])  # plus the centring
    dev.apply_force(np.array([0.0, -40.0, 0.0]))  # past the device: saturated to f_max
    fdsdk.fake_force(out)
    assert np.linalg.norm(list(out)) == pytest.approx(12.0)
    fdsdk.fake_set(ctypes.c_double(float("nan")), ctypes.c_double(0), ctypes.c_double(0), 0)
    with pytest.raises(DeviceError, match="forcedimension: the handle reads"):
        dev.read(0.1)
    dev.close()
    fdsdk.fake_force(out)
    assert list(out) == [0.0, 0.0, 0.0]  # closed with the force off


def test_force_dimension_position_mode_moves_only_with_the_clutch(fdsdk) -> None:
    import ctypes

    cfg = ForceDimensionConfig(mode="position", position_scale=2.0)
    dev = make_master_device(cfg, period_s=0.002)
    dev.connect()
    d = ctypes.c_double
    fdsdk.fake_set(d(0.0), d(0.0), d(0.0), 0)
    assert not dev.read(0.0).clutch
    fdsdk.fake_set(d(0.01), d(0.0), d(0.0), 0)  # moved without the button: nothing
    assert np.all(dev.read(0.002).twist == 0)
    fdsdk.fake_set(d(0.01), d(0.0), d(0.0), 1)
    dev.read(0.004)  # clutch engaged here
    fdsdk.fake_set(d(0.011), d(0.0), d(0.0), 1)
    r = dev.read(0.006)
    assert r.clutch and r.twist[0] == pytest.approx(2.0 * 0.001 / 0.002)
    fdsdk.fake_unplug()
    with pytest.raises(DeviceDisconnected, match="communication error"):
        dev.read(0.008)
    assert not dev.connected


# -- absent devices: one line -------------------------------------------------------------
@pytest.mark.parametrize(
    ("device", "says"),
    [("forcedimension", "forcedimension: "), ("spacemouse", "spacemouse: ")],
)
def test_an_absent_device_is_one_line(device, says, tmp_path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("FDSDK", "FORCEDIM_SDK")}
    r = subprocess.run(
        [sys.executable, "-m", "vlink.cli", "teleop", "--device", device, "--out",
         str(tmp_path), "server.port=0", "--duration", "0"],
        capture_output=True, text=True, cwd=ROOT, env=env, timeout=120,
    )  # fmt: skip
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"vlink teleop: error: {says}"), r.stderr
    assert "Traceback" not in r.stderr
