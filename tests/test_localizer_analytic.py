"""Localisation methods on analytic spheres (ray-sphere depth maps): identities, not snapshots."""

from __future__ import annotations

import numpy as np
import pytest

from vlink.geometry import intrinsics, project
from vlink.localizer import localize, localize_ex
from vlink.localizer.analytic import add_noise, render_depth, sphere_box
from vlink.localizer.bias import CENTROID_OFFSET, radius_from_box

K = intrinsics(365.0, 365.0, 255.5, 211.5)
SHAPE = (424, 512)
C = np.array([0.12, -0.06, 1.5])
R = 0.05
BACKWALL = (np.array([0.0, 0.0, 1.0]), 2.2)  # plane z = 2.2 m behind the ball
# analytic scenes have no lateral (pixel-displacement) noise: switch its model off
NOLAT = {"lateral_sigma_px": 0.0}


def scene(center=C, radius=R, plane=BACKWALL, sigma=0.0, outliers=0.0, seed=0):
    depth = render_depth(K, SHAPE, [(np.asarray(center), radius)], plane)
    depth = add_noise(depth, np.random.default_rng(seed), sigma, outliers)
    return depth, sphere_box(K, SHAPE, np.asarray(center), radius)


def ray_error(est_center, center=C):
    """(3-D error, signed along-ray part) [m]; negative = in front of the centre."""
    d = est_center - center
    return float(np.linalg.norm(d)), float(d @ center / np.linalg.norm(center))


def test_sphere_exact_without_noise():
    depth, box = scene()
    est = localize(depth, box, K, method="sphere", **NOLAT)
    assert est is not None and est.method == "sphere"
    assert np.linalg.norm(est.center - C) < 1e-4
    assert est.radius == pytest.approx(R, abs=1e-4)
    assert est.residual_m < 1e-4 and est.n_points > 300


def test_naive_methods_are_biased_along_the_ray_as_derived():
    """bbox_center ≈ r in front, kmeans ≈ 2r/3 in front; +bc removes most of it."""
    depth, box = scene()
    _, along = ray_error(localize(depth, box, K, method="bbox_center").center)
    assert along == pytest.approx(-R, abs=0.003)
    _, along = ray_error(localize(depth, box, K, method="kmeans").center)
    assert along == pytest.approx(-CENTROID_OFFSET * R, abs=0.004)
    for m in ("bbox_center+bc", "kmeans+bc"):
        err, _ = ray_error(localize(depth, box, K, method=m).center)
        assert err < 0.004, m


def test_radius_from_box_recovers_the_radius():
    _, box = scene()
    r = radius_from_box(box, C - R * C / np.linalg.norm(C), K, 1.0)
    assert r == pytest.approx(R, rel=0.06)


def test_sphere_with_kinect_noise_and_calibrated_sigma():
    """σ_z 1.5 mm: error < 1.5 mm, and the reported covariance explains the errors.

    Over 60 noise draws the errors' variance is 0.44 - 0.55 of the reported one on each
    axis (mean Mahalanobis² 1.87 where a 3-D Gaussian gives 3): s² (JᵀJ)⁻¹ of the robust fit
    is conservative. The bands refuse an overconfident σ (variance under 0.8 of the errors')
    and one inflated past 3x.
    """
    z2, errs, covs = [], [], []
    for seed in range(60):
        depth, box = scene(sigma=0.0015, seed=seed)
        est = localize(depth, box, K, method="sphere", seed=seed, **NOLAT)
        d = est.center - C
        assert np.linalg.norm(d) < 0.0015
        z2.append(float(d @ np.linalg.solve(est.cov, d)))
        errs.append(d)
        covs.append(est.cov)
    ratio = np.diag(np.cov(np.array(errs).T)) / np.diag(np.mean(covs, axis=0))
    assert np.all((ratio > 0.33) & (ratio < 1.25)), ratio
    assert 1.0 < np.mean(z2) < 3.75  # χ²₃ mean 3, standard error of 60 draws 0.32


def test_sphere_ignores_outliers():
    depth, box = scene(sigma=0.0015, outliers=0.1, seed=3)
    est = localize(depth, box, K, method="sphere", **NOLAT)
    assert est is not None
    assert np.linalg.norm(est.center - C) < 0.003


def test_sphere_on_a_table_is_not_captured_by_the_plane():
    """Ball resting on a plane seen obliquely: the box holds ball and table."""
    n = np.array([0.0, -np.cos(0.6), -np.sin(0.6)])  # plane facing the camera, tilted
    c = np.array([0.0, 0.1, 1.4])
    o = float(n @ c) + R  # tangent plane below/behind the ball
    depth, box = scene(center=c, plane=(n, -o) if o < 0 else (n, o), sigma=0.0015)
    box = box + np.array([-6, -6, 6, 6])  # loose box: plenty of table
    est = localize(depth, box, K, method="sphere", **NOLAT)
    assert est is not None
    assert np.linalg.norm(est.center - c) < 0.003
    assert est.radius == pytest.approx(R, abs=0.003)


def test_partial_cap_occluded_by_a_plane_in_front():
    """Only a sliver-free half of the ball is visible past an occluder's edge."""
    depth, box = scene(sigma=0.001)
    uc = project(C, K)[0]
    occ = depth.copy()
    occ[:, : int(uc)] = 0.8  # occluding board in front covers the left half
    box_vis = box.copy()
    box_vis[0] = int(uc)
    est = localize(occ, box_vis, K, method="sphere", **NOLAT)
    assert est is not None
    assert np.linalg.norm(est.center - C) < 0.004


def test_partial_cap_when_the_box_is_truncated_by_the_image_edge():
    c = np.array([-0.97, 0.0, 1.4])  # ball straddling the left image edge
    depth = add_noise(render_depth(K, SHAPE, [(c, R)], BACKWALL), np.random.default_rng(1), 0.001)
    u = project(c, K)[0]
    assert -5 < u < 10  # its centre projects near the edge
    box = sphere_box(K, SHAPE, c, R)
    box[0] = -30.0  # reaches past the image; clipped
    est = localize(depth, box, K, method="sphere", **NOLAT)
    assert est is not None
    assert np.linalg.norm(est.center - c) < 0.005


def test_known_radius_option():
    depth, box = scene(sigma=0.0015, seed=5)
    est = localize(depth, box, K, method="sphere", radius=R, **NOLAT)
    assert est.radius == R
    assert np.linalg.norm(est.center - C) < 0.0015


@pytest.mark.parametrize("radius, word", [(0.30, "radius"), (0.012, "")])
def test_implausible_radius_is_refused(radius, word):
    c = np.array([0.0, 0.0, 2.0]) if radius > 0.1 else np.array([0.0, 0.0, 0.9])
    depth, box = scene(center=c, radius=radius, plane=(np.array([0, 0, 1.0]), 3.0))
    res = localize_ex(depth, box, K, method="sphere", **NOLAT)
    assert res.estimate is None and res.reason
    assert word in res.reason


def test_box_over_background_only_gives_no_estimate():
    depth, _ = scene(sigma=0.0015)
    box = np.array([20.0, 20.0, 60.0, 60.0])  # far from the ball: back wall only
    for m in ("sphere", "kmeans", "kmeans+bc", "bbox_center", "bbox_center+bc"):
        res = localize_ex(depth, box, K, method=m)
        assert res.estimate is None, m
        assert "flat" in res.reason or "sphere" in res.reason or "radius" in res.reason, res.reason


def test_ball_partly_hidden_by_a_nearer_ball_is_still_found():
    """A nearer ball covers part of the target's box: the fit must stay on the target."""
    target, r_t = np.array([0.0, 0.0, 1.6]), 0.09
    occ, r_o = np.array([-0.055, 0.0, 1.15]), 0.045
    both = render_depth(K, SHAPE, [(target, r_t), (occ, r_o)], BACKWALL)
    alone = render_depth(K, SHAPE, [(target, r_t)], BACKWALL)
    v, u = np.nonzero((np.abs(both - alone) < 1e-6) & (alone < 2.0))  # target's visible pixels
    box = np.array([u.min(), v.min(), u.max() + 1, v.max() + 1], dtype=np.float64)
    depth = add_noise(both, np.random.default_rng(2), 0.0015)
    hidden = 1 - len(u) / int((alone < 2.0).sum())
    assert 0.15 < hidden < 0.5
    est = localize(depth, box, K, method="sphere", **NOLAT)
    assert est is not None
    assert np.linalg.norm(est.center - target) < 0.005
