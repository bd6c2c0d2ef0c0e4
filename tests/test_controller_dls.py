"""Eq. (1): the damped least-squares inverse, its damping schedule, the orientation hold,
and eq. (6)'s saturated damper."""

from __future__ import annotations

import numpy as np
import pytest

from vlink.controller.dls import (
    adaptive_damping,
    dls_inverse,
    manipulability,
    orientation_error,
)
from vlink.controller.feedback import damper_force
from vlink.controller.kinematics import ArmModel
from vlink.controller.limits import clamp_step, joints_to_lock, scale_to_limits


def test_dls_equals_pseudo_inverse_far_from_singularities() -> None:
    arm = ArmModel()
    _, _, J = arm.kinematics(arm.q_home)
    assert manipulability(J) > 0.02
    np.testing.assert_allclose(dls_inverse(J, 0.0), np.linalg.pinv(J), atol=1e-10)
    np.testing.assert_allclose(dls_inverse(J, 1e-4), np.linalg.pinv(J), atol=1e-6)


def test_dls_stays_bounded_at_a_singularity() -> None:
    arm = ArmModel()
    q = np.zeros(7)  # stretched straight up: singular
    _, _, J = arm.kinematics(q)
    assert np.linalg.svd(J, compute_uv=False).min() < 1e-9
    lam = adaptive_damping(manipulability(J), 0.01, 0.05)
    assert lam == pytest.approx(0.05, rel=1e-6)
    J_star = dls_inverse(J, lam)
    # every singular value s maps to s / (s^2 + lam^2) <= 1 / (2 lam)
    assert np.linalg.norm(J_star, 2) <= 1 / (2 * lam) + 1e-9
    assert np.all(np.isfinite(J_star))
    with pytest.raises(ValueError, match="damping"):
        dls_inverse(J, -1.0)


def test_adaptive_damping_schedule() -> None:
    assert adaptive_damping(0.02, 0.01, 0.05, 0.001) == 0.001
    assert adaptive_damping(0.0, 0.01, 0.05) == pytest.approx(0.05)
    # λ² = λ_min² + λ_max² (1 − w/w₀)²: halfway to the singularity, half of λ_max
    assert adaptive_damping(0.005, 0.01, 0.05) == pytest.approx(0.025)
    for w in np.linspace(0.0, 0.01, 11):
        expected = np.sqrt(0.002**2 + 0.05**2 * (1 - w / 0.01) ** 2)
        assert adaptive_damping(w, 0.01, 0.05, 0.002) == pytest.approx(expected)


def test_orientation_error_is_the_rotation_vector() -> None:
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    angle = 0.4
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R_delta = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
    R = np.diag([-1.0, 1.0, -1.0])
    np.testing.assert_allclose(orientation_error(R_delta @ R, R), angle * axis, atol=1e-12)


def test_damper_force_opposes_and_saturates() -> None:
    F = damper_force([0.1, 0.0, 0.0, 0, 0, 0], (30, 30, 30), 12.0)
    np.testing.assert_allclose(F, [-3.0, 0.0, 0.0])
    F = damper_force([1.0, 1.0, 0.0], (30, 30, 30), 12.0)
    assert np.linalg.norm(F) == pytest.approx(12.0)
    np.testing.assert_allclose(F / np.linalg.norm(F), -np.array([1, 1, 0]) / np.sqrt(2))


def test_speed_scaling_keeps_direction_and_range_locking() -> None:
    qd_max = np.deg2rad([85, 85, 100, 75, 130, 135, 135])
    qdot = np.array([3.0, -1.0, 0.5, 0.0, 0.2, 0.1, -0.1])
    out, extra, f = scale_to_limits(qdot, qd_max, np.ones(3))
    assert np.max(np.abs(out) / qd_max) == pytest.approx(1.0)
    np.testing.assert_allclose(out / f, qdot)
    np.testing.assert_allclose(extra, f * np.ones(3))
    q_max = np.ones(7)
    lock = joints_to_lock(np.full(7, 0.99), np.array([1, -1, 1, 0, 0, 0, 0.0]), 0.01,
                          -q_max, q_max, 0.02)  # fmt: skip
    assert lock.tolist() == [True, False, True, False, False, False, False]
    np.testing.assert_allclose(clamp_step(np.full(7, 2.0), -q_max, q_max), q_max)
