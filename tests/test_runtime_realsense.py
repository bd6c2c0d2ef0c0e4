"""The RealSense source on a ``.bag`` that the test writes itself (librealsense's software
device and recorder): every frame played back, none dropped, converted to ``Frame`` exactly;
and the colour-to-depth registration against a shift worked out by hand."""

from __future__ import annotations

import gc
import time

import numpy as np
import pytest

from vlink.errors import ConfigError
from vlink.runtime.sources import Frame, SourceUnavailable, make_frame_source
from vlink.runtime.sources.realsense import RealSenseConfig, register_to_depth

rs = pytest.importorskip("pyrealsense2")

W, H, N = 64, 48, 12
FX, FY, CX, CY = 50.0, 52.0, 31.5, 23.5
UNITS = 0.001  # m per z16 unit
T_WORLD_CAM = np.array(
    [[0.0, 0.0, 1.0, -0.5], [-1.0, 0.0, 0.0, 0.1], [0.0, -1.0, 0.0, 0.8], [0.0, 0.0, 0.0, 1.0]]
)


def depth_z16(i: int) -> np.ndarray:
    """A ramp that differs in every frame: 1.000 m + u + 10 v + 7 i (mm)."""
    v, u = np.mgrid[0:H, 0:W]
    return (1000 + u + 10 * v + 7 * i).astype(np.uint16)


def color(i: int) -> np.ndarray:
    v, u = np.mgrid[0:H, 0:W]
    return np.stack([(u * 4) % 256, (v * 5) % 256, np.full_like(u, 10 * i)], -1).astype(np.uint8)


def write_bag(path) -> None:
    """``N`` depth + colour frames at 30 Hz through a software device into ``path``."""
    dev = rs.software_device()
    ds, cs = dev.add_sensor("Depth"), dev.add_sensor("Color")
    intr = rs.intrinsics()
    intr.width, intr.height, intr.fx, intr.fy, intr.ppx, intr.ppy = W, H, FX, FY, CX, CY
    intr.model, intr.coeffs = rs.distortion.none, [0.0] * 5

    def stream(kind, uid, bpp, fmt):
        s = rs.video_stream()
        s.type, s.index, s.uid, s.width, s.height, s.fps = kind, 0, uid, W, H, 30
        s.bpp, s.fmt, s.intrinsics = bpp, fmt, intr
        return s

    dp = ds.add_video_stream(stream(rs.stream.depth, 0, 2, rs.format.z16))
    cp = cs.add_video_stream(stream(rs.stream.color, 1, 3, rs.format.rgb8))
    ext = rs.extrinsics()
    ext.rotation, ext.translation = [1.0, 0, 0, 0, 1, 0, 0, 0, 1], [0.0, 0.0, 0.0]
    dp.register_extrinsics_to(cp, ext)
    ds.add_read_only_option(rs.option.depth_units, UNITS)
    dev.create_matcher(rs.matchers.default)
    rec = rs.recorder(str(path), dev)
    sensors = rec.query_sensors()
    for s, p in zip(sensors, (dp, cp), strict=True):
        s.open(p)
        s.start(lambda f: None)
    for i in range(N):
        for sensor, prof, pix, bpp in ((ds, dp, depth_z16(i), 2), (cs, cp, color(i), 3)):
            f = rs.software_video_frame()
            f.pixels, f.stride, f.bpp = pix, W * bpp, bpp
            f.timestamp, f.frame_number = 1000.0 + i * 1000.0 / 30, i
            f.domain, f.profile = rs.timestamp_domain.hardware_clock, prof.as_video_stream_profile()
            sensor.on_video_frame(f)
    time.sleep(0.3)
    for s in sensors:
        s.stop()
        s.close()
    del rec, sensors, s, f  # the recorder writes the bag's index when it is destroyed
    gc.collect()


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("rs") / "test.bag"
    write_bag(path)
    assert path.stat().st_size > 0
    return path


def test_bag_playback_gives_every_frame_converted_exactly(bag):
    cfg = RealSenseConfig(bag=str(bag), T_world_cam=T_WORLD_CAM.tolist())
    src = make_frame_source(cfg)
    src.open()
    frames = []
    while (f := src.read()) is not None:
        frames.append(f)
        time.sleep(0.02)  # a reader slower than 30 Hz: real-time playback off waits for it
    src.close()
    assert len(frames) == N  # none dropped
    for i, f in enumerate(frames):
        assert isinstance(f, Frame)
        assert f.stamp_s == pytest.approx(1.0 + i / 30, abs=1e-9)
        np.testing.assert_array_equal(
            f.depth_m, depth_z16(i).astype(np.float32) * np.float32(UNITS)
        )
        np.testing.assert_array_equal(f.rgb, color(i))
        np.testing.assert_allclose(f.K, [[FX, 0, CX], [0, FY, CY], [0, 0, 1]], rtol=1e-6)
        np.testing.assert_array_equal(f.T_world_cam, T_WORLD_CAM)


def test_every_frame_is_played_back_however_late_the_colour_sensor_starts(bag, monkeypatch):
    """A loaded machine can leave the playback thread, started with the depth sensor, a
    long while before the colour sensor starts; the playback waits for both (a colour
    frame dropped meanwhile is lost, and the file can seem to have none)."""
    start = rs.sensor.start

    def late_start(self, *args):
        start(self, *args)
        time.sleep(0.5)  # the next sensor starts half a second later

    monkeypatch.setattr(rs.sensor, "start", late_start)
    src = make_frame_source(RealSenseConfig(bag=str(bag), T_world_cam=T_WORLD_CAM.tolist()))
    src.open()
    frames = []
    while (f := src.read()) is not None:
        frames.append(f)
    src.close()
    assert [f.stamp_s for f in frames] == pytest.approx([1.0 + i / 30 for i in range(N)])
    for i, f in enumerate(frames):
        np.testing.assert_array_equal(f.rgb, color(i))


def test_a_missing_or_foreign_file_is_unavailable(tmp_path):
    cfg = {
        "type": "realsense",
        "bag": str(tmp_path / "none.bag"),
        "T_world_cam": np.eye(4).tolist(),
    }
    with pytest.raises(SourceUnavailable, match=r"no \.bag file"):
        make_frame_source(cfg).open()
    (tmp_path / "x.bag").write_bytes(b"not a bag")
    with pytest.raises(SourceUnavailable, match=r"not a readable \.bag"):
        make_frame_source({**cfg, "bag": str(tmp_path / "x.bag")}).open()


def test_the_mount_must_be_given_and_rigid():
    with pytest.raises(ConfigError, match="T_world_cam"):
        make_frame_source({"type": "realsense", "bag": "x.bag"})
    bad = np.diag([2.0, 1, 1, 1]).tolist()
    with pytest.raises(ConfigError, match="T_world_cam"):
        make_frame_source({"type": "realsense", "bag": "x.bag", "T_world_cam": bad})


def test_registration_moves_colour_by_the_principal_point_shift():
    """A plane at 1.5 m seen by a colour camera whose cx is 3 px larger: colour pixel
    (v, u + 3) is what depth pixel (v, u) sees."""
    K = np.array([[FX, 0, CX], [0, FY, CY], [0, 0, 1.0]])
    Kc = K.copy()
    Kc[0, 2] += 3
    rgb = color(2)
    depth = np.full((H, W), 1.5, np.float32)
    depth[0, 0] = 0.0  # no return: no colour
    out = register_to_depth(depth, K, rgb, Kc, np.eye(4))
    np.testing.assert_array_equal(out[1:, : W - 3], rgb[1:, 3:])
    np.testing.assert_array_equal(out[:, W - 3 :], 0)  # beyond the colour image
    assert not out[0, 0].any()
    np.testing.assert_array_equal(register_to_depth(depth, K, rgb, K, np.eye(4))[1:], rgb[1:])
