"""The sphere fit's inner kernels against their direct, unoptimised formulas."""

from __future__ import annotations

import numpy as np
import pytest

from vlink.geometry import intrinsics
from vlink.localizer.irls import LOSSES, robust_gauss_newton
from vlink.localizer.lateral import depth_bias, displacement_law, sphere_depth
from vlink.localizer.silhouette import SilhouettePrior, silhouette_edges, sphere_box_edges
from vlink.localizer.sphere_fit import FitOptions, _msac_cost, fit_sphere

K = intrinsics(365.0, 366.0, 255.5, 211.5)


def cap(rng: np.random.Generator, c: np.ndarray, r: float, n: int) -> np.ndarray:
    """(n, 3) noisy points on the camera-facing half of the sphere (c, r)."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d[:, 2] = -np.abs(d[:, 2])
    return c + r * d + rng.normal(0, 1e-3, (n, 3))


def test_silhouette_residuals_and_analytic_jacobian():
    """Same residuals as ``residuals``; Jacobian = central differences of them."""
    rng = np.random.default_rng(0)
    for _ in range(50):
        c = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.4, 0.4), rng.uniform(0.8, 3.0)])
        r = rng.uniform(0.02, 0.15)
        box = sphere_box_edges(c, r, K) + rng.uniform(-1, 1, 4)
        prior = SilhouettePrior(box, rng.uniform(size=4) < 0.7, K, 0.5)
        for free_r in (True, False):
            res, J = prior.residuals_and_jacobian(c, r, free_r)
            assert np.array_equal(res, prior.residuals(c, r))
            h, steps = 1e-6, np.eye(4)[: 4 if free_r else 3]

            def res_at(e, sign, prior=prior, c=c, r=r, h=h):
                return prior.residuals(c + sign * h * e[:3], r + sign * h * e[3])

            J_fd = np.stack([(res_at(e, 1) - res_at(e, -1)) / (2 * h) for e in steps], axis=1)
            assert J.shape == (int(prior.use.sum()), 4 if free_r else 3)
            assert np.allclose(J, J_fd, rtol=1e-6, atol=1e-3)
    # camera inside the sphere's depth: the 1e3 stand-in, with no gradient
    prior = SilhouettePrior(np.array([10.0, 10, 20, 20]), np.ones(4, bool), K, 0.5)
    res, J = prior.residuals_and_jacobian(np.array([0, 0, 0.05]), 0.1, True)
    assert np.all(res == 1e3) and np.all(J == 0)


def test_depth_bias_matches_the_direct_formula():
    """E[z(d0 + s)] - z(d0) over the displacement law, on the full (N, M, 3) ray array."""
    rng = np.random.default_rng(1)
    c, r = np.array([0.1, -0.05, 1.6]), 0.05
    P = cap(rng, c, r, 200)
    fast, usable = depth_bias(P, c, r, 1.6, 365.0, 366.0)
    off, w = displacement_law(1.6)
    d0 = P / P[:, 2:3]
    step = np.c_[off[:, 0] / 365.0, off[:, 1] / 366.0, np.zeros(len(off))]
    z, hit = sphere_depth(d0[:, None, :] + step[None], c, r)  # (N, M)
    miss = (w * ~hit).sum(axis=1)
    ez = (w * np.where(hit, z, 0.0)).sum(axis=1) / np.maximum(1.0 - miss, 1e-9)
    z0, hit0 = sphere_depth(d0, c, r)
    assert np.array_equal(usable, hit0 & (miss <= 0.02)) and 0 < usable.sum() < len(P)
    assert np.allclose(fast[usable], (ez - z0)[usable], rtol=0, atol=1e-13)


def test_msac_cost_matches_the_direct_formula():
    rng = np.random.default_rng(2)
    S = cap(rng, np.array([0.0, 0.1, 1.4]), 0.06, 250)
    c = np.array([0.0, 0.1, 1.4]) + rng.normal(0, 0.02, (40, 3))
    r = rng.uniform(0.03, 0.09, 40)
    tol = 0.008
    e = np.linalg.norm(S[None] - c[:, None], axis=2) - r[:, None]  # (M, N)
    facing = np.einsum("mnk,nk->mn", S[None] - c[:, None], S) < 0
    direct = np.where(facing, np.minimum(e * e, tol**2), tol**2).sum(axis=1)
    assert np.allclose(_msac_cost(S, c, r, tol), direct, rtol=1e-12, atol=0)
    assert np.allclose(_msac_cost(S, c, 0.06, tol), _msac_cost(S, c, np.full(40, 0.06), tol))


@pytest.mark.parametrize("loss", sorted(LOSSES))
def test_irls_weight_is_the_loss_derivative(loss):
    """``LOSSES[loss](s)`` is ``(Σ ρ(s_i), ρ'(s))``; ρ' by central differences of ρ."""
    s, h = np.linspace(0.01, 9.0, 200), 1e-6

    def rho(v):
        return np.array([LOSSES[loss](np.array([vi]))[0] for vi in v])

    total, w = LOSSES[loss](s)
    assert total == pytest.approx(rho(s).sum(), rel=1e-12)
    assert np.allclose(w, (rho(s + h) - rho(s - h)) / (2 * h), atol=1e-6)
    assert rho([0.0])[0] == 0.0 and w[0] == pytest.approx(1.0, abs=0.01)


def test_irls_returns_residuals_and_jacobian_at_the_solution():
    rng = np.random.default_rng(3)
    A, y = rng.normal(size=(30, 3)), rng.normal(size=30)
    calls = []

    def fun_jac(x):
        calls.append(x.copy())
        return A @ x - y, A

    x, f, J = robust_gauss_newton(fun_jac, np.zeros(3), "linear", 1.0)
    assert np.allclose(x, np.linalg.lstsq(A, y, rcond=None)[0])
    assert np.array_equal(f, A @ x - y) and J is A
    assert np.array_equal(calls[-1], x)  # the last evaluation is at the returned x


def test_silhouette_edges_treat_nan_as_background_and_compare_in_float64():
    c, r = np.array([0.0, 0.0, 1.5]), 0.0500003
    box = np.array([30.0, 20, 50, 40])
    depth = np.full((60, 80), np.nan, dtype=np.float32)
    depth[20:40, 30:50] = 1.5  # the ball, in front of no return
    assert silhouette_edges(depth, box, c, r).all()
    # float32 depth just behind the ball's back z_c + r (which float32 would round onto it)
    v = np.float32(1.5 + r)
    assert float(v) > 1.5 + r
    depth[:, :30] = v
    assert silhouette_edges(depth, box, c, r).all()
    depth[:, :30] = 1.5  # ball depth beside the left edge: not a silhouette edge
    assert np.array_equal(silhouette_edges(depth, box, c, r), [False, True, True, True])


def _points(n=20, seed=0):
    rng = np.random.default_rng(seed)
    c, r = np.array([0.05, -0.02, 1.2]), 0.04
    d = rng.normal(size=(400, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = d[d @ (-c / np.linalg.norm(c)) > 0.6][:n]  # facing the camera, incidence < ~55 deg
    noise = rng.normal(0, 0.0005, (n, 1))
    return c + (r + noise) * d


def _by_hand(P, center, radius, k):
    q = P - center
    dist = np.linalg.norm(q, axis=1)
    e = dist - radius
    J = np.concatenate([-q / dist[:, None], -np.ones((len(P), 1))], axis=1)[:, :k]
    return (e @ e) / (len(P) - k) * np.linalg.inv(J.T @ J)


def test_covariance_and_radius_sigma_by_hand():
    P = _points()
    fit = fit_sphere(P, np.random.default_rng(0), FitOptions(min_inliers=12))
    assert fit.inliers.all()
    cov = _by_hand(P, fit.center, fit.radius, 4)
    np.testing.assert_allclose(fit.cov, cov[:3, :3], rtol=1e-6)
    assert np.isclose(fit.radius_sigma, np.sqrt(cov[3, 3]), rtol=1e-6)
    assert fit.radius_sigma > 0


def test_known_radius_has_three_free_parameters():
    P = _points(seed=1)
    fit = fit_sphere(P, np.random.default_rng(0), FitOptions(min_inliers=12), radius=0.04)
    assert fit.inliers.all() and fit.radius_sigma == 0.0
    np.testing.assert_allclose(fit.cov, _by_hand(P, fit.center, 0.04, 3), rtol=1e-6)
