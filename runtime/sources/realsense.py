"""``type: realsense``: an Intel RealSense depth camera through ``pyrealsense2``, live or a
recorded ``.bag`` file played back.

- **live** (``bag: null``): the first camera (or ``serial``) streams depth (z16) and colour
  (rgb8) at ``width`` x ``height`` and ``fps``; each frameset is aligned to the depth image
  (``rs.align(rs.stream.depth)``), so colour is registered to depth as a
  :class:`~vlink.runtime.sources.frame.Frame` requires. Frames come at the camera's pace; one
  that does not come within ``timeout_s`` is a :class:`SourceStalled`.
- **playback** (``bag: FILE``): real-time playback off, so the file is read as fast as the
  perception takes frames and no frame is dropped. Every depth frame of the file gives one
  Frame, with the colour frame nearest in time (registered to depth with the file's
  intrinsics and extrinsics where the two streams differ; a file without extrinsics has
  both streams in one optical frame); the end of the file ends the source.

The conversion (:func:`to_frame`): depth [m] = z16 x the depth sensor's ``depth_units``;
``K`` from the depth stream's intrinsics (``fx, fy, ppx, ppy``: librealsense's pixel
coordinates are vlink's pixel indices); ``stamp_s`` = the depth frame's timestamp [ms] /
1000; ``T_world_cam`` is the camera's mount, from the config (a calibration: the camera
cannot know it). A depth stream with lens distortion is refused (vlink's K is a pinhole).
"""

from __future__ import annotations

import queue
import threading
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field, field_validator

from vlink.config import Config
from vlink.geometry import check_rigid
from vlink.runtime.sources.frame import Frame
from vlink.runtime.sources.protocol import SourceStalled, SourceUnavailable

Mat4 = tuple[tuple[float, float, float, float], ...]


class RealSenseConfig(Config):
    """``bag``: a ``.bag`` file to play back (None: the live camera); ``serial``: which live
    camera (None: the first); ``width``, ``height``, ``fps``: the live streams;
    ``T_world_cam``: the camera's calibrated pose in the world (4x4, metres);
    ``timeout_s``: a frame not come by then is a stall."""

    type: Literal["realsense"] = "realsense"
    bag: str | None = None
    serial: str | None = None
    width: int = Field(640, ge=16, le=4096)
    height: int = Field(480, ge=16, le=4096)
    fps: int = Field(30, ge=1, le=300)
    T_world_cam: Mat4
    timeout_s: float = Field(1.0, gt=0.0, le=60.0)

    @field_validator("T_world_cam")
    @classmethod
    def _rigid(cls, v: Mat4) -> Mat4:
        check_rigid(np.asarray(v, dtype=np.float64), "T_world_cam")
        return v


def intrinsics_K(intr: Any) -> np.ndarray:
    """(3, 3) K of an ``rs.intrinsics``; InputError-like refusal of lens distortion."""
    coeffs = [float(c) for c in getattr(intr, "coeffs", [])]
    if any(abs(c) > 0 for c in coeffs):
        raise SourceUnavailable(
            f"realsense: the depth stream has lens distortion {coeffs}; vlink needs a pinhole "
            "stream (the depth of D400 cameras is one)"
        )
    return np.array([[intr.fx, 0.0, intr.ppx], [0.0, intr.fy, intr.ppy], [0.0, 0.0, 1.0]])


def to_frame(
    depth_z16: np.ndarray,
    depth_units_m: float,
    rgb: np.ndarray,
    K: np.ndarray,
    T_world_cam: np.ndarray,
    stamp_ms: float,
) -> Frame:
    """A :class:`Frame` of one depth image (H, W) uint16 (x ``depth_units_m`` [m]; 0 = no
    return) and colour (H, W, 3) uint8 RGB registered to it, taken at ``stamp_ms`` [ms]."""
    depth = np.asarray(depth_z16)
    if depth.dtype != np.uint16:
        raise SourceUnavailable(f"realsense: depth must be z16 (uint16), got {depth.dtype}")
    depth_m = depth.astype(np.float32) * np.float32(depth_units_m)
    return Frame(float(stamp_ms) / 1000.0, np.ascontiguousarray(rgb), depth_m, K, T_world_cam)


def register_to_depth(
    depth_m: np.ndarray,
    K_depth: np.ndarray,
    rgb: np.ndarray,
    K_color: np.ndarray,
    T_color_depth: np.ndarray,
) -> np.ndarray:
    """Colour registered to depth: for each depth pixel with a return, the colour pixel
    nearest where its 3-D point projects (``p_color = T_color_depth p_depth``); black where
    the depth has no return or the point falls outside the colour image. (H_d, W_d, 3)."""
    H, W = depth_m.shape
    v, u = np.mgrid[0:H, 0:W]
    z = depth_m.astype(np.float64)
    x = (u - K_depth[0, 2]) / K_depth[0, 0] * z
    y = (v - K_depth[1, 2]) / K_depth[1, 1] * z
    p = np.stack([x, y, z], -1).reshape(-1, 3) @ T_color_depth[:3, :3].T + T_color_depth[:3, 3]
    ok = (z.reshape(-1) > 0) & (p[:, 2] > 1e-9)
    zc = np.where(ok, p[:, 2], 1.0)
    uc = np.rint(K_color[0, 0] * p[:, 0] / zc + K_color[0, 2]).astype(np.int64)
    vc = np.rint(K_color[1, 1] * p[:, 1] / zc + K_color[1, 2]).astype(np.int64)
    Hc, Wc = rgb.shape[:2]
    ok &= (uc >= 0) & (uc < Wc) & (vc >= 0) & (vc < Hc)
    out = np.zeros((H * W, 3), np.uint8)
    out[ok] = rgb[vc[ok], uc[ok]]
    return out.reshape(H, W, 3)


def _rgb_of(data: np.ndarray, fmt: str) -> np.ndarray:
    if fmt == "rgb8":
        return np.array(data, dtype=np.uint8)
    if fmt == "bgr8":
        return np.ascontiguousarray(np.array(data, dtype=np.uint8)[..., ::-1])
    raise SourceUnavailable(f"realsense: colour must be rgb8 or bgr8, got {fmt}")


def _extrinsics(e: Any) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.asarray(e.rotation, dtype=np.float64).reshape(3, 3).T  # column-major
    T[:3, 3] = np.asarray(e.translation, dtype=np.float64)
    return T


class RealSenseSource:
    """A RealSense camera or a ``.bag`` file (module docstring)."""

    def __init__(self, cfg: RealSenseConfig) -> None:
        self.cfg = cfg
        self.T_world_cam = np.asarray(cfg.T_world_cam, dtype=np.float64)
        self._pipe: Any = None
        self._align: Any = None
        self._device: Any = None
        self._sensors: list[Any] = []
        self._queue: queue.Queue = queue.Queue(maxsize=8)
        self._colors: list[tuple[float, np.ndarray]] = []
        self._ended = threading.Event()
        self._opened = False
        self._closing = False
        self._back: list[tuple] = []
        self.depth_units_m = 0.001

    @classmethod
    def from_config(cls, cfg: RealSenseConfig, rng: np.random.Generator) -> RealSenseSource:
        return cls(cfg)

    # -- opening -------------------------------------------------------------------------
    def open(self) -> None:
        if self._opened:
            return
        try:
            import pyrealsense2 as rs
        except ImportError as e:  # pragma: no cover - a dependency of vlink
            raise SourceUnavailable(f"realsense: pyrealsense2 is not installed ({e})") from None
        if self.cfg.bag is not None:
            self._open_bag(rs, Path(self.cfg.bag))
        else:
            self._open_live(rs)
        self._opened = True

    def _open_live(self, rs: Any) -> None:
        c = self.cfg
        conf = rs.config()
        if c.serial is not None:
            conf.enable_device(c.serial)
        conf.enable_stream(rs.stream.depth, c.width, c.height, rs.format.z16, c.fps)
        conf.enable_stream(rs.stream.color, c.width, c.height, rs.format.rgb8, c.fps)
        pipe = rs.pipeline()
        try:
            profile = pipe.start(conf)
        except RuntimeError as e:
            which = f"serial {c.serial}" if c.serial else "any camera"
            raise SourceUnavailable(f"realsense: no camera ({which}) could start: {e}") from None
        self.depth_units_m = float(profile.get_device().first_depth_sensor().get_depth_scale())
        self._pipe, self._align = pipe, rs.align(rs.stream.depth)

    def _open_bag(self, rs: Any, path: Path) -> None:
        if not path.is_file():
            raise SourceUnavailable(f"realsense: no .bag file {str(path)!r}")
        try:
            dev = rs.context().load_device(str(path))
        except RuntimeError as e:
            raise SourceUnavailable(
                f"realsense: {str(path)!r} is not a readable .bag: {e}"
            ) from None
        pb = dev.as_playback()
        pb.set_real_time(False)  # the file at the reader's pace: no frame dropped
        # paused while the sensors start: else the playback, started with the first sensor,
        # drops the second one's frames until it starts
        pb.pause()
        profiles: dict[str, tuple[Any, Any]] = {}
        for s in dev.query_sensors():
            for prof in s.get_stream_profiles():
                kind = prof.stream_type()
                if kind == rs.stream.depth and "depth" not in profiles:
                    profiles["depth"] = (s, prof)
                    if s.supports(rs.option.depth_units):
                        self.depth_units_m = float(s.get_option(rs.option.depth_units))
                elif kind == rs.stream.color and "color" not in profiles:
                    profiles["color"] = (s, prof)
        if "depth" not in profiles or "color" not in profiles:
            raise SourceUnavailable(
                f"realsense: {str(path)!r} needs a depth and a colour stream, has "
                f"{sorted(profiles)}"
            )
        dprof = profiles["depth"][1].as_video_stream_profile()
        cprof = profiles["color"][1].as_video_stream_profile()
        self.K = intrinsics_K(dprof.get_intrinsics())
        ci = cprof.get_intrinsics()
        self._K_color = np.array([[ci.fx, 0.0, ci.ppx], [0.0, ci.fy, ci.ppy], [0.0, 0.0, 1.0]])
        try:
            self._T_color_depth = _extrinsics(dprof.get_extrinsics_to(cprof))
        except RuntimeError:  # a file that names none: the two streams share one frame
            self._T_color_depth = np.eye(4)
        self._registered = (
            (ci.width, ci.height) == (dprof.width(), dprof.height())
            and np.allclose(self._K_color, self.K)
            and np.allclose(self._T_color_depth, np.eye(4))
        )

        def on_frame(f: Any) -> None:  # the playback thread waits while the queue is full
            vf = f.as_video_frame()
            kind = "depth" if f.get_profile().stream_type() == rs.stream.depth else "color"
            fmt = str(f.get_profile().format()).split(".")[-1]
            item = (kind, float(f.get_timestamp()), np.array(vf.get_data()), fmt)
            while not self._closing:
                try:
                    self._queue.put(item, timeout=0.05)
                    return
                except queue.Full:
                    continue

        for name in ("depth", "color"):
            s, prof = profiles[name]
            s.open(prof)
            s.start(on_frame)
            self._sensors.append(s)
        pb.resume()

        def on_status(status: Any) -> None:
            if status == rs.playback_status.stopped:
                self._ended.set()

        # set once playing (a pause or resume that reports to it waits for the GIL this
        # thread holds); a file that has ended meanwhile is seen here
        pb.set_status_changed_callback(on_status)
        if pb.current_status() == rs.playback_status.stopped:
            self._ended.set()
        self._device = dev

    # -- reading -------------------------------------------------------------------------
    def read(self) -> Frame | None:
        if not self._opened:
            self.open()
        if self._pipe is not None:
            return self._read_live()
        return self._read_bag()

    def _read_live(self) -> Frame:
        ok, fs = self._pipe.try_wait_for_frames(int(1000 * self.cfg.timeout_s))
        if not ok:
            raise SourceStalled(f"realsense: no frame within timeout_s={self.cfg.timeout_s:g} s")
        fs = self._align.process(fs)
        d, c = fs.get_depth_frame(), fs.get_color_frame()
        K = intrinsics_K(d.profile.as_video_stream_profile().get_intrinsics())
        rgb = _rgb_of(np.asanyarray(c.get_data()), str(c.profile.format()).split(".")[-1])
        z16 = np.array(d.get_data())
        return to_frame(z16, self.depth_units_m, rgb, K, self.T_world_cam, d.get_timestamp())

    def _next_item(self) -> tuple | None:
        """The next frame of the file in playback order; None once it has ended."""
        if self._back:
            return self._back.pop(0)
        waited = 0.0
        while True:
            try:
                return self._queue.get(timeout=0.02)
            except queue.Empty:
                if self._ended.is_set() and self._queue.empty():
                    return None
                waited += 0.02
                if waited > self.cfg.timeout_s:
                    raise SourceStalled(
                        f"realsense: {self.cfg.bag!r} gave no frame within "
                        f"timeout_s={self.cfg.timeout_s:g} s"
                    ) from None

    def _read_bag(self) -> Frame | None:
        while True:  # the next depth frame, and the colour frames up to and after it
            item = self._next_item()
            if item is None:
                return None
            kind, ts, data, fmt = item
            if kind == "color":
                self._colors.append((ts, _rgb_of(data, fmt)))
                continue
            break
        while not self._colors or self._colors[-1][0] < ts:  # wait for the colour after it
            nxt = self._next_item()
            if nxt is None:
                break
            if nxt[0] == "color":
                self._colors.append((nxt[1], _rgb_of(nxt[2], nxt[3])))
            else:  # a second depth frame first: keep it for the next read
                self._back.append(nxt)
                break
        if not self._colors:
            raise SourceUnavailable(f"realsense: {self.cfg.bag!r} has no colour frame")
        i = int(np.argmin([abs(t - ts) for t, _ in self._colors]))
        rgb = self._colors[i][1]
        self._colors = self._colors[i:]
        frame = to_frame(data, self.depth_units_m, rgb, self.K, self.T_world_cam, ts)
        if not self._registered:
            rgb = register_to_depth(frame.depth_m, self.K, rgb, self._K_color, self._T_color_depth)
            frame = Frame(frame.stamp_s, rgb, frame.depth_m, frame.K, frame.T_world_cam)
        return frame

    def close(self) -> None:
        self._closing = True
        if self._pipe is not None:
            self._pipe.stop()
            self._pipe = None
        for s in self._sensors:
            s.stop()
            s.close()
        self._sensors.clear()
        self._device = None
        self._opened = False
