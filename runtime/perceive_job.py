"""``vlink perceive``: the detection PC of the paper (sec. 4.1), streaming estimates over TCP.

It listens on 127.0.0.1, receives the simulated world of each Kinect frame from the
controller's process (``perception_kind=detector perception.detector.mode=tcp``), renders
the frame, detects, localises, tracks, and sends back the obstacle estimate. Faults
(``perception.faults.*``) are injected here: lost frames, false detections, garbage on
the socket.

Examples::

    vlink perceive                                   # configs/runtime/perceive.yaml, port 5555
    vlink perceive transport.port=6000 perception.faults.drop_frac=0.3
    vlink perceive perception.model=models/yolov2_balls.onnx max_frames=300
    # in another shell, the controller with the detector over TCP:
    vlink run --perception detector --out runs/tcp perception.detector.mode=tcp

It serves until Ctrl-C, ``max_frames`` frames, or ``idle_exit_s`` seconds without a frame.

With a source other than the simulated Kinect (``perception.source.type``: a replay or a
camera, :mod:`vlink.runtime.sources`) it serves no scene: it reads the source's frames to
its end (or ``max_frames``), perceives each as the live perception did
(:func:`vlink.runtime.replay.perceive_source`), and writes every frame's estimates to
``out/estimates.jsonl`` and the scores against the recording's simulator truth to
``out/summary.json`` (with ``score_methods``, each localisation method on the detector's
boxes too: :mod:`vlink.runtime.recording_eval`)::

    vlink perceive perception.source.type=replay_lerobot perception.source.root=runs/rec \
        out=runs/replay score_methods=[sphere,kmeans,bbox_center]
    vlink perceive perception.source.type=replay_dataset perception.source.split=data/t/test \
        out=runs/replay_split
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import ClassVar

import numpy as np
from pydantic import Field, model_validator
from tqdm import tqdm

from vlink.config import Config
from vlink.errors import ConfigError
from vlink.io import ensure_writable_dir, write_text
from vlink.jobs import job_parser, print_summary, resolve_config
from vlink.localizer.registry import MethodName
from vlink.runtime.config import TransportConfig
from vlink.runtime.perception import DetectorPerception, RuntimePerceptionConfig
from vlink.runtime.protocol import HEADER, EstimateMsg, SceneMsg
from vlink.runtime.replay import FrameEstimates
from vlink.runtime.sources import Frame
from vlink.runtime.transport import EstimateServer
from vlink.runtime.viewer import FLAG_HELP, RerunView, ViewerSpec, open_view, parse_viewer

DEFAULT_CONFIG = "configs/runtime/perceive.yaml"


class PerceiveConfig(Config):
    """``vlink perceive``: the perception pipeline, where to serve, when to stop."""

    perception: RuntimePerceptionConfig = RuntimePerceptionConfig()
    transport: TransportConfig = TransportConfig()
    max_frames: int | None = Field(None, ge=1)
    idle_exit_s: float | None = Field(None, gt=0)
    seed: int = Field(0, ge=0)
    progress: bool = True
    #: where a replay writes estimates.jsonl and summary.json (a replay source only)
    out: str | None = None
    #: a recording replayed: also score these localisation methods on the detector's boxes
    #: against the simulator's truth (summary.json's ``methods``)
    score_methods: tuple[MethodName, ...] = ()
    #: keys of the sections that this job does not read, and refuses where given (``vlink
    #: config perceive`` leaves them out)
    unread_keys: ClassVar[frozenset[str]] = frozenset({"perception.transport"})

    @model_validator(mode="after")
    def _one_address(self) -> PerceiveConfig:
        if "transport" in self.perception.model_fields_set:
            raise ConfigError(
                "perception.transport is where a controller looks for vlink perceive; "
                "vlink perceive serves on transport (e.g. transport.port=6001)"
            )
        return self


def garbage(rng: np.random.Generator) -> bytes:
    """One of four kinds of bad bytes a broken peer might send."""
    kind = int(rng.integers(4))
    if kind == 0:
        return rng.bytes(int(rng.integers(1, 64)))
    if kind == 1:
        return HEADER.pack(200) + b'{"v": 1, "type": "estimate"'  # truncated frame
    if kind == 2:
        body = b'{"v": 1, "type": "estimate", "seq": "x", "obstacles": [NaN]}'
        return HEADER.pack(len(body)) + body
    return HEADER.pack(0xFFFFFFF0)  # a huge length


def serve(
    cfg: PerceiveConfig,
    server: EstimateServer,
    perception: DetectorPerception,
    rng: np.random.Generator,
    stop: threading.Event | None = None,
    on_frame: Callable[[EstimateMsg], None] | None = None,
    view: RerunView | None = None,
) -> dict[str, float]:
    """The serving loop: scene in, estimate (or a fault) out. Returns its counters.

    ``view``: each analysed frame, with its estimates, goes to that rerun view too.

    With ``perception.pipelined`` the frame is rendered here and detected, localised,
    tracked and sent by a worker thread, so frame k+1 renders while frame k is detected;
    frames are finished and sent in order. Drops draw from ``rng``, garbage from a stream
    split off it, so both are the same whatever the timing.
    """
    stop = stop or threading.Event()
    f = cfg.perception.faults
    counts = {"frames": 0, "dropped": 0, "garbage": 0, "episodes": 0}
    episode, last_stamp, seq = None, -np.inf, 0
    garbage_rng = np.random.default_rng(int(rng.integers(2**63)))
    pool = ThreadPoolExecutor(1, "vlink-perceive") if cfg.perception.pipelined else None
    pending: list[Future] = []

    def finish(
        scene: SceneMsg, seq: int, episode: int | None, frame: Frame, t_read: float, t0: float
    ) -> None:
        obstacles = perception.analyse_frame(frame, t_read)
        spent = time.perf_counter() - t0
        msg = EstimateMsg(seq, scene.stamp_s + spent, scene.stamp_s, tuple(obstacles), episode)
        if garbage_rng.random() < f.garbage_frac:
            server.send_raw(garbage(garbage_rng))
            counts["garbage"] += 1
        else:
            server.publish(msg)
        if on_frame is not None:
            on_frame(msg)
        if view is not None:
            view.frame(scene.stamp_s, frame.rgb, frame.depth_m, list(obstacles))

    def drain() -> None:
        while pending:
            pending.pop(0).result()

    idle_since = time.monotonic()
    try:
        while not stop.is_set():
            if cfg.max_frames is not None and counts["frames"] >= cfg.max_frames:
                break
            scene = server.next_scene(0.05)
            if scene is None:
                if cfg.idle_exit_s is not None and time.monotonic() - idle_since > cfg.idle_exit_s:
                    break
                continue
            idle_since = time.monotonic()
            if scene.episode != episode or scene.stamp_s < last_stamp:
                drain()  # the worker is done with the last episode's frames
                perception.reset()
                episode = scene.episode
                counts["episodes"] += 1
            last_stamp = scene.stamp_s
            counts["frames"] += 1
            if rng.random() < f.drop_frac:
                counts["dropped"] += 1
                continue
            t0 = time.perf_counter()
            frame, t_read = perception.read_frame(scene.stamp_s, scene.q, list(scene.balls))
            if pool is None:
                finish(scene, seq, episode, frame, t_read, t0)
            else:
                pending.append(pool.submit(finish, scene, seq, episode, frame, t_read, t0))
                # collect finished frames (raising what the worker raised); at most two in
                # flight, so a slow worker slows the renderer instead of queueing frames
                while pending and (pending[0].done() or len(pending) > 2):
                    pending.pop(0).result()
            seq += 1
    finally:
        drain()
        if pool is not None:
            pool.shutdown()
    return counts


def replay(cfg: PerceiveConfig) -> dict[str, object]:
    """Perceive every frame of ``cfg.perception.source`` (a replay or a camera) and write
    ``out/estimates.jsonl`` and ``out/summary.json`` (module docstring); the summary."""
    from vlink.runtime.replay import perceive_source

    if cfg.out is None:
        raise ConfigError("a replay needs out=DIR: where its estimates.jsonl goes")
    out = ensure_writable_dir(cfg.out)
    perception = DetectorPerception(cfg.perception, np.random.default_rng(cfg.seed))
    bar = tqdm(total=cfg.max_frames, unit="frame", disable=not cfg.progress, desc="perceive")
    lines: list[str] = []

    def row(frame: Frame, fe: FrameEstimates) -> None:
        obstacles = [
            {"center": list(o.center), "radius": o.radius, "sigma": o.sigma,
             "class_name": o.class_name, "track_id": o.track_id, "last_seen_s": o.last_seen_s,
             "velocity": list(o.velocity)}
            for o in fe.obstacles
        ]  # fmt: skip
        lines.append(json.dumps({"episode": fe.episode, "stamp_s": fe.stamp_s,
                                 "obstacles": obstacles}))  # fmt: skip
        bar.update(1)

    try:
        res = perceive_source(perception, row, cfg.max_frames)
    finally:
        bar.close()
        perception.close()
    write_text(out / "estimates.jsonl", "\n".join(lines) + ("\n" if lines else ""))
    summary: dict[str, object] = {"source": cfg.perception.source.type, **res.summary()}
    if cfg.score_methods:
        from vlink.runtime.recording_eval import score_recording

        scorer = DetectorPerception(cfg.perception, np.random.default_rng(cfg.seed))
        try:
            summary["methods"] = score_recording(scorer, cfg.score_methods, cfg.max_frames)
        finally:
            scorer.close()
    write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    return summary


def run(
    cfg: PerceiveConfig,
    stop: threading.Event | None = None,
    ready: Callable[[int], None] | None = None,
    viewer: ViewerSpec | None = None,
) -> dict[str, object]:
    """Serve estimates (module docstring); ``ready(port)`` is called once listening;
    ``viewer``: every analysed frame and its estimates go to that rerun view."""
    rng = np.random.default_rng(cfg.seed)
    view = open_view(viewer, "vlink perceive")
    perception = DetectorPerception(cfg.perception, rng)
    tc = cfg.transport
    server = EstimateServer(tc.host, tc.port)
    print(f"vlink perceive: serving on {tc.host}:{server.port}", flush=True)
    if ready is not None:
        ready(server.port)
    bar = tqdm(total=cfg.max_frames, unit="frame", disable=not cfg.progress, desc="perceive")
    try:
        counts = serve(cfg, server, perception, rng, stop, lambda m: bar.update(1), view)
    except KeyboardInterrupt:
        counts = {"frames": perception.stats.frames}
    finally:
        bar.close()
        server.close()
        perception.close()
        if view is not None:
            view.close()
    timings = {
        f"{k}_ms_median": 1e3 * float(np.median(v)) for k, v in perception.stats.timings.items()
    }
    return {**counts, **timings, "port": server.port}


def main(argv: list[str] | None = None) -> int:
    parser = job_parser("perceive", __doc__, DEFAULT_CONFIG)
    parser.add_argument("--viewer", metavar="rerun[:FILE.rrd]", help=FLAG_HELP)
    args = parser.parse_args(argv)
    cfg = resolve_config(PerceiveConfig, args)
    if cfg.perception.source.type != "kinect_sim":
        summary = replay(cfg)
        out = Path(str(cfg.out))
        files = {"estimates": out / "estimates.jsonl", "summary": out / "summary.json"}
        print_summary("vlink perceive", files, summary)
        return 0
    viewer = parse_viewer(args.viewer)
    out = run(cfg, viewer=viewer)
    files = {"rerun recording": viewer.path} if viewer is not None and viewer.path else {}
    print_summary("vlink perceive", files, out)
    return 0
