"""``type: replay_dataset``: the frames of a vlink dataset split (``vlink synth``'s output).

A split (docs/data.md: ``annotations.json``, ``rgb/``, ``depth/``) holds independent frames
without a time axis; this source stamps frame ``i`` (in image-id order, from ``start``)
``stamp_s = i / rate_hz``. Depth is read from the 16-bit millimetre PNGs (so quantised to
1 mm; 0 = no return), K and ``T_world_cam`` from each image's record.
:attr:`ReplayDatasetSource.labels` are the labels of the frame last read (the simulator's
truth: boxes, centres, radii).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field

from vlink.config import Config
from vlink.errors import DataError
from vlink.runtime.sources.frame import Frame
from vlink.runtime.sources.protocol import SourceUnavailable


class ReplayDatasetConfig(Config):
    """``split``: a split folder (e.g. ``data/balls/test``); ``rate_hz``: the stamps' rate;
    ``start``: the first frame (by position); ``max_frames``: how many (None: to the end)."""

    type: Literal["replay_dataset"] = "replay_dataset"
    split: str
    rate_hz: float = Field(30.0, gt=0.0, le=1000.0)
    start: int = Field(0, ge=0)
    max_frames: int | None = Field(None, ge=1)


class ReplayDatasetSource:
    """The frames of a dataset split (module docstring)."""

    def __init__(
        self,
        split: str | os.PathLike[str],
        rate_hz: float = 30.0,
        start: int = 0,
        max_frames: int | None = None,
    ) -> None:
        self.path, self.rate_hz = Path(split), rate_hz
        self.start, self.max_frames = start, max_frames
        self._split = None
        self._i = 0
        self.labels: list = []

    @classmethod
    def from_config(cls, cfg: ReplayDatasetConfig, rng: np.random.Generator) -> ReplayDatasetSource:
        return cls(cfg.split, cfg.rate_hz, cfg.start, cfg.max_frames)

    def open(self) -> None:
        if self._split is not None:
            return
        from vlink.data.dataset import DatasetSplit

        try:
            self._split = DatasetSplit(self.path)
        except DataError as e:
            raise SourceUnavailable(f"replay_dataset: {e}") from None
        self._i = 0

    def __len__(self) -> int:
        """Frames this source gives in all (after :meth:`open`)."""
        n = max(len(self._split) - self.start, 0) if self._split is not None else 0
        return n if self.max_frames is None else min(n, self.max_frames)

    def read(self) -> Frame | None:
        if self._split is None:
            self.open()
        if self._i >= len(self):
            return None
        f = self._split[self.start + self._i]
        stamp = self._i / self.rate_hz
        self._i += 1
        self.labels = f.labels
        return Frame(stamp, f.rgb, f.depth_m, f.K, f.T_world_cam)

    def close(self) -> None:
        self._split = None
