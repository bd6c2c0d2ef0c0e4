"""What a detector returns, and the interface every detector (torch or onnxruntime) shares."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class Detection:
    """One detected ball.

    ``box_xyxy``: (4,) float64 edge-coordinate pixels of the *input image* (docs/design.md:
    ``0 <= x1 < x2 <= W``); ``score`` in [0, 1] (objectness x class probability);
    ``class_id`` 0-based into the detector's ``class_names``.
    """

    box_xyxy: np.ndarray
    score: float
    class_id: int
    class_name: str


@runtime_checkable
class Detector(Protocol):
    """A callable ``det(rgb) -> list[Detection]`` with ``class_names``.

    ``rgb``: (H, W, 3) uint8 RGB (or (H, W) uint8 gray, replicated to 3 channels).
    """

    class_names: list[str]

    def __call__(self, rgb: np.ndarray) -> list[Detection]: ...
