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
==============================================  =========================================

rerun is imported on first use: a job without ``--viewer`` never loads it.
"""

from __future__ import annotations

import os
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
        if spec.path is not None:
            spec.path.parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(os.fspath(spec.path))
        else:
            self.rec.spawn()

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
