"""Record teleoperation episodes as a LeRobotDataset (format v3, lerobot 0.4.x).

One dataset frame per Kinect frame (``fps`` = the camera rate). Features (shapes per frame):

=============================  ===========  =========================================
key                            dtype/shape  content
=============================  ===========  =========================================
``observation.images.kinect``  image H W 3  colour registered to depth, uint8 RGB
``observation.depth``          float32 H W  depth [m], 0 = invalid (image features
                                            must have 3 channels, so depth is an array)
``observation.state``          float32 m    joint angles q [rad]
``observation.obstacles``      float32 N 6  per obstacle ``x y z`` (world) [m], radius
                                            [m], sigma [m], valid (1/0); N fixed
``observation.stamp``          float32 1    episode time [s] the frame was taken at
``action``                     float32 m    joint velocity command q̇ [rad/s], the
                                            shared controller's output to the arm
``master.twist``               float32 6    master twist ẋ_M (v [m/s], ω [rad/s]), the
                                            operator's command before eq. (1) / (5)
``feedback.force``             float32 3    force fed back to the master F_m [N]
``shared.active``              bool 1       virtual chain active (eq. 5 vs eq. 1)
``observation.camera.K``       float64 3 3  the depth image's intrinsics (pixel indices)
``observation.camera.          float64 4 4  the camera's pose in the world
T_world_cam``
``observation.stamp_s``        float64 1    the frame's time [s], unrounded
``truth.obstacles``            float64 N 5  the simulator's true obstacles when the frame
                                            was taken: ``x y z`` (world) [m], radius [m],
                                            valid (1/0)
=============================  ===========  =========================================

The last four are what a replay reads (``replay_lerobot``,
:mod:`vlink.runtime.sources.replay_lerobot`): the frame as the perception analysed it
(depth exactly, K and pose and stamp in float64), so ``vlink perceive`` on the recording
gives the live run's estimates, and ``vlink eval-loc --recording`` scores them against the
truth.

These are LeRobot's conventions: its ``dataset_to_policy_features`` reads
``observation.images.*`` as the cameras, ``observation.*`` as state, and ``action`` as the
one action a policy outputs; ``master.*``, ``feedback.*`` and ``shared.*`` are kept beside
them and read by no policy.

plus the task text of each frame (lerobot's ``task``). LeRobot's own ``timestamp`` is
``frame_index / fps``: where frames were lost (``faults.drop_frac`` writes no row) it runs
behind the time the frames after the loss were taken, and ``observation.stamp`` is the time
axis to use; without losses the two agree (to float32). Read back offline with
:func:`load_dataset` (``LeRobotDataset(repo_id, root=DIR)`` with ``HF_HUB_OFFLINE=1``).
Images are stored as PNG (``use_videos=False``): decoding needs no FFmpeg.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from vlink.errors import ConfigError, DataError, InputError
from vlink.io import check_can_create
from vlink.runtime.sources.replay_lerobot import KEYS

REPO_ID = "vlink/teleop"


def _offline() -> None:
    # huggingface_hub reads these once at import: set them before lerobot is imported.
    os.environ["HF_HUB_OFFLINE"] = "1"
    os.environ.setdefault("HF_DATASETS_OFFLINE", "1")


def features(
    image_hw: tuple[int, int] = (424, 512), n_joints: int = 7, max_obstacles: int = 4
) -> dict[str, dict[str, Any]]:
    """The LeRobot feature spec of a vlink episode (see the module's table)."""
    H, W = image_hw
    f32 = "float32"
    return {
        "observation.images.kinect": {
            "dtype": "image",
            "shape": (H, W, 3),
            "names": ["height", "width", "channels"],
        },
        "observation.depth": {"dtype": f32, "shape": (H, W), "names": ["height", "width"]},
        "observation.state": {
            "dtype": f32,
            "shape": (n_joints,),
            "names": [f"q{i + 1}" for i in range(n_joints)],
        },
        "observation.obstacles": {
            "dtype": f32,
            "shape": (max_obstacles, 6),
            "names": ["obstacle", "x_y_z_radius_sigma_valid"],
        },
        "observation.stamp": {"dtype": f32, "shape": (1,), "names": ["t_s"]},
        "action": {
            "dtype": f32,
            "shape": (n_joints,),
            "names": [f"qd{i + 1}" for i in range(n_joints)],
        },
        "master.twist": {
            "dtype": f32,
            "shape": (6,),
            "names": ["vx", "vy", "vz", "wx", "wy", "wz"],
        },
        "feedback.force": {"dtype": f32, "shape": (3,), "names": ["fx", "fy", "fz"]},
        "shared.active": {"dtype": "bool", "shape": (1,), "names": None},
        KEYS["K"]: {"dtype": "float64", "shape": (3, 3), "names": ["row", "col"]},
        KEYS["T_world_cam"]: {"dtype": "float64", "shape": (4, 4), "names": ["row", "col"]},
        KEYS["stamp"]: {"dtype": "float64", "shape": (1,), "names": ["t_s"]},
        KEYS["truth"]: {
            "dtype": "float64",
            "shape": (max_obstacles, 5),
            "names": ["obstacle", "x_y_z_radius_valid"],
        },
    }


def truth_rows(balls: list[tuple[np.ndarray, float]], max_obstacles: int) -> np.ndarray:
    """(max_obstacles, 5) float64 rows ``x y z radius valid`` of the true obstacles
    ``(center_world, radius)``; those beyond ``max_obstacles`` are dropped."""
    rows = np.zeros((max_obstacles, 5), dtype=np.float64)
    for i, (c, r) in enumerate(balls[:max_obstacles]):
        rows[i, :3], rows[i, 3], rows[i, 4] = c, r, 1.0
    return rows


def obstacle_rows(
    obstacles: list[tuple[np.ndarray, float, float]], max_obstacles: int
) -> np.ndarray:
    """(max_obstacles, 6) rows ``x y z radius sigma valid`` from ``(center, radius, sigma)``.

    Obstacles beyond ``max_obstacles`` are dropped (nearest first is the caller's order).
    """
    rows = np.zeros((max_obstacles, 6), dtype=np.float32)
    for i, (c, r, s) in enumerate(obstacles[:max_obstacles]):
        rows[i, :3], rows[i, 3], rows[i, 4], rows[i, 5] = c, r, s, 1.0
    return rows


def check_record_root(
    root: str | os.PathLike[str], study_out: str | os.PathLike[str] | None = None
) -> Path:
    """``root`` as a Path, or DataError where it exists and is not an empty folder, where
    its parent folder cannot be made or written, or where it is ``study_out`` or holds it
    (the study's own outputs would fill it first)."""
    root = Path(root)
    if root.exists() and not root.is_dir():
        raise DataError(f"record folder {str(root)!r} is a file, not a folder")
    if root.exists() and any(root.iterdir()):
        raise DataError(f"record folder {str(root)!r} exists and is not empty")
    if study_out is not None:
        out = Path(study_out).resolve()
        if out == root.resolve() or out.is_relative_to(root.resolve()):
            raise DataError(
                f"record folder {str(root)!r} holds the study's --out {str(study_out)!r}, "
                "whose files would fill it first: give the recording its own folder"
            )
    check_can_create(root)
    return root


def check_recording(
    cfg, root: str | os.PathLike[str], study_out: str | os.PathLike[str] | None = None
) -> int:
    """The recording's fps, after checking ``root`` (:func:`check_record_root`) and that
    the perception rate is a whole number of frames per second, at least 1 (LeRobotDataset's
    ``fps``); called before a study runs, so a bad ``--record`` fails before any work."""
    from vlink.runtime.perception import runtime_config

    check_record_root(root, study_out)
    rate = runtime_config(cfg.perception).rate_hz
    if rate < 1 or rate != round(rate):
        raise ConfigError(
            f"perception rate_hz={rate:g}: a recording needs a whole number of frames per "
            "second, at least 1 (LeRobotDataset's fps)"
        )
    return round(rate)


class EpisodeRecorder:
    """Append frames, close episodes, finalise: a LeRobotDataset under ``root``.

    Args:
        root: dataset folder; must not exist yet (or be empty).
        fps: frames per second of the recording (the camera rate).
        image_hw, n_joints, max_obstacles: fixed shapes of the features.
        repo_id: the dataset's name in its metadata (nothing is uploaded).
    """

    def __init__(
        self,
        root: str | os.PathLike[str],
        fps: int = 30,
        *,
        image_hw: tuple[int, int] = (424, 512),
        n_joints: int = 7,
        max_obstacles: int = 4,
        repo_id: str = REPO_ID,
    ) -> None:
        root = check_record_root(root)
        if root.exists():
            root.rmdir()  # lerobot creates it itself and refuses an existing one
        root.parent.mkdir(parents=True, exist_ok=True)
        _offline()
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        self.root, self.fps, self.max_obstacles = root, fps, max_obstacles
        self.image_hw, self.n_joints = tuple(image_hw), n_joints
        self._ds = LeRobotDataset.create(
            repo_id,
            fps,
            features=features(image_hw, n_joints, max_obstacles),
            root=root,
            robot_type="kuka_iiwa_r820",
            use_videos=False,
        )
        self.n_episodes = 0
        self.n_frames = 0
        self._in_episode = 0
        self._closed = False

    def add(
        self,
        *,
        rgb: np.ndarray,
        depth_m: np.ndarray,
        q: np.ndarray,
        master_twist: np.ndarray,
        qdot_cmd: np.ndarray,
        obstacles: np.ndarray,
        force: np.ndarray,
        active: bool,
        task: str,
        stamp_s: float,
        K: np.ndarray | None = None,
        T_world_cam: np.ndarray | None = None,
        truth: np.ndarray | None = None,
    ) -> None:
        """Append one frame taken at episode time ``stamp_s`` [s]; ``obstacles`` as from
        :func:`obstacle_rows`, ``truth`` from :func:`truth_rows` (None: none known). Without
        ``K`` and ``T_world_cam`` the camera is written as NaN, and a replay refuses the
        frame (it cannot place what it sees)."""
        H, W = self.image_hw
        if rgb.shape != (H, W, 3) or depth_m.shape != (H, W):
            raise InputError(f"rgb {rgb.shape} / depth {depth_m.shape} do not match {(H, W)}")
        if stamp_s is None or not np.isfinite(stamp_s):
            raise InputError(f"frame stamp {stamp_s!r} is not a finite time in seconds")
        f32 = np.float32
        self._ds.add_frame(
            {
                "observation.images.kinect": np.ascontiguousarray(rgb, dtype=np.uint8),
                "observation.depth": np.nan_to_num(depth_m.astype(f32), nan=0.0),
                "observation.state": np.asarray(q, dtype=f32).reshape(self.n_joints),
                "observation.obstacles": np.asarray(obstacles, dtype=f32).reshape(
                    self.max_obstacles, 6
                ),
                "action": np.asarray(qdot_cmd, dtype=f32).reshape(self.n_joints),
                "master.twist": np.asarray(master_twist, dtype=f32).reshape(6),
                "feedback.force": np.asarray(force, dtype=f32).reshape(3),
                "shared.active": np.array([bool(active)]),
                "observation.stamp": np.array([stamp_s], dtype=f32),
                KEYS["K"]: _matrix(K, 3),
                KEYS["T_world_cam"]: _matrix(T_world_cam, 4),
                KEYS["stamp"]: np.array([stamp_s], dtype=np.float64),
                KEYS["truth"]: np.zeros((self.max_obstacles, 5))
                if truth is None
                else np.asarray(truth, dtype=np.float64).reshape(self.max_obstacles, 5),
                "task": task,
            }
        )
        self._in_episode += 1

    def end_episode(self) -> None:
        """Write the frames added since the last call as one episode (none: nothing)."""
        if self._in_episode == 0:
            return
        with warnings.catch_warnings():  # lerobot's stats cast the bool feature to uint8,
            # and datasets takes float() of each (1,)-shaped float value (the stamp) it encodes
            warnings.filterwarnings("ignore", "Converting input from bool", RuntimeWarning)
            warnings.filterwarnings("ignore", "Conversion of an array", DeprecationWarning)
            self._ds.save_episode()
        self.n_episodes += 1
        self.n_frames += self._in_episode
        self._in_episode = 0

    def discard_episode(self) -> None:
        """Drop the frames added since the last :meth:`end_episode` (an episode that failed
        part-way is not saved as if it had ended)."""
        if self._in_episode:
            self._ds.clear_episode_buffer()
            self._in_episode = 0

    def close(self) -> None:
        """Save a pending episode and finalise the parquet files (idempotent)."""
        if self._closed:
            return
        self.end_episode()
        self._ds.finalize()
        self._closed = True

    def __enter__(self) -> EpisodeRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _matrix(a: np.ndarray | None, n: int) -> np.ndarray:
    if a is None:
        return np.full((n, n), np.nan)
    return np.asarray(a, dtype=np.float64).reshape(n, n)


def load_dataset(root: str | os.PathLike[str], repo_id: str = REPO_ID) -> Any:
    """Open a recorded dataset offline: a ``LeRobotDataset`` (nothing reaches the network)."""
    root = Path(root)
    if not (root / "meta" / "info.json").is_file():
        raise DataError(f"{str(root)!r} is not a recorded LeRobot dataset (no meta/info.json)")
    _offline()
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(repo_id, root=root, video_backend="pyav")


class StepRecorder:
    """Glue between a teleoperation episode and :class:`EpisodeRecorder`.

    It wraps the episode's :class:`~vlink.runtime.perception.DetectorPerception` (so it sees
    every Kinect frame: colour, depth, the estimates) and takes the controller's step
    through :meth:`on_step` (``run_episode(..., on_step=rec.on_step)``). One dataset frame
    is written per Kinect frame, with the controller's values of the first control step
    at or after that frame (the master twist, q̇, the force, the active flag).

    Args:
        recorder: the dataset writer.
        perception: the detector perception (its ``record_full_noise`` is switched on, so
            the recorded depth carries full-frame Kinect noise).
        task: the task text of the episode's frames (e.g. ``"reach the red ball"``).
    """

    def __init__(self, recorder: EpisodeRecorder, perception: Any, task: str) -> None:
        self.rec, self.perception, self.task = recorder, perception, task
        perception.record_full_noise = True
        self._frames_seen = 0
        self._estimates: list[Any] = []
        #: the new frame and the true obstacles when it was taken, until the next step
        self._pending: tuple[Any, np.ndarray] | None = None

    # -- the ObstaclePerception protocol, passed through ----------------------------------
    def reset(self) -> None:
        self.perception.reset()
        self._frames_seen = self.perception.stats.frames
        self._pending = None

    def estimates(self, t: float, world: Any) -> list[Any]:
        est = self.perception.estimates(t, world)
        if self.perception.stats.frames != self._frames_seen:  # a new Kinect frame
            self._frames_seen = self.perception.stats.frames
            truth = [(b.center_world, b.radius) for b in world.obstacles]
            self._pending = (self.perception.last_frame, truth_rows(truth, self.rec.max_obstacles))
        self._estimates = est
        return est

    @property
    def delivered(self) -> bool:
        """Whether the wrapped perception has reported this episode."""
        return bool(getattr(self.perception, "delivered", True))

    def figures(self) -> Any:
        """The wrapped perception's episode figures."""
        return self.perception.figures()

    # -- the controller's side ------------------------------------------------------------
    def on_step(self, t: float, q: np.ndarray, xdot_master: np.ndarray, res: Any) -> None:
        """Called by the episode loop after each control step."""
        if self._pending is None:
            return
        frame, truth = self._pending
        self._pending = None
        rows = obstacle_rows(
            [(e.center_world, e.radius or 0.0, e.sigma_m) for e in self._estimates],
            self.rec.max_obstacles,
        )
        self.rec.add(
            rgb=frame.rgb,
            depth_m=frame.depth_m,
            q=q,
            master_twist=np.asarray(xdot_master, dtype=np.float64).reshape(-1)[:6]
            if np.size(xdot_master) >= 6
            else np.concatenate([np.asarray(xdot_master, dtype=np.float64), np.zeros(3)]),
            qdot_cmd=res.qdot,
            obstacles=rows,
            force=res.force,
            active=res.mode == "shared",
            task=self.task,
            stamp_s=frame.stamp_s,
            K=frame.K,
            T_world_cam=frame.T_world_cam,
            truth=truth,
        )

    def end_episode(self) -> None:
        self.rec.end_episode()


def record_episodes(
    cfg: Any,
    root: str | os.PathLike[str],
    episodes: int,
    operator: str = "direct",
    avoidance: bool = True,
    seed: int = 0,
) -> EpisodeRecorder:
    """Run ``episodes`` teleoperation episodes with the detector perception and record them.

    ``cfg`` is a :class:`~vlink.controller.config.TeleopConfig`; episode ``i`` uses the
    scene and noise streams of :func:`vlink.study.experiment.episode_rng` (the same
    scenes as ``vlink run`` with that seed); the controller's per-step callback
    ``run_episode(..., on_step=...)`` feeds the recorder.
    """
    from vlink.controller.kinematics import ArmModel
    from vlink.runtime.perception import DetectorPerception, runtime_config
    from vlink.study.episode import run_episode
    from vlink.study.experiment import episode_rng
    from vlink.study.scene import draw_scene
    from vlink.study.sim import SimWorld

    rc = runtime_config(cfg.perception)
    rec = EpisodeRecorder(root, fps=check_recording(cfg, root))
    arm = ArmModel(cfg.arm.tool_offset, tool_radius=cfg.arm.tool_radius_m)
    world = SimWorld(cfg.arm.tool_offset, cfg.arm.tool_radius_m)
    try:
        for i in range(episodes):
            scene = draw_scene(cfg, episode_rng(seed, i, 0), i, arm)
            perc = DetectorPerception(rc, episode_rng(seed, i, 2))
            step = StepRecorder(rec, perc, f"reach the {scene.goal_name.replace('_', ' ')}")
            try:
                run_episode(
                    cfg, scene, operator, avoidance, step, "detector", episode_rng(seed, i, 1),
                    world, arm, seed, on_step=step.on_step,
                )  # fmt: skip
            except BaseException:
                rec.discard_episode()  # the episodes before it are kept
                raise
            step.end_episode()
    finally:
        world.close()
        rec.close()
    return rec
