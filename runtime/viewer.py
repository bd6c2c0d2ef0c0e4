"""A view of vlink's episodes and Kinect frames in rerun (``--viewer rerun[:FILE.rrd]``).

``--viewer rerun`` spawns a rerun viewer and streams to it; ``--viewer rerun:FILE.rrd``
writes the same stream to a file, for ``rerun FILE.rrd`` later (or another machine).
Entities (world frame, metres, seconds):

==============================================  =========================================
entity                                          what
==============================================  =========================================
``kinect/rgb``, ``kinect/depth``                each frame ``vlink perceive`` served (depth
                                                in metres), on the ``frame_time`` timeline
``world/estimates``                             its obstacle estimates: centres, radii
``episodes/<condition>/<i>/tool``               the tool point of a recorded episode, on the
                                                ``episode_time`` timeline; ``.../active``:
                                                1 while the virtual chain (eq. 5) acts
``episodes/<condition>/<i>/obstacles``          the balls, moved by their velocity
``episodes/<condition>/<i>/start``, ``/goal``   static points
``teleop/tool``                                 ``vlink teleop``: the tool point of the tick
                                                last booked, on the ``session_time``
                                                timeline (seconds since the session began),
                                                at most ``screens.viewer_rate_hz``
``teleop/active``, ``teleop/force``             scalars: 1 while the virtual chain (eq. 5)
                                                acts; the damper force on the master [N]
``teleop/virtual_link``                         a segment from the tool to each active
                                                chain's virtual tip on its obstacle
                                                (``StepResult.tips``); none while free
``teleop/balls``, ``teleop/estimates``          the true balls (their colours), the believed
                                                ones (what the controller was given), each
                                                when it changes
``teleop/arm``                                  the arm's joint origins, base to tool
``kinect/rgb``, ``kinect/rgb/boxes``            ``vlink teleop``: each Kinect screen the
                                                worker sent (JPEG) and its boxes (Boxes2D),
                                                on ``session_time`` at its arrival
==============================================  =========================================

rerun is imported on first use: a job without ``--viewer`` never loads it.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vlink.errors import ConfigError

FLAG_HELP = "stream to a rerun viewer (rerun) or write it to a file (rerun:FILE.rrd)"


@dataclass(frozen=True)
class ViewerSpec:
    """Where the view goes: a spawned rerun viewer (``path`` None) or an ``.rrd`` file."""

    path: Path | None = None


def parse_viewer(text: str | None) -> ViewerSpec | None:
    """``--viewer``'s value as a :class:`ViewerSpec` (None: no viewer); ConfigError for
    anything but ``rerun`` or ``rerun:FILE.rrd``, or an ``.rrd`` file that cannot be
    written (checked before any work)."""
    if text is None:
        return None
    kind, sep, file = text.partition(":")
    if kind != "rerun" or (sep and not file):
        raise ConfigError(f"--viewer {text!r}: give rerun or rerun:FILE.rrd")
    if not sep:
        return ViewerSpec()
    path = Path(file)
    if path.suffix != ".rrd":
        raise ConfigError(f"--viewer {text!r}: rerun's recordings are .rrd files")
    from vlink.io import check_output_file

    return ViewerSpec(check_output_file(path))


class RerunView:
    """One rerun recording of a job (``app_id`` names it in the viewer)."""

    def __init__(self, spec: ViewerSpec, app_id: str) -> None:
        import rerun as rr

        self._rr = rr
        self.rec = rr.RecordingStream(app_id)
        self._teleop_last: dict[str, Any] = {}  # the balls logged last (teleop_tick)
        if spec.path is not None:
            spec.path.parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(os.fspath(spec.path))
        else:
            self.rec.spawn()
        # rerun sets its archetypes up on the first one built (most of a second): done here,
        # so no log call of a job's costs more than the next (a live loop runs beside them)
        rr.Points3D(np.zeros((1, 3), np.float32), radii=0.01, colors=[[0, 0, 0]])
        rr.LineStrips3D([np.zeros((2, 3), np.float32)])

    def frame(
        self, stamp_s: float, rgb: np.ndarray, depth_m: np.ndarray, obstacles: list[Any]
    ) -> None:
        """One Kinect frame taken at ``stamp_s`` [s]: colour (H, W, 3) uint8, depth (H, W)
        [m], and the obstacle estimates of it (``center_world`` [m], ``radius`` [m])."""
        rr, rec = self._rr, self.rec
        rec.set_time("frame_time", duration=float(stamp_s))
        rec.log("kinect/rgb", rr.Image(np.ascontiguousarray(rgb)))
        rec.log("kinect/depth", rr.DepthImage(np.nan_to_num(depth_m, nan=0.0), meter=1.0))
        centers = np.array([o.center_world for o in obstacles], np.float32).reshape(-1, 3)
        radii = np.array([o.radius or 0.0 for o in obstacles], np.float32)
        rec.log("world/estimates", rr.Points3D(centers, radii=radii))

    def episode(self, ep: Any) -> None:
        """A finished episode with a recorded ``trajectory`` (rows ``[t, x, y, z, active]``)
        and its scene (``start_xyz``, ``goal_xyz``, ``obstacles``); one without a
        trajectory is skipped."""
        if not ep.trajectory:
            return
        rr, rec = self._rr, self.rec
        cond = f"{ep.operator}_{'with' if ep.avoidance else 'without'}_avoidance"
        base = f"episodes/{cond}/{ep.index}"
        rec.log(f"{base}/start", rr.Points3D([ep.start_xyz], radii=0.01), static=True)
        rec.log(f"{base}/goal", rr.Points3D([ep.goal_xyz], radii=0.015), static=True)
        balls = list(getattr(ep, "obstacles", None) or [])
        traj = np.asarray(ep.trajectory, dtype=np.float64)  # (n, 5): t, x, y, z, active
        for t, x, y, z, active in traj:
            rec.set_time("episode_time", duration=float(t))
            rec.log(f"{base}/tool", rr.Points3D([[x, y, z]], radii=0.01))
            rec.log(f"{base}/active", rr.Scalars(float(active)))
            if balls:
                centers = [np.add(b["center"], t * np.asarray(b.get("velocity") or [0, 0, 0]))
                           for b in balls]  # fmt: skip
                radii = [b["radius"] for b in balls]
                rec.log(f"{base}/obstacles", rr.Points3D(centers, radii=radii))

    def teleop_tick(
        self,
        session_s: float,
        tool: Any,
        active: bool,
        force_n: float,
        tips: Sequence[Any],
        balls: Sequence[tuple[str, Any, float]],
        estimates: Sequence[Any],
        arm: Any = None,
    ) -> None:
        """One tick of a live session booked ``session_s`` [s] after the session began: the
        tool point (3,) [m], whether the virtual chain acts, the damper force's magnitude
        [N], the active chains' virtual tips (3,) each [m], the true balls (class name,
        centre [m], radius [m]), the believed ones (``center_world``, ``radius``), logged
        only when they differ from the last logged, and the arm's joint origins (n, 3) [m]
        (None: not logged)."""
        from vlink.data.workspace import BALL_COLORS

        rr, rec = self._rr, self.rec
        p = np.asarray(tool, np.float64)
        rec.set_time("session_time", duration=float(session_s))
        rec.log("teleop/tool", rr.Points3D([p], radii=0.01))
        rec.log("teleop/active", rr.Scalars(float(active)))
        rec.log("teleop/force", rr.Scalars(float(force_n)))
        rec.log("teleop/virtual_link", rr.LineStrips3D([[p, np.asarray(t)] for t in tips]))
        true = [(n, tuple(map(float, c)), float(r)) for n, c, r in balls]
        if true != self._teleop_last.get("balls"):  # logged when they move (latest-at holds)
            self._teleop_last["balls"] = true
            grey = (0.5, 0.5, 0.5)
            rec.log("teleop/balls", rr.Points3D(
                np.array([c for _, c, _ in true], np.float32).reshape(-1, 3),
                radii=[r for *_, r in true],
                colors=[[round(255 * x) for x in BALL_COLORS.get(n, grey)] for n, *_ in true],
            ))  # fmt: skip
        believed = [(*map(float, e.center_world), float(e.radius or 0.0)) for e in estimates]
        if believed != self._teleop_last.get("estimates"):
            self._teleop_last["estimates"] = believed
            b = np.array(believed, np.float32).reshape(-1, 4)
            rec.log("teleop/estimates", rr.Points3D(b[:, :3], radii=b[:, 3]))
        if arm is not None:
            rec.log("teleop/arm", rr.LineStrips3D([np.asarray(arm, np.float32)]))

    def kinect_screen(
        self,
        session_s: float,
        jpeg: bytes,
        boxes: Sequence[tuple[Sequence[float], str, float]],
        scale: tuple[float, float] = (1.0, 1.0),
    ) -> None:
        """A Kinect screen that arrived ``session_s`` [s] after the session began: its JPEG
        and the boxes (x0, y0, x1, y1 [px of the Kinect frame], class name, score), scaled
        by ``scale`` (sx, sy) to the screen's pixels."""
        rr, rec = self._rr, self.rec
        rec.set_time("session_time", duration=float(session_s))
        rec.log("kinect/rgb", rr.EncodedImage(contents=bytes(jpeg), media_type="image/jpeg"))
        xyxy = np.array([b for b, _, _ in boxes], np.float32).reshape(-1, 4)
        xyxy *= np.array([*scale, *scale], np.float32)
        labels = [f"{n} {s:.2f}" for _, n, s in boxes]
        boxes2d = rr.Boxes2D(array=xyxy, array_format=rr.Box2DFormat.XYXY, labels=labels)
        rec.log("kinect/rgb/boxes", boxes2d)

    def close(self) -> None:
        """Send what is buffered and end the recording (the file is complete after this)."""
        self.rec.flush()
        self.rec.disconnect()


def show_study(spec: ViewerSpec | None, episodes: list[Any], app_id: str) -> None:
    """Every episode of a study that kept its trajectory (the first few of each condition)
    into one recording of ``spec`` (None: nothing)."""
    view = open_view(spec, app_id)
    if view is None:
        return
    try:
        for ep in episodes:
            view.episode(ep)
    finally:
        view.close()


def open_view(spec: ViewerSpec | None, app_id: str) -> RerunView | None:
    """A :class:`RerunView` for ``spec`` (None: no viewer, None returned)."""
    return None if spec is None else RerunView(spec, app_id)
