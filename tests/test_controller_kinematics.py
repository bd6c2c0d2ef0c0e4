"""Kinematics: Pinocchio Jacobians against finite differences, the real limits, the IK, and
agreement with the pybullet model the simulation checks collisions on."""

from __future__ import annotations

import numpy as np
import pytest

from vlink.controller.kinematics import IIWA_QD_LIMIT_DEG, ArmModel
from vlink.controller.virtual_chain import rotation_between
from vlink.study.sim import SimWorld

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def arm() -> ArmModel:
    return ArmModel()


def _random_q(arm: ArmModel, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(0.8 * arm.q_min, 0.8 * arm.q_max)


def test_tool_jacobian_matches_finite_differences(arm: ArmModel) -> None:
    rng = np.random.default_rng(0)
    eps = 1e-6
    for _ in range(5):
        q = _random_q(arm, rng)
        _, R0, J = arm.kinematics(q)
        J_fd = np.zeros((6, 7))
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = eps
            p_p, R_p = arm.tool_pose(q + dq)
            p_m, R_m = arm.tool_pose(q - dq)
            J_fd[:3, i] = (p_p - p_m) / (2 * eps)
            # angular velocity in the world frame: vee((R_p - R_m)/2eps R0^T)
            W = (R_p - R_m) / (2 * eps) @ R0.T
            J_fd[3:, i] = [W[2, 1], W[0, 2], W[1, 0]]
        np.testing.assert_allclose(J, J_fd, atol=1e-7)


def test_limits_are_the_data_sheet_not_the_urdf(arm: ArmModel) -> None:
    assert arm.model.velocityLimit.max() == pytest.approx(10.0)  # what the URDF says
    np.testing.assert_allclose(np.rad2deg(arm.qd_max), IIWA_QD_LIMIT_DEG)
    np.testing.assert_allclose(np.rad2deg(arm.q_max), [170, 120, 170, 120, 170, 120, 175])
    np.testing.assert_allclose(arm.q_min, -arm.q_max)


def test_tool_offset_moves_the_tool_point(arm: ArmModel) -> None:
    longer = ArmModel(tool_offset=(0.0, 0.0, 0.245))
    q = arm.q_home
    p_a, R = arm.tool_pose(q)
    p_b, _ = longer.tool_pose(q)
    np.testing.assert_allclose(p_b - p_a, R @ [0, 0, 0.1], atol=1e-12)
    with pytest.raises(ValueError, match="tool_offset"):
        ArmModel(tool_offset=(0.0, np.nan, 0.1))
    with pytest.raises(ValueError, match="not in the URDF"):
        ArmModel(flange_link="no_such_link")


def test_ik_reaches_a_pose_within_limits(arm: ArmModel) -> None:
    R_down = np.diag([-1.0, 1.0, -1.0])
    q = arm.solve_ik([0.5, -0.2, 0.45], R_down)
    p, R = arm.tool_pose(q)
    np.testing.assert_allclose(p, [0.5, -0.2, 0.45], atol=1e-5)
    np.testing.assert_allclose(R, R_down, atol=1e-5)
    assert arm.within_limits(q)
    with pytest.raises(ValueError, match="IK did not reach"):
        arm.solve_ik([3.0, 0.0, 0.4], R_down)


def test_pinocchio_and_pybullet_agree_on_the_flange() -> None:
    arm = ArmModel()
    rng = np.random.default_rng(1)
    with SimWorld() as world:
        for _ in range(5):
            q = _random_q(arm, rng)
            world.set_q(q)
            p_pin, _ = arm.flange_pose(q)
            np.testing.assert_allclose(world.link_position(6), p_pin, atol=1e-6)


def test_rotation_between_turns_a_into_b() -> None:
    rng = np.random.default_rng(2)
    for _ in range(50):
        a, b = rng.normal(size=3), rng.normal(size=3)
        R = rotation_between(a, b)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(R @ (a / np.linalg.norm(a)), b / np.linalg.norm(b), atol=1e-12)
    R = rotation_between([1.0, 0, 0], [-1.0, 0, 0])  # antiparallel
    np.testing.assert_allclose(R @ [1.0, 0, 0], [-1.0, 0, 0], atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
