"""The rendering workers: the Kinect with the detector, and the screens, each a process.

pybullet renders and the detector runs while holding Python's lock for whole frames, so
neither may share a process with the 500 Hz loop. Two worker processes (``spawn``: EGL
does not survive a fork, :mod:`vlink.data.render`) each own a pybullet client with the
workspace of :mod:`vlink.data.scene`:

- ``kinect`` (the detector process): per request, renders the Kinect v2 colour and depth
  (512x424, nominal mount, no shadows), and with ``perception: detector`` runs the
  runtime's pipeline on it (detect, localise, track: :class:`vlink.runtime.pipeline.
  PerceptionPipeline`, the depth noise in the boxes); replies with the obstacle tracks,
  the boxes, and, at the screens' rate, the colour view scaled to ``screens.kinect_size``
  with the boxes drawn, as JPEG. With the oracle it draws the oracle's balls' outlines
  instead (labelled so). A reply echoes the request's ``epoch`` and counts the ``frames``
  the tracker has seen since its last reset: before ``confirm_hits`` of them no track can
  be confirmed, so its empty list is no news (:class:`vlink.teleop.session.LivePerception`).
- ``screens``: renders the two hand-eye cameras (:mod:`vlink.teleop.cameras`) and, when
  asked, the experimenter's orbit view; replies with their JPEGs.

Requests and replies are plain dicts over a ``multiprocessing`` pipe (keys in
:func:`request`). Screen ids in replies: :data:`SCREENS`.
"""

from __future__ import annotations

import contextlib
import time
from typing import Any

import numpy as np

#: the workers' niceness above the session's (the control loop's) process
WORKER_NICE = 5

#: screen id -> name (the page's element ids)
SCREENS = {0: "kinect", 1: "hand_left", 2: "hand_right", 3: "experimenter"}


def request(
    seq: int,
    t: float,
    q: np.ndarray,
    balls: list[tuple[str, list[float], float]],
    p_tool: np.ndarray,
    R_tool: np.ndarray,
    input_seq: int = 0,
    orbit: tuple[float, float, float] = (0.6, 0.5, 2.2),
    experimenter: bool = False,
    reset: bool = False,
    record: bool = False,
    epoch: int = 0,
) -> dict[str, Any]:
    """One render request: the world at loop time ``t`` [s] (joints ``q`` (7,) [rad], balls
    as (class name, centre [m], radius [m]), tool pose), the latest input's sequence number
    (carried to the screens, for the input-to-screen latency), the orbit (yaw, pitch [rad],
    distance [m]); ``reset``: a new trial (the tracker forgets); ``record``: reply with the
    full Kinect colour and depth too; ``epoch``: the session's perception epoch, echoed in
    the reply (a reply of an older epoch is no news of this trial)."""
    return {
        "seq": seq, "t": float(t), "q": [float(x) for x in q], "balls": balls,
        "p_tool": [float(x) for x in p_tool], "R_tool": np.asarray(R_tool).tolist(),
        "input_seq": int(input_seq), "orbit": orbit, "experimenter": experimenter,
        "reset": reset, "record": record, "epoch": int(epoch),
    }  # fmt: skip


def jpeg(rgb: np.ndarray, quality: int) -> bytes:
    """``rgb`` (H, W, 3) uint8 as JPEG bytes."""
    import cv2

    ok, buf = cv2.imencode(".jpg", rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()


def _ball_msgs(balls: list) -> list:
    from vlink.runtime.protocol import BallMsg

    return [BallMsg(n, tuple(c), float(r)) for n, c, r in balls]


class KinectWorker:
    """The ``kinect`` role (module docstring)."""

    def __init__(self, cfg: Any) -> None:
        from vlink.data.render import KinectCamera
        from vlink.geometry import intrinsics
        from vlink.runtime.scene_view import SceneView
        from vlink.runtime.sources.kinect_sim import KinectSimSource

        self.cfg = cfg
        self.detector = cfg.sim.perception_kind == "detector"
        camera = None
        if not self.detector:  # only shown: rendered at the screen's size, K scaled to it
            W, H = cfg.screens.kinect_size
            full = KinectCamera.kinect_v2()
            sx, sy = W / full.width, H / full.height
            K = full.K
            camera = KinectCamera(
                intrinsics(K[0, 0] * sx, K[1, 1] * sy, (K[0, 2] + 0.5) * sx - 0.5,
                           (K[1, 2] + 0.5) * sy - 0.5), W, H)  # fmt: skip
        self.view = SceneView(
            cfg.screens.renderer, camera=camera, depth_noise=self.detector, shadows=False
        )
        self.pipeline = None
        self.rng = np.random.default_rng(cfg.sim.seed)
        # the detector reads the Kinect through the frame-source seam, as the study does
        self.source = KinectSimSource(self.view, self.rng)
        if self.detector:
            from vlink.runtime.config import runtime_config
            from vlink.runtime.perception import load_detector
            from vlink.runtime.pipeline import PerceptionPipeline

            rc = runtime_config(cfg.sim.perception)
            self.rc = rc
            self.pipeline = PerceptionPipeline(load_detector(rc), rc, self.rng)
        self.T = self.view.T_world_cam
        self.T_cam_world = np.linalg.inv(self.T)
        # the Kinect screen is drawn at the screens' rate, not the detector's
        rate = cfg.sim.perception.rate_hz if self.detector else cfg.screens.rate_hz
        self.show_every = max(round(rate / cfg.screens.rate_hz), 1)
        self._n = 0
        #: frames the tracker has seen since its last reset (a reply's ``frames``)
        self._frames = 0

    def handle(self, req: dict) -> dict:
        import cv2

        from vlink.runtime.tracking import sees_through

        t0 = time.perf_counter()
        if req["reset"] and self.pipeline is not None:
            self.pipeline.reset()
            self._frames = 0
        stamp = req["t"]
        self.source.show(stamp, req["q"], _ball_msgs(req["balls"]))
        frame = self.source.read()
        rgb, depth, K = frame.rgb, frame.depth_m, frame.K
        t1 = time.perf_counter()
        boxes: list[tuple[list[float], str, float]] = []
        obstacles = []
        if self.pipeline is not None:

            def free(c: np.ndarray, r: float) -> bool:
                return sees_through(depth, K, self.T_cam_world, c)

            dets, _ = self.pipeline.detect(frame)
            noisy = self.source.finish(frame, [d.box_xyxy for d in dets])
            res = self.pipeline.update(noisy, dets, free)
            boxes = [(d.box_xyxy.tolist(), d.class_name, float(d.score)) for d in res.detections]
            obstacles = self.pipeline.obstacles(stamp)
            self._frames += 1
        else:
            from vlink.teleop.cameras import sphere_box

            size = (self.view.camera.width, self.view.camera.height)
            for name, c, r in req["balls"]:
                if name == "blue_ball":
                    b = sphere_box(np.asarray(c), r, K, self.T, size)
                    if b is not None:
                        boxes.append((list(b), "oracle", 1.0))
        t2 = time.perf_counter()
        self._n += 1
        out = {
            "seq": req["seq"], "t": stamp, "input_seq": req["input_seq"], "jpegs": {},
            "obstacles": obstacles, "boxes": boxes, "epoch": req.get("epoch", 0),
            "frames": self._frames, "timings": {"render": t1 - t0, "detect": t2 - t1},
        }  # fmt: skip
        if req["record"]:
            out["record"] = {"rgb": rgb, "depth": depth, "K": K, "T_world_cam": self.T,
                             "t": stamp}  # fmt: skip
        if (self._n - 1) % self.show_every:  # the detector's rate is above the screens'
            return out
        W, H = self.cfg.screens.kinect_size
        small = (
            rgb
            if rgb.shape[:2] == (H, W)
            else cv2.resize(rgb, (W, H), interpolation=cv2.INTER_AREA)
        )
        sx, sy = W / rgb.shape[1], H / rgb.shape[0]
        for (x0, y0, x1, y1), name, score in boxes:
            col = (255, 60, 60) if name in ("blue_ball", "oracle") else (240, 240, 240)
            p0, p1 = (int(x0 * sx), int(y0 * sy)), (int(x1 * sx), int(y1 * sy))
            cv2.rectangle(small, p0, p1, col, 1)
            label = "oracle" if name == "oracle" else f"{name.split('_')[0]} {score:.2f}"
            cv2.putText(small, label, (p0[0], max(p0[1] - 3, 8)), cv2.FONT_HERSHEY_PLAIN,
                        0.7, col, 1, cv2.LINE_AA)  # fmt: skip
        out["jpegs"][0] = jpeg(small, self.cfg.screens.jpeg_quality)
        out["timings"]["screen"] = time.perf_counter() - t2
        return out


class ScreensWorker:
    """The ``screens`` role (module docstring)."""

    def __init__(self, cfg: Any) -> None:
        from vlink.data.render import Light, connect
        from vlink.data.scene import build_workspace
        from vlink.teleop.cameras import pinhole

        self.cfg = cfg
        s = cfg.screens
        self.client = connect(s.renderer)
        self.workspace = build_workspace(self.client)
        self.light = Light(shadow=False)
        self.hand = pinhole(s.hand_eye_size, s.hand_eye_fov_deg)
        self.orbit_cam = pinhole(s.experimenter_size, 55.0, near=0.1)
        self._balls: list[tuple[str, float, int]] = []
        self._n = 0

    def _set_state(self, req: dict) -> None:
        from vlink.data._bullet import p
        from vlink.data.scene import add_ball, set_arm
        from vlink.data.workspace import BALL_COLORS

        cid = self.client.id
        self.client.make_current()
        set_arm(self.workspace, np.asarray(req["q"]))
        key = [(n, round(r, 6)) for n, _, r in req["balls"]]
        if key != [(n, r) for n, r, _ in self._balls]:
            for *_, body in self._balls:
                p.removeBody(body, physicsClientId=cid)
            self._balls = [
                (n, round(r, 6),
                 add_ball(self.client, np.asarray(c), r, (*BALL_COLORS.get(n, (0.5,) * 3), 1.0), 3))
                for n, c, r in req["balls"]
            ]  # fmt: skip
        for (*_, body), (_, c, _) in zip(self._balls, req["balls"], strict=True):
            p.resetBasePositionAndOrientation(body, list(c), [0, 0, 0, 1], physicsClientId=cid)

    def handle(self, req: dict) -> dict:
        from vlink.teleop.cameras import hand_eye_poses, orbit_pose

        t0 = time.perf_counter()
        self._set_state(req)
        q = self.cfg.screens.jpeg_quality
        left, right = hand_eye_poses(np.asarray(req["p_tool"]), np.asarray(req["R_tool"]))
        jpegs = {}
        for sid, T in ((1, left), (2, right)):
            rgb, _, _ = self.hand.render(self.client, T, self.light, segmentation=False)
            jpegs[sid] = jpeg(rgb, q)
        t1 = time.perf_counter()
        s = self.cfg.screens
        every = max(round(s.rate_hz / s.experimenter_rate_hz), 1) if s.experimenter_rate_hz else 0
        if req["experimenter"] and every and self._n % every == 0:
            rgb, _, _ = self.orbit_cam.render(
                self.client, orbit_pose(*req["orbit"]), self.light, segmentation=False
            )
            jpegs[3] = jpeg(rgb, q)
        self._n += 1
        return {
            "seq": req["seq"], "t": req["t"], "input_seq": req["input_seq"], "jpegs": jpegs,
            "timings": {"hand_eye": t1 - t0,
                        "experimenter": time.perf_counter() - t1 if 3 in jpegs else 0.0},
        }  # fmt: skip


def worker_main(conn: Any, role: str, cfg_json: str) -> None:
    """A worker process's body: build the role, greet, answer requests until None or EOF."""
    import os

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    # rendering yields to the control loop: on 2 cores the loop's process must win the CPU
    with contextlib.suppress(OSError):
        os.nice(WORKER_NICE)
    from vlink.teleop.config import SessionConfig

    cfg = SessionConfig.model_validate_json(cfg_json)
    try:
        worker = KinectWorker(cfg) if role == "kinect" else ScreensWorker(cfg)
    except Exception as e:  # the parent shows it as one line
        conn.send({"error": f"{type(e).__name__}: {e}"})
        return
    conn.send({"ready": os.getpid()})
    while True:
        try:
            req = conn.recv()
        except (EOFError, OSError):
            return
        if req is None:
            return
        try:
            conn.send(worker.handle(req))
        except (BrokenPipeError, OSError):  # the session is gone: nobody reads the reply
            return
