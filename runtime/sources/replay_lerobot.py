"""``type: replay_lerobot``: the frames of a recording made by ``vlink run --record``.

A recording (:mod:`vlink.study.recorder`) is a LeRobotDataset (format v3) with one row per
Kinect frame. This source reads, per row, the keys below (:data:`KEYS`) and gives the
:class:`~vlink.runtime.sources.frame.Frame` the live perception analysed: the colour
(PNG, lossless), the depth (float32 [m], as analysed), the camera's K and pose (float64)
and the time the frame was taken (float64 [s], the episode's clock), so the same pipeline
on a replay gives the live run's estimates.

``episodes``: which episodes, in order (None: all). Each episode's frames come in their
order; :attr:`ReplayLeRobotSource.episode` is the episode of the frame last read and
:attr:`ReplayLeRobotSource.truth` the simulator's true obstacles when it was taken (what
``vlink eval-loc --recording`` scores against). Reading needs no network
(``HF_HUB_OFFLINE``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field

from vlink.config import Config
from vlink.runtime.sources.frame import Frame
from vlink.runtime.sources.protocol import SourceUnavailable

#: the recording's keys that a replay reads (study/recorder.py writes them)
KEYS = {
    "rgb": "observation.images.kinect",
    "depth": "observation.depth",
    "K": "observation.camera.K",
    "T_world_cam": "observation.camera.T_world_cam",
    "stamp": "observation.stamp_s",
    "truth": "truth.obstacles",
}
REPO_ID = "vlink/teleop"


class ReplayLeRobotConfig(Config):
    """``root``: the recording's folder (``vlink run --record DIR``); ``episodes``: which
    episodes, in order (None: all)."""

    type: Literal["replay_lerobot"] = "replay_lerobot"
    root: str
    episodes: tuple[int, ...] | None = Field(None, min_length=1)


def open_recording(root: str | os.PathLike[str]) -> Any:
    """The ``LeRobotDataset`` at ``root``, offline; :class:`SourceUnavailable` where there is
    none, or where it lacks the keys a replay needs (a recording of an older layout)."""
    root = Path(root)
    if not (root / "meta" / "info.json").is_file():
        raise SourceUnavailable(
            f"replay_lerobot: {str(root)!r} is not a recording (no meta/info.json)"
        )
    os.environ["HF_HUB_OFFLINE"] = "1"
    os.environ.setdefault("HF_DATASETS_OFFLINE", "1")
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(REPO_ID, root=root, video_backend="pyav")
    missing = [k for k in KEYS.values() if k not in ds.meta.features]
    if missing:
        raise SourceUnavailable(
            f"replay_lerobot: {str(root)!r} lacks {missing}: record it again with this vlink"
        )
    return ds


def exact_columns(
    root: str | os.PathLike[str],
) -> dict[int, tuple[float, np.ndarray, np.ndarray, np.ndarray]]:
    """Per frame ``index``: the stamp [s], K (3, 3), ``T_world_cam`` (4, 4) and truth (N, 5)
    as written, float64 (read from the parquet files: LeRobot's loader gives float32)."""
    import pyarrow.parquet as pq

    cols = ["index", KEYS["stamp"], KEYS["K"], KEYS["T_world_cam"], KEYS["truth"]]
    out: dict[int, tuple[float, np.ndarray, np.ndarray, np.ndarray]] = {}
    for path in sorted((Path(root) / "data").rglob("*.parquet")):
        t = pq.read_table(path, columns=cols).to_pydict()
        for i, stamp, K, T, truth in zip(*(t[c] for c in cols), strict=True):
            out[int(i)] = (float(stamp), np.array(K), np.array(T), np.array(truth))
    return out


class ReplayLeRobotSource:
    """The frames of a recording (module docstring)."""

    def __init__(self, root: str | os.PathLike[str], episodes: tuple[int, ...] | None = None):
        self.root, self.episodes = Path(root), episodes
        self._ds: Any = None
        self._exact: dict[int, tuple[float, np.ndarray, np.ndarray, np.ndarray]] = {}
        self._rows: list[int] = []
        self._next = 0
        #: the episode of the frame last read (None before the first)
        self.episode: int | None = None
        #: (N, 4) true obstacles ``x y z radius`` [m, world] when the last frame was taken
        self.truth = np.zeros((0, 4))

    @classmethod
    def from_config(cls, cfg: ReplayLeRobotConfig, rng: np.random.Generator) -> ReplayLeRobotSource:
        return cls(cfg.root, cfg.episodes)

    def open(self) -> None:
        if self._ds is not None:
            return
        ds = open_recording(self.root)
        self._exact = exact_columns(self.root)
        index = np.asarray(ds.hf_dataset["episode_index"])
        wanted = range(ds.num_episodes) if self.episodes is None else self.episodes
        rows: list[int] = []
        for e in wanted:
            if not 0 <= e < ds.num_episodes:
                raise SourceUnavailable(
                    f"replay_lerobot: {str(self.root)!r} has episodes 0..{ds.num_episodes - 1}, "
                    f"not {e}"
                )
            rows.extend(np.flatnonzero(index == e).tolist())
        self._ds, self._rows, self._next = ds, rows, 0

    def __len__(self) -> int:
        """Frames this source gives in all (after :meth:`open`)."""
        return len(self._rows)

    def read(self) -> Frame | None:
        if self._ds is None:
            self.open()
        if self._next >= len(self._rows):
            return None
        item = self._ds[self._rows[self._next]]
        self._next += 1
        img = item[KEYS["rgb"]].numpy()  # (3, H, W) float32 in [0, 1], from a PNG
        rgb = np.ascontiguousarray(np.round(img.transpose(1, 2, 0) * 255).astype(np.uint8))
        stamp, K, T, truth = self._exact[int(item["index"])]
        self.truth = truth[truth[:, 4] > 0.5, :4]
        self.episode = int(item["episode_index"])
        depth = np.asarray(item[KEYS["depth"]].numpy(), dtype=np.float32)
        return Frame(stamp, rgb, depth, K, T)

    def close(self) -> None:
        self._ds = None
