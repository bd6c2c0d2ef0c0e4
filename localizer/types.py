"""Results of localisation: an :class:`Estimate`, or a reason why there is none.

All positions are in the camera frame (OpenCV optical frame: x right, y down, z forward)
in metres unless a name says otherwise (``center_world``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike

from vlink.errors import InputError
from vlink.geometry import check_rigid, transform_points


@dataclass(frozen=True)
class Estimate:
    """A ball's centre estimated from the depth pixels of one box.

    Attributes:
        center: (3,) centre [m], camera frame (or world frame after :func:`to_world`).
        method: the method that produced it (``"sphere"``, ``"kmeans"``, ``"kmeans+bc"``,
            ``"bbox_center"``, ``"bbox_center+bc"``).
        n_points: depth pixels the estimate rests on (inliers for ``sphere``).
        residual_m: RMS geometric residual [m] of the points about the model (sphere
            surface for ``sphere``; the spread of the depth window for ``bbox_center``;
            the RMS distance to the cluster centroid for ``kmeans``).
        radius: fitted (or assumed) radius [m]; None where the method has no radius.
        cov: (3, 3) covariance of ``center`` [m^2], or None where the method gives none.
        frame: ``"cam"`` or ``"world"``.
    """

    center: np.ndarray
    method: str
    n_points: int
    residual_m: float
    radius: float | None = None
    cov: np.ndarray | None = field(default=None, repr=False)
    frame: str = "cam"

    @property
    def sigma(self) -> np.ndarray | None:
        """(3,) standard deviation of each coordinate of ``center`` [m], or None."""
        if self.cov is None:
            return None
        return np.sqrt(np.clip(np.diag(self.cov), 0.0, None))


@dataclass(frozen=True)
class LocalizeResult:
    """``estimate`` when localisation succeeded, else None and a one-line ``reason``."""

    estimate: Estimate | None
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.estimate is not None


def failure(reason: str) -> LocalizeResult:
    """A result without an estimate and its reason."""
    return LocalizeResult(None, reason)


def to_world(est: Estimate, T_world_cam: ArrayLike) -> Estimate:
    """The estimate in the world frame: ``c_w = R c + t`` and ``Σ_w = R Σ Rᵀ``.

    Args:
        est: a camera-frame estimate.
        T_world_cam: (4, 4) camera pose in the world (maps camera points to world points).

    Raises:
        InputError: ``est`` is None (:func:`~vlink.localizer.localize` found no estimate) or
            already in the world frame, or ``T_world_cam`` is not a finite rigid (4, 4)
            transform (:func:`vlink.geometry.check_rigid`).
    """
    if not isinstance(est, Estimate):
        raise InputError(
            f"to_world needs an Estimate, got {type(est).__name__}"
            + (": localize found none (check for None first)" if est is None else "")
        )
    T = check_rigid(T_world_cam, "T_world_cam")
    if est.frame != "cam":
        raise InputError(f"estimate is in the {est.frame!r} frame, not the camera frame")
    R = T[:3, :3]
    cov = None if est.cov is None else R @ est.cov @ R.T
    return replace(est, center=transform_points(T, est.center), cov=cov, frame="world")
