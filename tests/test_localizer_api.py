"""Public surface, frames, and the identities the sphere fit is built on."""

from __future__ import annotations

import numpy as np
import pytest

import vlink.localizer as loc
from vlink.config import validate_config
from vlink.data.workspace import KINECT_EYE, KINECT_TARGET, look_at
from vlink.errors import ConfigError
from vlink.geometry import intrinsics
from vlink.localizer import Estimate, fit_sphere, localize, to_world
from vlink.localizer.analytic import add_noise, render_depth, sphere_box
from vlink.localizer.eval import jitter_box, match_boxes
from vlink.localizer.eval_job import EvalLocConfig
from vlink.localizer.lateral import depth_bias, displacement_law
from vlink.localizer.silhouette import SilhouettePrior, sphere_box_edges
from vlink.localizer.sphere_fit import _refine

K = intrinsics(365.0, 365.0, 255.5, 211.5)
SHAPE = (424, 512)


def test_public_names_import():
    for name in loc.__all__:
        assert getattr(loc, name) is not None, name
    assert set(loc.METHODS) == {"sphere", "kmeans", "kmeans+bc", "bbox_center", "bbox_center+bc"}


def test_to_world_rotates_centre_and_covariance():
    T = look_at(np.array(KINECT_EYE), np.array(KINECT_TARGET))
    cov = np.diag([1e-6, 4e-6, 9e-6])
    est = Estimate(np.array([0.1, -0.2, 1.5]), "sphere", 100, 1e-3, 0.05, cov)
    w = to_world(est, T)
    assert w.frame == "world"
    assert np.allclose(w.center, T[:3, :3] @ est.center + T[:3, 3])
    assert np.allclose(w.cov, T[:3, :3] @ cov @ T[:3, :3].T)
    assert np.allclose(np.linalg.eigvalsh(w.cov), np.linalg.eigvalsh(cov))
    with pytest.raises(ValueError, match="camera frame"):
        to_world(w, T)
    with pytest.raises(ValueError, match="4, 4"):
        to_world(est, np.eye(3))


def test_silhouette_edges_match_the_rendered_tight_box():
    """Analytic tangent planes vs the tight box of ray-traced pixels: within the ±½ px rounding."""
    for c, r in [((0.0, 0.0, 1.5), 0.05), ((0.4, -0.3, 1.2), 0.08), ((-0.5, 0.2, 2.5), 0.03)]:
        pred = sphere_box_edges(np.array(c), r, K)
        assert np.all(np.abs(pred - sphere_box(K, SHAPE, np.array(c), r)) <= 0.5 + 1e-9)


def test_box_edges_next_to_the_left_and_top_border_are_silhouette_edges():
    """A ball whose tight box starts 1-2 px from the image's left (top) edge: that edge is
    a silhouette edge, as its mirror 1-2 px from the right (bottom) edge always was."""
    from vlink.localizer.silhouette import silhouette_edges

    H, W = SHAPE
    for gap in (1, 2, 3):
        for axis in (0, 1):
            r, z = 0.05, 1.5
            f, cx, cy = K[0, 0], K[0, 2], K[1, 2]
            h_px = f * r / np.sqrt(z * z - r * r)  # half-width of the silhouette [px]
            for du in np.linspace(0.0, 4.0, 81):  # slide in until the box starts at gap
                u = gap + h_px + du if axis == 0 else cx
                v = gap + h_px + du if axis == 1 else cy
                c = np.array([(u - cx) * z / f, (v - cy) * z / f, z])
                box = sphere_box(K, SHAPE, c, r)
                if box[axis] == gap:
                    break
            assert box[axis] == gap, (gap, axis, box)
            depth = render_depth(K, SHAPE, [(c, r)], (np.array([0.0, 0.0, 1.0]), 2.5))
            use = silhouette_edges(depth, box, c, r)
            assert use[axis], (gap, axis, use)  # x1 (left) or y1 (top) edge
            assert W > box[2] and H > box[3]


def test_refine_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    P = np.array([0.1, 0.0, 1.4]) + 0.05 * rng.normal(size=(50, 3))
    c, r = np.array([0.1, 0.0, 1.41]), 0.05
    box = sphere_box_edges(c, r, K) + rng.uniform(-0.5, 0.5, 4)
    prior = SilhouettePrior(box, np.array([True, False, True, True]), K, 0.7)
    sig = rng.uniform(1e-3, 3e-3, 50)
    _, J, _ = _refine(P, c, r, None, "linear", 1.0, sig, prior)  # J at the solution
    x, _, _ = _refine(P, c, r, None, "linear", 1.0, sig, prior)

    def f(x):
        e = (np.linalg.norm(P - x[:3], axis=1) - x[3]) / sig
        return np.r_[e, prior.residuals(x[:3], x[3])]

    h = 1e-7
    J_fd = np.stack(
        [(f(x + h * np.eye(4)[j]) - f(x - h * np.eye(4)[j])) / (2 * h) for j in range(4)], 1
    )
    assert np.allclose(J, J_fd, rtol=1e-4, atol=1e-2)


def test_lateral_bias_matches_monte_carlo():
    """E[z(u + δ)] - z(u) under rounded-Gaussian pixel displacement, by sampling."""
    c, r = np.array([0.0, 0.0, 1.5]), 0.06
    depth = render_depth(K, SHAPE, [(c, r)])
    rng = np.random.default_rng(0)
    v, u = 211, 262  # a pixel on the cap, off its middle
    du = np.rint(rng.normal(0, 1.6, (2, 200000))).astype(int)
    mc = float(np.mean(depth[v + du[1], u + du[0]])) - float(depth[v, u])
    p = np.array([(u - 255.5) / 365.0, (v - 211.5) / 365.0, 1.0]) * depth[v, u]
    exact, ok = depth_bias(p[None], c, r, 1.6, 365.0, 365.0, min_weight=1e-7)
    assert ok[0] and exact[0] == pytest.approx(mc, abs=3e-5)
    fast, _ = depth_bias(p[None], c, r, 1.6, 365.0, 365.0)  # default: tails cut
    assert fast[0] == pytest.approx(mc, rel=0.1)
    _, w = displacement_law(1.6)
    assert w.sum() == pytest.approx(1.0)


def test_fit_sphere_refuses_a_plane_and_checks_arguments():
    rng = np.random.default_rng(1)
    plane = np.c_[rng.uniform(-0.1, 0.1, (300, 2)), np.full(300, 1.2)]
    with pytest.raises(loc.SphereFitRefused):
        fit_sphere(plane + rng.normal(0, 1e-3, plane.shape), rng)
    with pytest.raises(ValueError, match="N, 3"):
        fit_sphere(np.zeros((10, 2)), rng)
    with pytest.raises(ValueError, match="non-finite"):
        fit_sphere(np.full((10, 3), np.nan), rng)


def test_localize_is_deterministic_per_seed():
    c = np.array([0.05, 0.0, 1.6])
    depth = add_noise(render_depth(K, SHAPE, [(c, 0.05)]), np.random.default_rng(3), 0.002)
    box = sphere_box(K, SHAPE, c, 0.05)
    a, b = localize(depth, box, K, seed=7), localize(depth, box, K, seed=7)
    assert np.array_equal(a.center, b.center)


def test_jitter_and_matching():
    rng = np.random.default_rng(0)
    box = np.array([100.0, 50.0, 140.0, 80.0])
    for _ in range(50):
        j = jitter_box(box, 0.2, rng)
        assert j[0] <= j[2] and j[1] <= j[3]
        assert np.all(np.abs(j - box) <= 0.2 * np.array([40, 30, 40, 30]) + 1e-9)
    gt = np.array([[0, 0, 10, 10], [20, 20, 30, 30.0]])
    det = np.array([[21, 21, 31, 31], [0, 0, 10, 9], [0, 0, 10, 10.0]])
    m = match_boxes(det, np.array([0.5, 0.6, 0.9]), gt, 0.5)
    assert m == {0: 2, 1: 0}  # highest score first; a box is used once


@pytest.mark.parametrize(
    "data, match",
    [
        ({"methods": ["centroid"]}, "methods"),
        ({"jitter": [1.5]}, "jitter"),
        ({"depth_bands": [2.0, 1.0]}, "depth_bands"),
        ({"iou": 0}, "iou"),
        ({"method_options": {"kmeans": {"n_init": 2}}}, "method_options"),
        ({"method_options": {"sphere": {"windw": 2}}}, "windw"),
    ],
)
def test_eval_config_errors_name_the_key(data, match):
    with pytest.raises(ConfigError, match=match):
        validate_config(
            EvalLocConfig, {"methods": ["sphere"], **data} if "methods" not in data else data
        )


def test_irls_and_scipy_solvers_agree():
    """The fast reweighted Gauss-Newton minimises the same robust objective as least_squares."""
    rng = np.random.default_rng(4)
    c = np.array([0.05, -0.02, 1.3])
    depth = add_noise(render_depth(K, SHAPE, [(c, 0.06)]), rng, 0.002, 0.05)
    box = sphere_box(K, SHAPE, c, 0.06)
    a = localize(depth, box, K, solver="irls")
    b = localize(depth, box, K, solver="scipy")
    assert np.linalg.norm(a.center - b.center) < 2e-5 and abs(a.radius - b.radius) < 2e-5
    assert np.linalg.norm(a.center - c) < 0.003


@pytest.mark.parametrize("module", ["api", "analytic", "sphere", "sphere_fit"])
def test_docstring_examples(module):
    import doctest
    import importlib

    res = doctest.testmod(importlib.import_module(f"vlink.localizer.{module}"))
    assert res.attempted > 0 and res.failed == 0
