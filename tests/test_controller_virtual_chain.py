"""The virtual chain: tip Jacobian of the augmented robot against finite differences,
constant link length, re-anchoring that leaves the tip where it was."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vlink.controller.kinematics import ArmModel
from vlink.controller.virtual_chain import VirtualChain, augmented_jacobian

ARM = ArmModel()


def _tip(chain: VirtualChain, q: np.ndarray, theta: np.ndarray) -> np.ndarray:
    p, _ = ARM.tool_pose(q)
    return chain.tip(p, theta)


def test_augmented_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(3)
    eps = 1e-6
    for _ in range(5):
        q = rng.uniform(0.7 * ARM.q_min, 0.7 * ARM.q_max)
        p, _, J = ARM.kinematics(q)
        chain = VirtualChain(p, p + rng.normal(size=3), d=0.175)
        chain.theta = rng.uniform(-0.4, 0.4, 3)
        J_o = augmented_jacobian(J[:3], [chain])
        assert J_o.shape == (3, 10)
        J_fd = np.zeros((3, 10))
        for i in range(10):
            dq, dth = np.zeros(7), np.zeros(3)
            if i < 7:
                dq[i] = eps
            else:
                dth[i - 7] = eps
            J_fd[:, i] = (
                _tip(chain, q + dq, chain.theta + dth) - _tip(chain, q - dq, chain.theta - dth)
            ) / (2 * eps)
        np.testing.assert_allclose(J_o, J_fd, atol=1e-8)
        assert np.linalg.matrix_rank(J_o[:, 7:], tol=1e-9) == 2  # a spherical joint's tip
        assert np.linalg.matrix_rank(J_o, tol=1e-9) == 3


def test_two_chains_stack_block_wise() -> None:
    p, _, J = ARM.kinematics(ARM.q_home)
    a, b = (
        VirtualChain(p, p + np.array([0.2, 0, 0]), 0.175),
        VirtualChain(p, p + np.array([0, 0.2, 0]), 0.175),
    )
    J_o = augmented_jacobian(J[:3], [a, b])
    assert J_o.shape == (6, 13)
    np.testing.assert_allclose(J_o[3:, 7:10], 0.0)
    np.testing.assert_allclose(J_o[3:, 10:], b.jacobian_theta())


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
    st.lists(st.floats(-0.3, 0.3), min_size=3, max_size=3),
)
def test_link_points_at_the_obstacle_and_keeps_its_length(direction, theta) -> None:
    u = np.asarray(direction)
    if np.linalg.norm(u) < 1e-3:
        u = np.array([0.0, 0.0, -1.0])
    p = np.array([0.5, 0.0, 0.4])
    chain = VirtualChain(p, p + u, 0.175)
    np.testing.assert_allclose(chain.tip(p), p + 0.175 * u / np.linalg.norm(u), atol=1e-12)
    assert np.linalg.norm(chain.link(np.asarray(theta))) == pytest.approx(0.175)


def test_reanchoring_keeps_the_tip() -> None:
    p = np.array([0.5, 0.0, 0.4])
    chain = VirtualChain(p, p + np.array([0.1, 0.1, 0.0]), 0.175, reanchor_rad=0.5)
    chain.integrate([0.3, 0.2, 0.1], 1.0)
    tip_before = chain.tip(p)
    chain.integrate([0.3, 0.0, 0.0], 1.0)  # |θ1| = 0.6 > 0.5: folds into the anchor
    assert chain.n_reanchors == 1
    np.testing.assert_allclose(chain.theta, 0.0)
    expected = VirtualChain(p, p + np.array([0.1, 0.1, 0.0]), 0.175)
    expected.theta = np.array([0.6, 0.2, 0.1])
    np.testing.assert_allclose(chain.tip(p), expected.tip(p), atol=1e-12)
    assert not np.allclose(tip_before, chain.tip(p))
