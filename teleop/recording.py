"""The live session's LeRobotDataset: one episode per trial, one frame per Kinect frame.

:class:`LiveRecorder` wraps the study's :class:`vlink.study.recorder.EpisodeRecorder`: the
``kinect`` worker returns the colour and depth it rendered (``record`` in its request, while a
trial runs); each becomes a frame with the loop's latest state (joints, master twist, joint
command, the obstacle estimates, eq. (6)'s force, whether the avoidance was active), the
camera's ``K`` and ``T_world_cam``, the true obstacles and the trial's time stamp. A trial
that ends is saved as an episode (:meth:`end_trial`); a trial reset before it ended is too,
its outcome in the trials table. Frames come from a worker's thread and trials end on the
loop's: a lock orders them.
"""

from __future__ import annotations

import os
import threading
from typing import Any

import numpy as np

from vlink.study.recorder import EpisodeRecorder, obstacle_rows, truth_rows

#: obstacle rows kept per frame
MAX_OBSTACLES = 4


class LiveRecorder:
    """A LeRobotDataset under ``root`` (new or empty) of frames ``image_hw`` (H, W) at
    ``fps``; see the module docstring."""

    def __init__(self, root: str | os.PathLike[str], image_hw: tuple[int, int], fps: int) -> None:
        self._lock = threading.Lock()
        self.rec = EpisodeRecorder(root, fps, image_hw=image_hw, max_obstacles=MAX_OBSTACLES)

    @property
    def n_frames(self) -> int:
        return self.rec.n_frames + self.rec._in_episode

    def add(self, frame: dict[str, Any], last: dict[str, Any], balls: list, task: str) -> None:
        """One Kinect frame (``rgb``, ``depth``, ``K``, ``T_world_cam``, ``t``) with the loop's
        ``last`` state and the true obstacles ``balls`` ((centre, radius) each)."""
        res = last.get("res")
        if res is None:
            return
        ests = last.get("ests") or []
        rows = obstacle_rows(
            [(e.center_world, e.radius or 0.0, e.sigma_m) for e in ests], MAX_OBSTACLES
        )
        with self._lock:
            self.rec.add(
                rgb=frame["rgb"], depth_m=frame["depth"], q=last["q"], master_twist=res.twist,
                qdot_cmd=res.qdot, obstacles=rows, force=res.force,
                active=res.mode == "shared", task=task, stamp_s=float(frame["t"]),
                K=np.asarray(frame["K"]), T_world_cam=np.asarray(frame["T_world_cam"]),
                truth=truth_rows(balls, MAX_OBSTACLES),
            )  # fmt: skip

    def end_trial(self) -> None:
        with self._lock:
            self.rec.end_episode()

    def close(self) -> None:
        with self._lock:
            self.rec.close()
