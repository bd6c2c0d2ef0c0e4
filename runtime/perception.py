"""Detector-backed obstacle perception for the controller (``perception_kind: detector``).

Two implementations of :class:`vlink.controller.perception.ObstaclePerception`:

- :class:`DetectorPerception` (in process): at each Kinect tick ``t_k = k / rate_hz`` it
  renders the simulated world (:class:`~vlink.runtime.scene_view.SceneView`: colour +
  depth with the Kinect v2 noise model), runs the detector, localises, tracks
  (:class:`~vlink.runtime.pipeline.PerceptionPipeline`) and releases the result at
  ``t_k + latency_s`` (+ ``faults.extra_latency_s``); a frame is lost with probability
  ``faults.drop_frac``.
- :class:`RemotePerception` (``mode: tcp``): the same, with the render-detect-localise part in
  ``vlink perceive``; at each tick it sends the world as a
  :class:`~vlink.runtime.protocol.SceneMsg` and waits up to ``transport.frame_timeout_s``
  (wall clock) for the estimate of that frame; no answer in time, a dead or garbling peer is
  a lost frame. The latency is applied here, on the simulation clock.

Either way each :class:`~vlink.controller.perception.ObstacleEstimate` carries the stamp of
the frame that last *saw* the obstacle, so lost frames, a dead perception process or an
occluded ball make the estimate age; once older than the controller's ``stale_after_s`` it
is stale and the controller's ``stale_policy`` applies (``hold``: keep the last position;
``stop``: hold the arm still until a fresh estimate). See docs/runtime.md.

:func:`make_detector_perception` is what ``make_perception("detector", cfg, rng)`` calls:
``cfg`` is the controller's perception section; its ``detector`` mapping is validated into
:class:`RuntimePerceptionConfig` (errors name ``perception.detector`` and the key), and the
section's ``rate_hz`` / ``delay_s``, where the user set them to other than the section's
defaults, stand for ``rate_hz`` / ``latency_s`` unless the mapping sets those (the shipped
``configs/sim/teleop.yaml`` writes the defaults out, the oracle's ``delay_s: 0.0`` among
them, which must not make the detector's latency 0).
"""

from __future__ import annotations

import atexit
import os
import threading
import time
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from vlink.assets import given_or_shipped
from vlink.controller.perception import (
    ObstacleEstimate,
    PerceptionFigures,
    WorldState,
    truth_errors,
)
from vlink.detector import Detector
from vlink.errors import ConfigError
from vlink.geometry import project, transform_points
from vlink.runtime.config import (
    PerceptionConfig,
    RuntimePerceptionConfig,
    TransportConfig,
    runtime_config,
)
from vlink.runtime.pipeline import PerceptionPipeline
from vlink.runtime.protocol import BallMsg, EstimateMsg, ObstacleMsg, SceneMsg
from vlink.runtime.tracking import sees_through
from vlink.runtime.transport import EstimateClient

if TYPE_CHECKING:  # pybullet loads (and prints its banner) only when a view is built
    from vlink.data.render import KinectCamera
    from vlink.runtime.scene_view import SceneView


def in_image(
    centres: Sequence[np.ndarray], K: np.ndarray, size: tuple[int, int], T_cam_world: np.ndarray
) -> list[bool]:
    """Whether each world point (3,) [m] projects into the image: in front of the camera
    and at a pixel index (u, v) with -0.5 <= u < W - 0.5, -0.5 <= v < H - 0.5 (``size`` =
    (W, H)). A ball whose centre is outside may still show an edge; it is not scored."""
    if len(centres) == 0:
        return []
    W, H = size
    p_cam = transform_points(T_cam_world, np.asarray(centres, dtype=np.float64).reshape(-1, 3))
    front = p_cam[:, 2] > 1e-9
    uv = project(np.where(front[:, None], p_cam, [0.0, 0.0, 1.0]), K)
    inside = (uv >= -0.5).all(1) & (uv[:, 0] < W - 0.5) & (uv[:, 1] < H - 0.5)
    return (front & inside).tolist()


@dataclass
class PerceptionStats:
    """Frame counters, localisation errors against the simulator's truth [m], and per-stage
    wall times [s] (medians are the benchmark's business).

    With a camera (``K``, ``size`` = (W, H), ``T_cam_world``), a true obstacle whose centre
    is outside the image that frame is counted in ``out_of_view`` and neither scored nor
    missed: a ball that has drifted out of the Kinect's view is not the detector's error.
    """

    K: np.ndarray | None = None
    size: tuple[int, int] | None = None
    T_cam_world: np.ndarray | None = None
    frames: int = 0
    dropped: int = 0
    timeouts: int = 0
    errors_m: list[float] = field(default_factory=list)
    missed: int = 0
    out_of_view: int = 0
    timings: dict[str, list[float]] = field(default_factory=dict)
    #: (frames, dropouts, errors, missed, out of view) when the episode started (:meth:`mark`)
    _mark: tuple[int, ...] = field(default=(0, 0, 0, 0, 0), repr=False)

    @classmethod
    def seen_by(cls, camera: KinectCamera, T_world_cam: np.ndarray) -> PerceptionStats:
        """Counters that score only the obstacles in ``camera``'s image from ``T_world_cam``."""
        return cls(camera.K, (camera.width, camera.height), np.linalg.inv(T_world_cam))

    def add(self, timings: dict[str, float]) -> None:
        for k, v in timings.items():
            self.timings.setdefault(k, []).append(v)

    def score(self, truth: list[np.ndarray], obstacles: Sequence[ObstacleMsg]) -> None:
        """One frame's estimates against the true obstacle centres (world frame)."""
        if self.K is not None and self.size is not None and self.T_cam_world is not None:
            seen = in_image(truth, self.K, self.size, self.T_cam_world)
            self.out_of_view += len(truth) - sum(seen)
            truth = [c for c, s in zip(truth, seen, strict=True) if s]
        for e in truth_errors(truth, [np.asarray(o.center) for o in obstacles]):
            if e is None:
                self.missed += 1
            else:
                self.errors_m.append(e)

    def mark(self) -> None:
        """Start an episode: :meth:`figures` counts from here (the counters run on)."""
        lost = self.dropped + self.timeouts
        self._mark = (self.frames, lost, len(self.errors_m), self.missed, self.out_of_view)

    def figures(self) -> PerceptionFigures:
        """Frames, dropouts, mean error [mm], missed and out-of-view counts since :meth:`mark`."""
        f0, d0, e0, m0, o0 = self._mark
        errs = self.errors_m[e0:]
        err = 1e3 * float(np.mean(errs)) if errs else None
        lost = self.dropped + self.timeouts - d0
        return PerceptionFigures(
            self.frames - f0, lost, err, self.missed - m0, self.out_of_view - o0
        )


def world_balls(world: WorldState) -> list[BallMsg]:
    """Every ball of the simulated world (obstacles and others) as scene messages."""
    return [
        BallMsg(b.class_name, tuple(float(x) for x in b.center_world), float(b.radius))  # type: ignore[arg-type]
        for b in (*world.obstacles, *world.others)
    ]


def to_estimates(obstacles: list[ObstacleMsg] | tuple[ObstacleMsg, ...]) -> list[ObstacleEstimate]:
    """Wire obstacles -> the controller's estimates (stamp = the frame that last saw each)."""
    return [
        ObstacleEstimate(
            center_world=o.center,
            radius=o.radius,
            stamp_s=o.last_seen_s,
            sigma_m=o.sigma,
            velocity=o.velocity,
            track_id=o.track_id,
        )
        for o in obstacles
    ]


def load_detector(cfg: PerceptionConfig, kind: str = "onnx") -> Detector:
    """The configured detector: the ONNX model at ``cfg.model`` (repo-relative allowed)."""
    if kind == "color":
        from vlink.runtime.color_detector import ColorDetector

        return ColorDetector()
    from vlink.detector import OnnxDetector

    path = resolve_model(cfg.model)
    # no spin-waiting: between frames the detector's threads would take the renderer's cores
    return OnnxDetector(path, threads=cfg.threads, conf_threshold=cfg.conf_threshold, spin=False)


def resolve_model(model: str) -> str:
    """``model`` as given if it exists, else the shipped file it names
    (:func:`vlink.assets.given_or_shipped`: ``models/yolov2_balls.onnx`` from any folder)."""
    return str(given_or_shipped(model, "model", quiet=True))


_VIEWS: dict[tuple[str, bool, bool], SceneView] = {}
_DETECTORS: dict[tuple[str, str, int, float | None], Detector] = {}


def shared_view(renderer: str, depth_noise: bool, shadows: bool = False) -> SceneView:
    """This process's :class:`SceneView` for ``(renderer, depth_noise, shadows)``, built once.

    A view holds a pybullet client (an EGL context) and the workspace's meshes; building
    one takes about a second, so the perceptions of successive episodes share it (each
    frame sets the whole scene state anyway).
    """
    from vlink.runtime.scene_view import SceneView

    key = (renderer, depth_noise, shadows)
    if key not in _VIEWS:
        _VIEWS[key] = SceneView(renderer, depth_noise=depth_noise, shadows=shadows)
    return _VIEWS[key]


def _close_shared_views() -> None:
    """At exit, close this process's shared views (else pybullet closes their clients
    itself, and the EGL plugin's goodbye line lands on the job's output)."""
    from vlink.data._bullet import quiet_c_output

    with quiet_c_output():
        while _VIEWS:
            _VIEWS.popitem()[1].close()


atexit.register(_close_shared_views)


def shared_detector(cfg: PerceptionConfig, kind: str = "onnx") -> Detector:
    """This process's detector for the config's model (an onnxruntime session, built once)."""
    key = (kind, resolve_model(cfg.model), cfg.threads, cfg.conf_threshold)
    if key not in _DETECTORS:
        _DETECTORS[key] = load_detector(cfg, kind)
    return _DETECTORS[key]


_CLIENTS: dict[tuple[str, int], EstimateClient] = {}
_WORKER: dict[int, ThreadPoolExecutor] = {}  # by process id
_WORKER_LOCK = threading.Lock()


def shared_worker() -> ThreadPoolExecutor:
    """This process's one perception worker thread (frames are processed in order).

    Keyed by process id: a process forked from one that had a worker inherits the
    executor but not its thread, so it makes its own.
    """
    pid = os.getpid()
    with _WORKER_LOCK:
        if pid not in _WORKER:
            _WORKER[pid] = ThreadPoolExecutor(1, thread_name_prefix="vlink-perception")
        return _WORKER[pid]


def shared_client(tc: TransportConfig) -> EstimateClient:
    """This process's connection to ``vlink perceive`` at ``tc.host:tc.port``, made once.

    The perceptions of successive episodes share it (and its episode numbering, so an
    estimate still in flight from the last episode is never taken for this one's).
    """
    key = (tc.host, tc.port)
    if key not in _CLIENTS:
        _CLIENTS[key] = EstimateClient(tc.host, tc.port, reconnect_s=tc.reconnect_s)
    return _CLIENTS[key]


class _Ticks:
    """The Kinect's clock on the simulation time line, and the release queue of estimates."""

    def __init__(self, rate_hz: float, latency_s: float) -> None:
        self.rate_hz, self.latency_s = rate_hz, latency_s
        self.reset()

    def reset(self) -> None:
        self.k = 0
        #: (release time, estimates or the Future of the worker that makes them)
        self.pending: list[tuple[float, list[ObstacleEstimate] | Future]] = []
        self.current: list[ObstacleEstimate] = []
        #: whether a frame's estimates have been released yet (before: no news)
        self.delivered = False

    def due(self, t: float) -> list[float]:
        """Stamps of the frames taken up to ``t`` (only the newest if the caller skipped)."""
        out = []
        while self.k / self.rate_hz <= t + 1e-12:
            stamp = self.k / self.rate_hz
            self.k += 1
            if stamp >= t - 1.0 / self.rate_hz:
                out.append(stamp)
        return out

    def release(self, stamp: float, est: list[ObstacleEstimate] | Future) -> None:
        self.pending.append((stamp + self.latency_s, est))

    def current_at(self, t: float) -> list[ObstacleEstimate]:
        while self.pending and self.pending[0][0] <= t + 1e-12:
            est = self.pending.pop(0)[1]
            self.current = est.result() if isinstance(est, Future) else est
            self.delivered = True
        return self.current

    def wait_all(self) -> None:
        """Block until every frame handed to a worker is processed (results kept queued)."""
        for _, est in self.pending:
            if isinstance(est, Future):
                est.result()


class DetectorPerception:
    """In-process render -> detect -> localise -> track (module docstring).

    Args:
        cfg: the runtime perception config.
        detector: the detector (default: :func:`load_detector`).
        rng: seeds the depth noise, the faults and the frame drops.
        view: the scene renderer (default: a new :class:`SceneView`).
    """

    def __init__(
        self,
        cfg: PerceptionConfig,
        rng: np.random.Generator,
        detector: Detector | None = None,
        view: SceneView | None = None,
    ) -> None:
        self.cfg = cfg
        kind = getattr(cfg, "detector_kind", "onnx")
        self.detector = detector if detector is not None else shared_detector(cfg, kind)
        seeds = rng.integers(0, 2**63, 3)
        self._drop_rng = np.random.default_rng(seeds[0])
        self._noise_rng = np.random.default_rng(seeds[1])
        self.view = view or shared_view(cfg.renderer, cfg.depth_noise, cfg.shadows)
        self.pipeline = PerceptionPipeline(self.detector, cfg, np.random.default_rng(seeds[2]))
        self._T_cam_world = np.linalg.inv(self.view.T_world_cam)
        self.ticks = _Ticks(cfg.rate_hz, cfg.latency_s + cfg.faults.extra_latency_s)
        self.stats = PerceptionStats.seen_by(self.view.camera, self.view.T_world_cam)
        #: the last rendered Kinect frame: rgb, depth [m], its stamp [s] (None where unknown)
        self.last_frame: tuple[np.ndarray, np.ndarray, float | None] | None = None
        #: full-frame depth noise (for recording); else noise in the boxes only
        self.record_full_noise = False

    def reset(self) -> None:
        self.ticks.wait_all()  # the worker is done with the last episode's frames
        self.pipeline.reset()
        self.ticks.reset()
        self.stats.mark()

    def process_frame(self, stamp: float, q: Any, balls: list[BallMsg]) -> list[ObstacleMsg]:
        """Render the world at ``stamp`` and run the pipeline on it; the current obstacles."""
        rgb, depth, t_render = self.render_frame(q, balls, stamp)
        return self.analyse_frame(stamp, rgb, depth, t_render)

    def render_frame(
        self, q: Any, balls: list[BallMsg], stamp: float | None = None
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """The Kinect frame of the world (q, balls) taken at ``stamp`` [s]: rgb, depth,
        render wall time [s]."""
        t0 = time.perf_counter()
        self.view.set_state(q, balls)
        full = self.record_full_noise
        rgb, depth = self.view.render(self._noise_rng if full else None)
        self.stats.frames += 1
        self.last_frame = (rgb, depth, stamp)
        return rgb, depth, time.perf_counter() - t0

    def analyse_frame(
        self, stamp: float, rgb: np.ndarray, depth: np.ndarray, t_render: float
    ) -> list[ObstacleMsg]:
        """Detect, localise and track one rendered frame (no pybullet: a worker may run it)."""
        full = self.record_full_noise
        K = self.view.K

        def free(c: np.ndarray, r: float) -> bool:
            return sees_through(depth, K, self._T_cam_world, c)

        def noisy(dets: list) -> np.ndarray:
            return self.view.add_noise_in_boxes(depth, [d.box_xyxy for d in dets], self._noise_rng)

        res = self.pipeline.process(
            stamp, rgb, depth, K, self.view.T_world_cam, free, None if full else noisy
        )
        self.stats.add({"render": t_render, **res.timings})
        return self.pipeline.obstacles(stamp)

    def _frame_estimates(
        self, stamp: float, rgb: np.ndarray, depth: np.ndarray, t_render: float, truth: list
    ) -> list[ObstacleEstimate]:
        obs = self.analyse_frame(stamp, rgb, depth, t_render)
        self.stats.score(truth, obs)
        return to_estimates(obs)

    def estimates(self, t: float, world: WorldState) -> list[ObstacleEstimate]:
        for stamp in self.ticks.due(t):
            if self._drop_rng.random() < self.cfg.faults.drop_frac:
                self.stats.dropped += 1
                continue
            truth = [b.center_world for b in world.obstacles]
            rgb, depth, t_render = self.render_frame(world.q, world_balls(world), stamp)
            args = (stamp, rgb, depth, t_render, truth)
            if self.cfg.pipelined and not self.record_full_noise:
                # frame k is analysed while the controller steps on and renders frame k+1;
                # its estimates are collected when due (t_k + latency): the same as in line
                self.ticks.release(stamp, shared_worker().submit(self._frame_estimates, *args))
            else:
                self.ticks.release(stamp, self._frame_estimates(*args))
        return self.ticks.current_at(t)

    @property
    def delivered(self) -> bool:
        """Whether a frame's estimates have been released this episode."""
        return self.ticks.delivered

    def figures(self) -> PerceptionFigures:
        """This episode's frames, dropouts and localisation error (the episode result's)."""
        self.ticks.wait_all()
        return self.stats.figures()

    def close(self) -> None:
        """Wait for the frames in the worker; the view, detector and worker are shared."""
        self.ticks.wait_all()


class RemotePerception:
    """The controller's end of ``vlink perceive`` (module docstring).

    Pipelined: the scene of frame k is sent at its tick ``t_k``; its estimate is needed
    only at ``t_k + latency``, so the controller's process keeps stepping while the
    perception process works. At the first control step at or after ``t_k + latency``
    it waits up to ``transport.frame_timeout_s`` (wall clock) for that estimate; none
    by then (late, lost, garbled, peer dead) is a lost frame. A peer that is not
    connected costs no wait.

    Args:
        cfg: the runtime perception config (``transport`` says where the server is).
        client: an :class:`~vlink.runtime.transport.EstimateClient` (default: a new one).
    """

    def __init__(self, cfg: RuntimePerceptionConfig, client: Any = None) -> None:
        self.cfg = cfg
        self.client = client or shared_client(cfg.transport)
        self.latency_s = cfg.latency_s + cfg.faults.extra_latency_s
        self.ticks = _Ticks(cfg.rate_hz, 0.0)
        # the camera of `vlink perceive`'s view: the Kinect v2 on its nominal mount
        from vlink.data.render import KinectCamera
        from vlink.data.workspace import kinect_T_world_cam

        self.stats = PerceptionStats.seen_by(KinectCamera.kinect_v2(), kinect_T_world_cam())
        self.episode = -1
        self._seq = 0
        #: (stamp, true obstacle centres) of the frames sent, estimate not yet collected
        self._in_flight: list[tuple[float, list[np.ndarray]]] = []

    def reset(self) -> None:
        self.episode = self.client.start_episode()
        self.ticks.reset()
        self._in_flight.clear()
        self.stats.mark()

    def estimates(self, t: float, world: WorldState) -> list[ObstacleEstimate]:
        if self.episode < 0:
            self.reset()
        for stamp in self.ticks.due(t):
            q = tuple(float(x) for x in world.q)
            msg = SceneMsg(self._seq, stamp, q, tuple(world_balls(world)), self.episode)
            self._seq += 1
            if self.client.send_scene(msg):
                self._in_flight.append((stamp, [b.center_world for b in world.obstacles]))
            else:
                self.stats.timeouts += 1
        while self._in_flight and self._in_flight[0][0] + self.latency_s <= t + 1e-12:
            stamp, truth = self._in_flight.pop(0)
            timeout = self.cfg.transport.frame_timeout_s if self.client.connected else 0.0
            got: EstimateMsg | None = self.client.wait_for(stamp, timeout)
            if got is None or abs(got.frame_stamp_s - stamp) > 1e-9:
                self.stats.timeouts += 1
                continue
            self.stats.frames += 1
            self.stats.score(truth, got.obstacles)
            self.ticks.current = to_estimates(got.obstacles)
            self.ticks.delivered = True
        return self.ticks.current

    @property
    def delivered(self) -> bool:
        """Whether an estimate has come back this episode."""
        return self.ticks.delivered

    def figures(self) -> PerceptionFigures:
        """This episode's frames, dropouts (timeouts) and localisation error."""
        return self.stats.figures()

    def close(self) -> None:
        """Close the connection (also the shared one: the next perception reconnects)."""
        self.client.close()
        for k, c in list(_CLIENTS.items()):
            if c is self.client:
                del _CLIENTS[k]


def wait_for_server(rc: RuntimePerceptionConfig) -> None:
    """Before a study with a ``mode: tcp`` detector: its ``vlink perceive`` answers within
    ``transport.connect_wait_s``, or a ConfigError says where none did (a study without
    its perception server would run every episode blind)."""
    tc = rc.transport
    if tc.connect_wait_s == 0:  # asked not to wait: a study may start before its server
        return
    client = shared_client(tc)
    hello = client.wait_greeted(tc.connect_wait_s)
    where = f"{tc.host}:{tc.port}"
    if hello is not None and hello.busy:
        raise ConfigError(
            f"the vlink perceive at {where} serves another controller (one study at a time): "
            "wait for it, or start another with `vlink perceive transport.port=PORT`"
        )
    if hello is None and client.connected:  # a listener that accepted and never greeted
        why = f" ({client.last_error})" if client.last_error else ""
        raise ConfigError(
            f"the server at {where} is not a vlink perceive of this version: it did not greet "
            f"within {tc.connect_wait_s:g} s{why}"
        )
    if hello is None:
        raise ConfigError(
            f"no vlink perceive answered at {where} within {tc.connect_wait_s:g} s: "
            f"start `vlink perceive transport.port={tc.port}` first (or raise "
            "perception.detector.transport.connect_wait_s)"
        )


def make_detector_perception(
    cfg: Any, rng: np.random.Generator
) -> DetectorPerception | RemotePerception:
    """The controller's factory hook for ``perception_kind: detector`` (module docstring)."""
    rc = cfg if isinstance(cfg, RuntimePerceptionConfig) else runtime_config(cfg)
    if rc.mode == "tcp":
        return RemotePerception(rc)
    return DetectorPerception(rc, rng)
