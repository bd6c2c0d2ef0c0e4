"""The paper's method (section 3.2): K-means (k = 2) on the box's 3-D points.

The box's valid depth pixels are deprojected into an open3d point cloud, optionally cleaned
of isolated points (``remove_statistical_outlier``), and split by scikit-learn's KMeans into
two clusters. Rule: the obstacle cluster is the one with the smaller mean depth z (the ball
stands in front of what it hides); the estimate is its centre of gravity. On a ball this
centroid lies about 2r/3 in front of the centre (:mod:`.bias`); ``bias_correction`` moves it
back along its ray by that much (method ``kmeans+bc``), r estimated from the box size.

open3d and scikit-learn are imported on first use (:func:`load_libraries` ahead of time), so
a process that localises with ``sphere`` does not load them.
"""

from __future__ import annotations

import warnings
from types import MappingProxyType
from typing import Annotated, Literal

import numpy as np

from vlink.localizer.bias import CENTROID_OFFSET, naive_result, radius_from_box
from vlink.localizer.crop import crop_box
from vlink.localizer.method import LocalisationMethod
from vlink.localizer.options import (
    Flag,
    MethodOptions,
    NonNegative,
    Positive,
    RadiusRange,
    at_least,
    n_init_check,
    random_state_check,
    rule,
)
from vlink.localizer.types import LocalizeResult, failure


def load_libraries() -> None:
    """Import scikit-learn's KMeans and open3d, so the first frame does not pay for it."""
    import open3d  # noqa: F401
    import sklearn.cluster  # noqa: F401


def obstacle_cluster(points: np.ndarray, *, random_state: int = 0, n_init: int = 1) -> np.ndarray:
    """(N,) bool: the points of the nearer (smaller mean z) of two KMeans clusters."""
    from sklearn.cluster import KMeans
    from sklearn.exceptions import ConvergenceWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        labels = KMeans(n_clusters=2, n_init=n_init, random_state=random_state).fit_predict(points)
    z = points[:, 2]
    means = [z[labels == j].mean() if np.any(labels == j) else np.inf for j in (0, 1)]
    return labels == int(np.argmin(means))


def remove_outliers(points: np.ndarray, nb_neighbors: int, std_ratio: float) -> np.ndarray:
    """(M, 3) points kept by open3d's statistical outlier removal."""
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    _, keep = pcd.remove_statistical_outlier(nb_neighbors=nb_neighbors, std_ratio=std_ratio)
    return points[np.asarray(keep, dtype=np.intp)]


class KMeansOptions(MethodOptions):
    """Options of ``"kmeans"`` and ``"kmeans+bc"``.

    Attributes:
        bias_correction: push the centroid ``(2/3) r_box`` along its ray (fixed to true by
            ``kmeans+bc``).
        random_state, n_init: KMeans seed and restarts.
        max_points: points kept (seeded uniform subsample) before clustering.
        outlier_removal, nb_neighbors, std_ratio: open3d statistical outlier removal.
        min_points: fewest valid depth pixels accepted.
        radius_range: radii [m] the box may imply; outside it the box is refused.
        flat_ratio: refuse a flat obstacle cluster (:func:`.crop.flat_reason`).
    """

    bias_correction: Flag = False
    random_state: Annotated[int | None, rule(random_state_check)] = 0
    n_init: Annotated[int | Literal["auto"], rule(n_init_check)] = 1
    max_points: Annotated[int, rule(at_least(4))] = 2000
    outlier_removal: Flag = True
    nb_neighbors: Annotated[int, rule(at_least(1))] = 16
    std_ratio: Positive = 2.0
    min_points: Annotated[int, rule(at_least(1))] = 10
    radius_range: RadiusRange = (0.02, 0.15)
    flat_ratio: NonNegative = 0.1


def kmeans_centroid(
    depth: np.ndarray, box: np.ndarray, K: np.ndarray, o: KMeansOptions
) -> LocalizeResult:
    """Centre of gravity of the nearer K-means cluster (checked inputs: :func:`.crop.check_inputs`).

    Args:
        depth: (H, W) float depth [m]; box: (4,) edge xyxy [px]; K: (3, 3).
        o: the options (:class:`KMeansOptions`).
    """
    random_state, n_init, max_points = o.random_state, o.n_init, o.max_points
    crop = crop_box(depth, box, K)
    if isinstance(crop, str):
        return failure(crop)
    pts = crop.points
    if len(pts) > max_points:
        rng = np.random.default_rng(random_state)
        pts = pts[rng.choice(len(pts), size=max_points, replace=False)]
    if o.outlier_removal and len(pts) > o.nb_neighbors + 1:
        pts = remove_outliers(pts, o.nb_neighbors, o.std_ratio)
    if len(pts) < max(o.min_points, 2):
        return failure(f"{len(pts)} valid depth pixels in the box, needs {max(o.min_points, 2)}")
    obs = pts[obstacle_cluster(pts, random_state=random_state, n_init=n_init)]
    c = obs.mean(axis=0)
    r_box = radius_from_box(crop.box_xyxy, c, K, CENTROID_OFFSET)
    return naive_result(
        c,
        r_box,
        obs,
        method="kmeans",
        offset=CENTROID_OFFSET,
        radius_range=o.radius_range,
        flat_ratio=o.flat_ratio,
        bias_correction=o.bias_correction,
        n_points=len(obs),
        residual_m=float(np.sqrt(np.mean(np.sum((obs - obs.mean(axis=0)) ** 2, axis=1)))),
    )


KMEANS = LocalisationMethod(
    "kmeans",
    KMeansOptions,
    kmeans_centroid,
    summary="the paper's K-means centroid, about 2r/3 in front of the centre",
    prepare=load_libraries,
)
KMEANS_BC = LocalisationMethod(
    "kmeans+bc",
    KMeansOptions,
    kmeans_centroid,
    preset=MappingProxyType({"bias_correction": True}),
    summary="the K-means centroid moved back along its ray by 2r/3",
    prepare=load_libraries,
)
