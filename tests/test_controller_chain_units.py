"""Fast unit tests of the virtual chain and the command shaping near a ball
(:mod:`vlink.controller.virtual_chain`, :mod:`vlink.controller.shaping`,
:mod:`vlink.controller.bias_side`): identities, analytic answers, finite differences and the
exact boundaries of every test the code makes. The look-ahead of
:func:`~vlink.controller.bias_side.roomy_direction` runs on a point arm written here (its
first three joints are the tool's position, its Jacobian the identity), so every score has
a closed form. Nothing here steps a simulation; the file runs in a few seconds."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from vlink.controller.bias_side import _look_ahead, roomy_direction, tangent_basis
from vlink.controller.capsules import LinkCapsule
from vlink.controller.clearance import Balls
from vlink.controller.shaping import (
    ABSURD_SPEED,
    guard_elevation,
    norm3,
    sanitize_command,
    tangential_bias,
)
from vlink.controller.virtual_chain import (
    LINK_DIR,
    VirtualChain,
    augmented_jacobian,
    cross,
    rot_x,
    rot_y,
    rot_z,
    rotation_between,
)
from vlink.errors import InputError

X, Y, Z = np.eye(3)


def rodrigues(axis: np.ndarray, angle: float) -> np.ndarray:
    """The rotation by ``angle`` about the unit ``axis``: I + sin K + (1 − cos) K²."""
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K


def assert_rotation(R: np.ndarray) -> None:
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)


# -- virtual_chain: cross and the elementary rotations ---------------------------------------
def test_cross_is_numpys_cross_component_by_component() -> None:
    rng = np.random.default_rng(11)
    for _ in range(5):
        a, b = rng.normal(size=3), rng.normal(size=3)
        np.testing.assert_allclose(cross(a, b), np.cross(a, b), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(cross(X, Y), Z)
    np.testing.assert_array_equal(cross(Y, Z), X)
    np.testing.assert_array_equal(cross(Z, X), Y)


@pytest.mark.parametrize(
    ("rot", "axis", "image"),
    [(rot_x, X, (Y, Z)), (rot_y, Y, (Z, X)), (rot_z, Z, (X, Y))],
    ids=["x", "y", "z"],
)
def test_elementary_rotations(rot, axis: np.ndarray, image: tuple) -> None:
    """A quarter turn takes the next axis to the one after (x→y→z→x); any angle is
    Rodrigues' rotation about the axis, which it keeps; angles add."""
    src, dst = image
    np.testing.assert_allclose(rot(math.pi / 2) @ src, dst, atol=1e-15)
    np.testing.assert_allclose(rot(math.pi / 2) @ dst, -src, atol=1e-15)
    np.testing.assert_array_equal(rot(0.0), np.eye(3))
    for a in (0.3, -1.1, 2.5):
        R = rot(a)
        assert_rotation(R)
        np.testing.assert_allclose(R, rodrigues(axis, a), atol=1e-15)
        np.testing.assert_allclose(R @ axis, axis, atol=0)
    np.testing.assert_allclose(rot(0.3) @ rot(0.4), rot(0.7), atol=1e-15)


# -- virtual_chain: rotation_between ---------------------------------------------------------
def test_rotation_between_maps_a_onto_b_whatever_their_lengths() -> None:
    rng = np.random.default_rng(5)
    for _ in range(6):
        a, b = rng.normal(size=3), rng.normal(size=3)
        a *= rng.uniform(0.01, 5.0)
        b *= rng.uniform(0.01, 5.0)
        R = rotation_between(a, b)
        assert_rotation(R)
        np.testing.assert_allclose(R @ (a / np.linalg.norm(a)), b / np.linalg.norm(b), atol=1e-12)
        # the smallest rotation: about a × b, by the angle between them
        axis = np.cross(a, b) / np.linalg.norm(np.cross(a, b))
        ang = math.acos(float(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b)))
        np.testing.assert_allclose(R, rodrigues(axis, ang), atol=1e-12)
    # an obtuse pair and a known quarter turn
    np.testing.assert_allclose(rotation_between(3 * X, 0.5 * Y), rot_z(math.pi / 2), atol=1e-15)
    b = np.array([-1.0, 1.0, 0.0])
    np.testing.assert_allclose(rotation_between(X, b), rot_z(3 * math.pi / 4), atol=1e-15)


def test_rotation_between_works_in_double_precision_whatever_the_input() -> None:
    a32 = np.array([0.3, -0.7, 0.2], dtype=np.float32)
    b32 = np.array([-0.1, 0.4, 0.9], dtype=np.float32)
    a, b = a32.astype(np.float64), b32.astype(np.float64)
    for x, y in ((a32, b), (a, b32), ([1, 2, 2], [0, 0, 3])):
        R = rotation_between(x, y)
        assert R.dtype == np.float64
        xu = np.asarray(x, dtype=np.float64) / np.linalg.norm(np.asarray(x, dtype=np.float64))
        yu = np.asarray(y, dtype=np.float64) / np.linalg.norm(np.asarray(y, dtype=np.float64))
        np.testing.assert_allclose(R @ xu, yu, atol=1e-14)


def test_rotation_between_parallel_is_the_identity() -> None:
    np.testing.assert_array_equal(rotation_between(2 * X, 7 * X), np.eye(3))
    v = np.array([1.0, -2.0, 0.5])
    np.testing.assert_allclose(rotation_between(v, 3 * v), np.eye(3), atol=1e-15)


@pytest.mark.parametrize(
    ("a", "axis"),
    [
        (2.0 * X, Z),  # |a_x| >= 0.9: a × ŷ
        (np.array([0.0, -3.0, 0.0]), Z),  # a × x̂
        (0.5 * Z, Y),  # a × x̂
        (np.array([0.9, 0.3, math.sqrt(0.1)]), np.array([-math.sqrt(0.1), 0.0, 0.9])),  # a × ŷ
        (np.array([0.8, 0.6, 0.0]), Z),  # |a_x| < 0.9: a × x̂
        (np.array([0.6, 0.0, 0.8]), Y),  # a × x̂
    ],
)
def test_rotation_between_opposite_directions_is_a_half_turn(a: np.ndarray, axis) -> None:
    """a and −a: half a turn about a × x̂ (a × ŷ where |a_x| ≥ 0.9, the first being short)."""
    axis = axis / np.linalg.norm(axis)
    R = rotation_between(a, -2.5 * a)
    assert_rotation(R)
    np.testing.assert_allclose(R, 2.0 * np.outer(axis, axis) - np.eye(3), atol=1e-15)
    np.testing.assert_allclose(R @ a, -a, atol=1e-15)


def test_rotation_between_just_short_of_opposite_is_still_the_turn_about_a_cross_b() -> None:
    """a · b = −1 + 1e-12 exactly: the general formula (half a turn would leave R @ a's
    component along b's side at 0, not at b's 1.4e-6)."""
    b = np.array([-1.0 + 1e-12, 1.4141979198682754e-06, 0.0])
    assert float(X @ (b / np.linalg.norm(b))) == -1.0 + 1e-12
    R = rotation_between(X, b)
    assert (R @ X)[1] == pytest.approx(b[1], rel=1e-6)
    assert R[1, 0] - R[0, 1] == pytest.approx(2.0 * b[1], rel=1e-6)


# -- virtual_chain: the chain ----------------------------------------------------------------
P_TOOL = np.array([0.45, -0.12, 0.38])


def test_the_link_points_at_the_obstacle_with_length_d() -> None:
    for offset in ([0.3, 0.0, 0.0], [0.0, -0.02, 0.0], [0.1, 0.2, -0.3], [-1.0, -1.0, -1.0]):
        o = np.asarray(offset)
        ch = VirtualChain(P_TOOL, P_TOOL + o, 0.175)
        assert ch.d == 0.175 and ch.n_reanchors == 0
        np.testing.assert_array_equal(ch.theta, np.zeros(3))
        np.testing.assert_allclose(ch.link(), 0.175 * o / np.linalg.norm(o), atol=1e-15)
        np.testing.assert_allclose(ch.tip(P_TOOL), P_TOOL + ch.link(), atol=0)
        np.testing.assert_allclose(ch.R_anchor @ LINK_DIR, o / np.linalg.norm(o), atol=1e-15)
        assert_rotation(ch.R_anchor)


def test_link_dir_is_the_unit_diagonal() -> None:
    np.testing.assert_allclose(LINK_DIR, np.ones(3) / math.sqrt(3.0), atol=1e-16)


def test_a_tool_on_the_centre_points_the_link_down() -> None:
    """|p_obs − p_tool| ≤ 1e-9 m has no direction: the link points down (−z)."""
    for gap in (0.0, 1e-9):
        ch = VirtualChain(P_TOOL * 0, np.array([gap, 0.0, 0.0]), 0.2)
        np.testing.assert_allclose(ch.link(), [0.0, 0.0, -0.2], atol=1e-15)
    ch = VirtualChain(np.zeros(3), np.array([2e-9, 0.0, 0.0]), 0.2)
    np.testing.assert_allclose(ch.link(), [0.2, 0.0, 0.0], atol=1e-15)


@pytest.mark.parametrize("d", [0.0, -0.1, float("nan")])
def test_a_link_length_not_positive_is_refused(d: float) -> None:
    with pytest.raises(InputError, match=r"virtual link length must be > 0, got"):
        VirtualChain(P_TOOL, P_TOOL + X, d)


def test_rotation_is_the_anchor_then_z_y_x() -> None:
    ch = VirtualChain(P_TOOL, P_TOOL + np.array([0.1, -0.3, 0.2]), 0.2)
    th = np.array([0.3, -0.2, 0.4])
    expected = ch.R_anchor @ rot_z(0.3) @ rot_y(-0.2) @ rot_x(0.4)
    np.testing.assert_allclose(ch.rotation(th), expected, atol=1e-15)
    np.testing.assert_allclose(ch.link(th), 0.2 * expected @ LINK_DIR, atol=1e-15)
    np.testing.assert_allclose(ch.tip(P_TOOL, th), P_TOOL + 0.2 * expected @ LINK_DIR, atol=1e-15)
    # no argument: the chain's own θ
    ch.theta = th.copy()
    np.testing.assert_allclose(ch.rotation(), expected, atol=1e-15)
    np.testing.assert_allclose(ch.link(), ch.link(th), atol=0)
    np.testing.assert_allclose(ch.tip(P_TOOL), ch.tip(P_TOOL, th), atol=0)
    np.testing.assert_allclose(ch.jacobian_theta(), ch.jacobian_theta(th), atol=0)
    # a single-precision θ is evaluated in double precision
    th32 = th.astype(np.float32)
    th64 = th32.astype(np.float64)
    np.testing.assert_allclose(ch.rotation(th32), ch.rotation(th64), rtol=0, atol=1e-16)
    r32, J32 = ch.link_and_jacobian(th32)
    r64, J64 = ch.link_and_jacobian(th64)
    np.testing.assert_allclose(r32, r64, rtol=0, atol=1e-17)
    np.testing.assert_allclose(J32, J64, rtol=0, atol=1e-17)


@pytest.mark.parametrize(
    "theta", [(0.0, 0.0, 0.0), (0.3, -0.2, 0.4), (-0.45, 0.35, -0.1), (1.2, 1.4, -2.0)]
)
def test_jacobian_theta_is_the_links_derivative(theta) -> None:
    ch = VirtualChain(P_TOOL, P_TOOL + np.array([0.2, 0.1, -0.25]), 0.175)
    th = np.asarray(theta)
    eps = 1e-6
    J_fd = np.empty((3, 3))
    for j in range(3):
        dt = np.zeros(3)
        dt[j] = eps
        J_fd[:, j] = (ch.link(th + dt) - ch.link(th - dt)) / (2 * eps)
    J = ch.jacobian_theta(th)
    assert J.shape == (3, 3)
    np.testing.assert_allclose(J, J_fd, atol=1e-9)
    r, J2 = ch.link_and_jacobian(th)
    np.testing.assert_allclose(r, ch.link(th), atol=1e-15)
    np.testing.assert_array_equal(J2, J)
    # a spherical joint's tip moves on the sphere: J_θᵀ r = 0, rank 2
    np.testing.assert_allclose(J.T @ r, 0.0, atol=1e-15)
    assert np.linalg.matrix_rank(J, tol=1e-9) == 2


def test_integrate_adds_theta_dot_dt() -> None:
    ch = VirtualChain(P_TOOL, P_TOOL + Y, 0.2)
    R0 = ch.R_anchor.copy()
    ch.integrate([0.1, -0.2, 0.05], 0.5)
    np.testing.assert_array_equal(ch.theta, np.array([0.1, -0.2, 0.05]) * 0.5)
    ch.integrate(np.array([0.2, 0.1, -0.3]), 0.25)
    np.testing.assert_array_equal(
        ch.theta, np.array([0.1, -0.2, 0.05]) * 0.5 + np.array([0.2, 0.1, -0.3]) * 0.25
    )
    np.testing.assert_array_equal(ch.R_anchor, R0)
    assert ch.n_reanchors == 0
    # a single-precision rate is integrated in double precision
    ch = VirtualChain(P_TOOL, P_TOOL + Y, 0.2)
    rate = np.array([0.3, -0.7, 0.1], dtype=np.float32)
    ch.integrate(rate, 0.1)
    np.testing.assert_array_equal(ch.theta, rate.astype(np.float64) * 0.1)


def test_reanchoring_at_the_default_half_radian_folds_theta_and_keeps_the_tip() -> None:
    """|θ| = 0.5 exactly stays; past it (either sign) θ folds into R_a, the tip still."""
    ch = VirtualChain(P_TOOL, P_TOOL + np.array([0.1, 0.1, 0.0]), 0.175)
    assert ch.reanchor_rad == 0.5
    ch.integrate([0.5, 0.25, -0.5], 1.0)
    assert ch.n_reanchors == 0
    np.testing.assert_array_equal(ch.theta, [0.5, 0.25, -0.5])
    R_before = ch.rotation()
    tip_before = ch.tip(P_TOOL)
    ch.integrate([0.0, 0.0, -0.25], 0.5)  # θ₃ = −0.625
    assert ch.n_reanchors == 1
    np.testing.assert_array_equal(ch.theta, np.zeros(3))
    expected = R_before @ rot_x(-0.125)
    np.testing.assert_allclose(ch.R_anchor, expected, atol=1e-15)
    np.testing.assert_allclose(ch.tip(P_TOOL), tip_before + 0.175 * (expected - R_before)
                               @ LINK_DIR, atol=1e-15)  # fmt: skip
    tip = ch.tip(P_TOOL)
    ch.integrate([0.0, 0.6, 0.0], 1.0)
    assert ch.n_reanchors == 2
    np.testing.assert_array_equal(ch.theta, np.zeros(3))
    np.testing.assert_allclose(ch.link(), 0.175 * expected @ rot_y(0.6) @ LINK_DIR, atol=1e-15)
    assert not np.allclose(ch.tip(P_TOOL), tip)


def test_reanchoring_at_a_given_angle() -> None:
    ch = VirtualChain(P_TOOL, P_TOOL - Z, 0.2, reanchor_rad=0.1)
    assert ch.reanchor_rad == 0.1
    ch.integrate([0.1, 0.0, 0.0], 1.0)
    assert ch.n_reanchors == 0
    ch.integrate([0.0, -0.1, 0.0], 1.0)  # |θ| = 0.1 on two axes: still in
    assert ch.n_reanchors == 0
    ch.integrate([0.0, -0.01, 0.0], 1.0)
    assert ch.n_reanchors == 1
    np.testing.assert_array_equal(ch.theta, np.zeros(3))


# -- virtual_chain: augmented_jacobian -------------------------------------------------------
def test_augmented_jacobian_layout_with_zero_one_and_two_chains() -> None:
    """Chain i's rows 3i..3i+2 are [J_v, 0 .. J_θi .. 0], J_θi in columns m+3i..m+3i+2."""
    rng = np.random.default_rng(2)
    for m in (7, 2):
        J_v = rng.normal(size=(3, m))
        assert augmented_jacobian(J_v, []).shape == (0, m)
        a = VirtualChain(P_TOOL, P_TOOL + X, 0.2)
        b = VirtualChain(P_TOOL, P_TOOL + np.array([0.0, 0.3, -0.2]), 0.15)
        a.theta = np.array([0.1, 0.2, -0.3])
        J1 = augmented_jacobian(J_v.tolist(), [a])
        expected1 = np.hstack([J_v, a.jacobian_theta()])
        np.testing.assert_array_equal(J1, expected1)
        J2 = augmented_jacobian(J_v, [a, b])
        z = np.zeros((3, 3))
        expected2 = np.block([[J_v, a.jacobian_theta(), z], [J_v, z, b.jacobian_theta()]])
        assert J2.shape == (6, m + 6)
        np.testing.assert_array_equal(J2, expected2)
        c = VirtualChain(P_TOOL, P_TOOL - Z, 0.1)
        J3 = augmented_jacobian(J_v, [a, b, c])
        Ja, Jb, Jc = a.jacobian_theta(), b.jacobian_theta(), c.jacobian_theta()
        expected3 = np.block([[J_v, Ja, z, z], [J_v, z, Jb, z], [J_v, z, z, Jc]])
        assert J3.shape == (9, m + 9)
        np.testing.assert_array_equal(J3, expected3)


# -- shaping: norm3 and sanitize_command ------------------------------------------------------
def test_norm3() -> None:
    assert norm3(np.array([3.0, 4.0, 12.0])) == 13.0
    assert norm3(np.array([12.0, -3.0, 4.0])) == 13.0
    assert norm3(np.array([4.0, 12.0, -3.0])) == 13.0
    assert norm3(np.zeros(3)) == 0.0


def test_sanitize_command_passes_a_slow_command_and_clips_a_fast_one() -> None:
    v, status = sanitize_command(np.array([0.01, -0.02, 0.02]), 0.25)
    assert status == "ok"
    np.testing.assert_array_equal(v, [0.01, -0.02, 0.02])
    x = np.array([0.3, 0.0, 0.4, 1.0, 2.0, 3.0])  # a 6-D command: the linear part
    v, status = sanitize_command(x, 0.25)
    assert status == "clipped" and v.shape == (3,)
    np.testing.assert_allclose(v, [0.15, 0.0, 0.2], atol=1e-16)
    assert x[0] == 0.3  # the input is left alone
    v, status = sanitize_command(np.array([0.0, 0.3, 0.4]), 0.5)  # |v| = max_speed: kept
    assert status == "ok"
    np.testing.assert_array_equal(v, [0.0, 0.3, 0.4])
    v, status = sanitize_command(np.array([0.0, 0.3, 0.4, 9.0, 9.0, 9.0]), 0.4999)
    assert status == "clipped" and v.shape == (3,)
    np.testing.assert_allclose(v, [0.0, 0.3 * 0.9998, 0.4 * 0.9998], atol=1e-16)


def test_sanitize_command_rejects_non_finite_and_absurd_readings() -> None:
    assert ABSURD_SPEED == 1e6
    for bad in (
        [np.nan, 0.0, 0.0],
        [0.0, np.inf, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.0, np.nan],  # anywhere in the command
        [0.0, 0.0, 1e6 + 0.5],
        [-1e7, 0.0, 0.0],
    ):
        v, status = sanitize_command(np.asarray(bad), 0.25)
        assert status == "rejected" and v.shape == (3,)
        np.testing.assert_array_equal(v, np.zeros(3))
    v, status = sanitize_command(np.array([0.0, -1e6, 0.0]), 0.25)  # exactly the limit
    assert status == "clipped"
    np.testing.assert_allclose(v, [0.0, -0.25, 0.0], atol=0)


# -- shaping: guard_elevation -----------------------------------------------------------------
BALL = np.array([0.6, -0.1, 0.5])


def at_elevation(elev: float, azimuth: float = 0.3, d: float = 0.2) -> np.ndarray:
    """The tool at distance d from BALL, at this elevation [rad] seen from its centre."""
    return BALL + d * np.array([math.cos(elev) * math.cos(azimuth),
                                math.cos(elev) * math.sin(azimuth), math.sin(elev)])  # fmt: skip


def down_tangent(p: np.ndarray, c: np.ndarray = BALL) -> np.ndarray:
    e = (p - c) / np.linalg.norm(p - c)
    t = np.array([0.0, 0.0, -1.0]) + e[2] * e
    return t / np.linalg.norm(t)


@pytest.mark.parametrize(("elev_deg", "limit_deg"), [(-20, -15), (-85, -80), (-5, 0), (10, 30)])
def test_under_the_limit_the_guard_removes_exactly_the_downward_part(elev_deg, limit_deg) -> None:
    p = at_elevation(math.radians(elev_deg))
    down = down_tangent(p)
    e = (p - BALL) / np.linalg.norm(p - BALL)
    side = np.cross(e, down)
    v = 0.07 * down + 0.03 * side - 0.02 * e
    out = guard_elevation(v, p, BALL, math.radians(limit_deg))
    np.testing.assert_allclose(out, 0.03 * side - 0.02 * e, atol=1e-15)
    # upward, sideways and radial commands pass (to the rounding of their zero downward part)
    lim = math.radians(limit_deg)
    for w in (-0.05 * down, -0.02 * down - 0.04 * e):
        np.testing.assert_array_equal(guard_elevation(w, p, BALL, lim), w)
    w = 0.03 * side + 0.01 * e
    np.testing.assert_allclose(guard_elevation(w, p, BALL, lim), w, atol=1e-16)


@pytest.mark.parametrize(("elev_deg", "limit_deg"), [(-10, -15), (0, -15), (-70, -80), (40, 30)])
def test_above_the_limit_the_guard_passes_everything(elev_deg, limit_deg) -> None:
    p = at_elevation(math.radians(elev_deg))
    v = 0.08 * down_tangent(p) + np.array([0.01, -0.02, 0.0])
    np.testing.assert_array_equal(guard_elevation(v, p, BALL, math.radians(limit_deg)), v)


def test_the_elevation_limit_is_exclusive() -> None:
    """A tool exactly at the limit is guarded; one a hair above is not."""
    c = np.zeros(3)
    p = np.array([0.6, 0.0, -0.8])  # elevation sin = −0.8, exactly
    limit = math.asin(-0.8)
    assert math.sin(limit) == -0.8
    down = down_tangent(p, c)
    v = 0.05 * down + np.array([0.0, 0.02, 0.0])
    np.testing.assert_allclose(guard_elevation(v, p, c, limit), [0.0, 0.02, 0.0], atol=1e-15)
    lower = math.asin(np.nextafter(-0.8, -1.0))
    np.testing.assert_array_equal(guard_elevation(v, p, c, lower), v)


def test_the_guard_is_off_at_minus_a_right_angle() -> None:
    """min_elevation ≤ −π/2 + 1e-9 switches it off; a tool (almost) straight under the ball
    then keeps a command the guard otherwise removes."""
    c = np.zeros(3)
    p = np.array([1e-8, 0.0, -1.0])  # rel_z / |rel| rounds to −1: under every limit
    v = np.array([-0.1, 0.0, 0.0])  # along the (horizontal) downward tangent
    for off in (-math.pi / 2 + 1e-9, -math.pi / 2, -2.0):
        np.testing.assert_array_equal(guard_elevation(v, p, c, off), v)
    np.testing.assert_allclose(guard_elevation(v, p, c, -math.pi / 2 + 3e-9), 0.0, atol=1e-16)


def test_the_downward_tangent_of_length_1e_9_is_still_a_direction() -> None:
    """1e-9 off straight under the ball: −ẑ's tangent part has length 1e-9 exactly, which
    is kept (horizontal, away from the axis); below that there is no "lower"."""
    c = np.zeros(3)
    v = np.array([-0.1, 0.0, 0.0])
    p = np.array([1e-9, 0.0, -1.0])
    assert norm3(np.array([0.0, 0.0, -1.0]) - p) == 1e-9  # the tangent part's length
    np.testing.assert_allclose(guard_elevation(v, p, c, math.radians(-15.0)), 0.0, atol=1e-16)
    p = np.array([0.5e-9, 0.0, -1.0])
    np.testing.assert_array_equal(guard_elevation(v, p, c, math.radians(-15.0)), v)


def test_the_guard_on_the_centre_and_straight_under_it() -> None:
    lim = math.radians(-15.0)
    v = np.array([0.02, -0.03, -0.05])
    np.testing.assert_array_equal(guard_elevation(v, BALL.copy(), BALL, lim), v)
    c = np.zeros(3)
    np.testing.assert_array_equal(guard_elevation(v, np.array([0.0, 0.0, -0.2]), c, lim), v)
    # |rel| = 1e-9 exactly is not "on the centre": the tool is guarded
    p = np.array([0.6e-9, 0.0, -0.8e-9])
    assert norm3(p) == 1e-9
    w = 0.05 * down_tangent(p, c)
    np.testing.assert_allclose(guard_elevation(w, p, c, lim), 0.0, atol=1e-16)


# -- shaping: tangential_bias ----------------------------------------------------------------
def test_the_bias_is_beta_vr_less_vt_along_the_preferred_side() -> None:
    c = np.array([0.6, 0.0, 0.5])
    p = c + np.array([-0.2, 0.0, 0.0])  # u = +x
    up = np.array([0.3, 0.0, 2.0])  # projects onto +z
    for v, vt in (
        (np.array([0.1, 0.0, 0.0]), 0.0),
        (np.array([0.1, 0.01, 0.0]), 0.01),
        (np.array([0.2, 0.0, -0.03]), 0.03),
    ):
        b = tangential_bias(v, p, c, 0.5, up)
        np.testing.assert_allclose(b, [0.0, 0.0, 0.5 * v[0] - vt], atol=1e-16)
    # another side, beta and direction
    b = tangential_bias(np.array([0.0, 0.0, -0.4]), c + 0.3 * Z, c, 0.25, np.array([1.0, 1.0, 7]))
    np.testing.assert_allclose(b, 0.1 * np.array([1.0, 1.0, 0.0]) / math.sqrt(2), atol=1e-16)


def test_no_bias_where_none_is_needed() -> None:
    c = np.array([0.6, 0.0, 0.5])
    p = c + np.array([-0.2, 0.0, 0.0])
    up = Z
    zero = np.zeros(3)
    cases = [
        (np.array([0.1, 0.0, 0.06]), 0.5),  # enough tangential speed already
        (np.array([0.1, 0.05, 0.0]), 0.5),  # |v_t| = β v_r exactly
        (np.array([-0.1, 0.0, 0.0]), 0.5),  # moving away
        (np.array([-0.1, 0.0, 0.001]), 0.5),  # moving away with a small tangential part
        (np.array([0.0, 0.0, 0.0]), 0.5),  # still
        (np.array([0.1, 0.0, 0.0]), 0.0),  # β = 0
        (np.array([0.1, 0.0, 0.0]), -0.5),  # β < 0
    ]
    for v, beta in cases:
        b = tangential_bias(v, p, c, beta, up)
        assert b.shape == (3,)
        np.testing.assert_array_equal(b, zero)
    np.testing.assert_array_equal(tangential_bias(X, c, c, 0.5, up), zero)  # on the centre
    # β ≤ 0 switches the bias off whatever the command
    for beta in (0.0, -0.5):
        b = tangential_bias(np.array([np.nan, 0.0, 0.0]), p, c, beta, up)
        np.testing.assert_array_equal(b, zero)


def test_the_bias_of_a_tool_1e_9_from_the_centre() -> None:
    """|u| = 1e-9 exactly still has a direction: the bias is given."""
    c = np.array([1e-9, 0.0, 0.0])
    assert norm3(c) == 1e-9
    b = tangential_bias(np.array([0.2, 0.0, 0.0]), np.zeros(3), c, 0.5, Z)
    np.testing.assert_allclose(b, [0.0, 0.0, 0.1], atol=1e-16)


@pytest.mark.parametrize(
    ("u", "t"),
    [
        (Z, X),  # |u_z| ≥ 0.9: x̂ projected
        (-Z, X),
        (np.array([math.sqrt(0.19), 0.0, 0.9]), np.array([0.9, 0.0, -math.sqrt(0.19)])),
        (np.array([0.0, math.sqrt(0.19), -0.9]), X),
        (np.array([0.6, 0.0, 0.8]), np.array([0.0, 1.0, 0.0])),  # |u_z| < 0.9: (−u_y, u_x, 0)
        (X, Y),
        (np.array([0.0, -1.0, 0.0]), X),
    ],
)
def test_the_bias_when_the_preferred_direction_is_along_the_ray(u: np.ndarray, t) -> None:
    c, p = np.zeros(3), -u  # |u| = 1 exactly: u_z = 0.9 stays 0.9
    for pref in (u, -3.0 * u):
        b = tangential_bias(0.1 * u, p, c, 0.5, pref)
        np.testing.assert_allclose(b, 0.05 * t, atol=1e-15)


def test_the_bias_switches_to_the_fallback_below_1e_6_of_projection() -> None:
    c = np.zeros(3)
    p = -0.2 * X  # u = +x
    v = np.array([0.1, 0.0, 0.0])
    # preferred direction's tangent part 1e-6 exactly: used as it is
    b = tangential_bias(v, p, c, 0.5, np.array([5.0, 0.0, 1e-6]))
    np.testing.assert_allclose(b, [0.0, 0.0, 0.05], atol=1e-16)
    b = tangential_bias(v, p, c, 0.5, np.array([5.0, 0.0, 0.9e-6]))
    np.testing.assert_allclose(b, [0.0, 0.05, 0.0], atol=1e-16)
    b = tangential_bias(v, p, c, 0.5, np.array([5.0, 0.0, 0.5]))  # short but not degenerate
    np.testing.assert_allclose(b, [0.0, 0.0, 0.05], atol=1e-16)


# -- bias_side: tangent_basis ----------------------------------------------------------------
def test_tangent_basis_is_right_handed_and_starts_along_the_preferred_side() -> None:
    rng = np.random.default_rng(8)
    for _ in range(5):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        pref = rng.normal(size=3) * 3.0
        e1, e2 = tangent_basis(u, pref)
        B = np.array([u, e1, e2])
        np.testing.assert_allclose(B @ B.T, np.eye(3), atol=1e-14)
        np.testing.assert_allclose(e2, np.cross(u, e1), atol=1e-15)
        proj = pref - (pref @ u) * u
        np.testing.assert_allclose(e1, proj / np.linalg.norm(proj), atol=1e-14)
    e1, e2 = tangent_basis(X, np.array([0.7, 0.0, 0.5]))  # a short projection is kept
    np.testing.assert_allclose(e1, Z, atol=1e-16)
    np.testing.assert_allclose(e2, -Y, atol=1e-16)


@pytest.mark.parametrize(
    ("u", "e1"),
    [
        (Z, X),
        (np.array([math.sqrt(0.19), 0.0, 0.9]), np.array([0.9, 0.0, -math.sqrt(0.19)])),
        (np.array([0.0, math.sqrt(0.19), -0.9]), X),
        (np.array([0.6, 0.0, 0.8]), Y),
        (Y, -X),
    ],
)
def test_tangent_basis_when_the_preferred_direction_is_along_u(u: np.ndarray, e1) -> None:
    for pref in (2.0 * u, -u):
        a, b = tangent_basis(u, pref)
        np.testing.assert_allclose(a, e1, atol=1e-15)
        np.testing.assert_allclose(b, np.cross(u, e1), atol=1e-15)


def test_tangent_basis_threshold_is_1e_6() -> None:
    e1, _ = tangent_basis(X, np.array([5.0, 0.0, 1e-6]))  # |projection| = 1e-6: used
    np.testing.assert_allclose(e1, Z, atol=1e-16)
    e1, _ = tangent_basis(X, np.array([5.0, 0.0, 0.9e-6]))  # below: the fallback
    np.testing.assert_allclose(e1, Y, atol=1e-16)


# -- bias_side: the look-ahead on a point arm ------------------------------------------------
class PointArm:
    """Six joints: q[:3] is the tool's position, q[3:] three idle joints; J = I (6, 6).

    Capsules: the tool, a point of radius ``tool_radius`` on joint 1 (at q[:3]); and with
    ``base_radius`` a point on joint 0, fixed at the origin."""

    def __init__(self, q_min, q_max, base_radius: float | None = None, tool_radius=0.02):
        self.q_min, self.q_max = np.asarray(q_min, float), np.asarray(q_max, float)
        caps = [LinkCapsule("tool", 1, np.zeros(3), np.zeros(3), tool_radius)]
        if base_radius is not None:
            caps.append(LinkCapsule("base", 0, np.zeros(3), np.zeros(3), base_radius))
        self.capsules = tuple(caps)

    def kinematics(self, q):
        return q[:3].copy(), np.eye(3), np.eye(6)

    def joint_kinematics(self, q):
        oMi = [SimpleNamespace(rotation=np.eye(3), translation=np.zeros(3)),
               SimpleNamespace(rotation=np.eye(3), translation=q[:3].copy())]  # fmt: skip
        return q[:3].copy(), np.eye(3), np.eye(6), oMi, []


WIDE = PointArm([-10.0] * 6, [10.0] * 6)
O = np.array([0.5, 0.1, 0.3])  # the obstacle the chain is on
D = 0.2


def balls_of(centers, radii, inflation) -> Balls:
    c = np.asarray(centers, dtype=np.float64)
    return Balls(c, np.asarray(radii, float), np.zeros_like(c), np.asarray(inflation, float))


def slide(p: np.ndarray, t: np.ndarray, steps: int, step_m: float) -> list[np.ndarray]:
    """The tool's positions sliding ``steps`` times ``step_m`` along t̂ on the sphere
    (the module docstring), with the same floating-point expression."""
    out = []
    for _ in range(steps):
        rel = p - O + step_m * t
        p = O + D * rel / np.linalg.norm(rel)
        out.append(p)
    return out


def q_at(p: np.ndarray, idle=(0.0, 0.0, 0.0)) -> np.ndarray:
    return np.concatenate([p, np.asarray(idle, float)])


def test_look_ahead_scores_the_least_clearance_less_inflation() -> None:
    p = O + np.array([-D, 0.0, 0.0])
    t = np.array([0.0, 0.6, 0.8])
    end = slide(p, t, 2, 0.05)[-1]
    assert np.linalg.norm(end - p) > 0.05  # it moved
    near = end + np.array([0.0, 0.2, 0.0])  # a ball 0.2 m from where the tool ends
    balls = balls_of([O, near, near + 5.0], [0.0, 0.04, 0.0], [0.01, 0.03, 0.0])
    s = _look_ahead(WIDE, q_at(p), p, O, t, [], balls, D, -1.0, 0.0, 0.05, 2)
    assert s == pytest.approx(0.2 - 0.02 - 0.04 - 0.03, abs=1e-6)
    # the obstacle's own ball, the nearest: d − ρ − r_o − inflation
    balls = balls_of([O, near], [0.12, 0.04], [0.02, 0.0])
    s = _look_ahead(WIDE, q_at(p), p, O, t, [], balls, D, -1.0, 0.0, 0.05, 2)
    assert s == pytest.approx(D - 0.02 - 0.12 - 0.02, abs=1e-6)
    # no step: the clearance where the tool is
    s = _look_ahead(WIDE, q_at(p), p, O, t, [], balls, D, -1.0, 0.0, 0.05, 0)
    assert s == pytest.approx(D - 0.02 - 0.12 - 0.02, abs=1e-12)
    balls = balls_of([p + np.array([0.0, 0.0, 0.1])], [0.01], [0.0])
    s = _look_ahead(WIDE, q_at(p), p, O, t, [], balls, D, -1.0, 0.0, 0.05, 0)
    assert s == pytest.approx(0.1 - 0.03, abs=1e-12)


def test_look_ahead_scores_the_tool_inside_another_threshold_sphere() -> None:
    p = O + np.array([-D, 0.0, 0.0])
    t = np.array([0.0, -1.0, 0.0])
    for steps, step_m in ((1, 0.05), (2, 0.05), (3, 0.02), (2, 0.08)):
        end = slide(p, t, steps, step_m)[-1]
        c1 = end + np.array([0.0, -0.15, 0.05])
        c2 = end + np.array([0.3, 0.0, 0.0])
        balls = balls_of([O], [0.0], [0.0])  # clearance to O: about 0.18
        s = _look_ahead(WIDE, q_at(p), p, O, t, [c1, c2], balls, D, -1.0, 0.0, step_m, steps)
        assert s == pytest.approx(math.hypot(0.15, 0.05) - D, abs=1e-12)
        s = _look_ahead(WIDE, q_at(p), p, O, t, [c2], balls, D, -1.0, 0.0, step_m, steps)
        assert s == pytest.approx(0.3 - D, abs=1e-12)


def test_look_ahead_follows_the_arm_by_damped_least_squares() -> None:
    """The clearance is the arm's, at q after the steps (J = I: q[:3] lands on each target
    to the damping's 1e-6), not the slid point's."""
    p = O + np.array([-D, 0.0, 0.0])
    t = Z
    ends = slide(p, t, 2, 0.05)
    far = np.array([10.0, 0.0, 0.0])
    balls = balls_of([far], [0.0], [0.0])
    s = _look_ahead(WIDE, q_at(p), p, O, t, [], balls, D, -1.0, 0.0, 0.05, 2)
    # q₁ = q₀ + (p₁ − p₀)/(1 + 1e-6), q₂ = q₁ + (p₂ − p₁)/(1 + 1e-6)
    q1 = p + (ends[0] - p) / (1.0 + 1e-6)
    q2 = q1 + (ends[1] - ends[0]) / (1.0 + 1e-6)
    assert s == pytest.approx(np.linalg.norm(q2 - far) - 0.02, abs=1e-12)
    assert abs(s - (np.linalg.norm(ends[1] - far) - 0.02)) > 1e-9


def test_look_ahead_stops_under_the_elevation_limit() -> None:
    """Each target's elevation sin (z − z_o)/d below sin_min scores −∞; at it, it passes."""
    p = O + D * np.array([math.cos(-0.5), 0.0, math.sin(-0.5)])
    t = Z  # up: the first target is the lowest
    first = slide(p, t, 1, 0.05)[0]
    at = (first[2] - O[2]) / D
    balls = balls_of([O], [0.0], [0.0])
    args = (balls, D)
    s = _look_ahead(WIDE, q_at(p), p, O, t, [], *args, at, 0.0, 0.05, 2)
    assert s == pytest.approx(D - 0.02, abs=1e-6)
    above = np.nextafter(at, 1.0)
    assert _look_ahead(WIDE, q_at(p), p, O, t, [], *args, above, 0.0, 0.05, 2) == -np.inf
    # going down: the second target is the first under the limit
    t = -Z
    lows = slide(p, t, 2, 0.05)
    second = (lows[1][2] - O[2]) / D
    lim = 0.5 * (second + (lows[0][2] - O[2]) / D)
    assert _look_ahead(WIDE, q_at(p), p, O, t, [], *args, lim, 0.0, 0.05, 1) > 0.0
    assert _look_ahead(WIDE, q_at(p), p, O, t, [], *args, lim, 0.0, 0.05, 2) == -np.inf
    # a d other than 1 divides: sin = 0.5 at d = 0.2 is 0.1 m above the centre
    q = O + np.array([-D * math.sqrt(0.75), 0.0, 0.1])
    slid = slide(q, Y, 1, 0.01)[0]
    sin_end = (slid[2] - O[2]) / D
    assert _look_ahead(WIDE, q_at(q), q, O, Y, [], *args, sin_end - 1e-9, 0.0, 0.01, 1) > 0
    assert _look_ahead(WIDE, q_at(q), q, O, Y, [], *args, sin_end + 1e-9, 0.0, 0.01, 1) == -np.inf


@pytest.mark.parametrize("j", [3, 4, 5])
def test_look_ahead_stops_at_a_joint_past_its_range_less_the_margin(j: int) -> None:
    """The idle joints do not move (J = I): a joint exactly at q_max − margin or
    q_min + margin passes; a hair beyond either scores −∞."""
    lo, hi, margin = -1.0, 1.5, 0.25
    arm = PointArm([-10, -10, -10, lo, lo, lo], [10, 10, 10, hi, hi, hi])
    p = O + np.array([-D, 0.0, 0.0])
    balls = balls_of([O], [0.0], [0.0])

    def score(value: float) -> float:
        idle = np.zeros(3)
        idle[j - 3] = value
        return _look_ahead(arm, q_at(p, idle), p, O, Y, [], balls, D, -1.0, margin, 0.05, 2)

    assert score(hi - margin) == pytest.approx(D - 0.02, abs=1e-6)
    assert score(lo + margin) == pytest.approx(D - 0.02, abs=1e-6)
    assert score(np.nextafter(hi - margin, 9.0)) == -np.inf
    assert score(np.nextafter(lo + margin, -9.0)) == -np.inf


def test_look_ahead_stops_where_the_slide_takes_a_moving_joint_out() -> None:
    """The tool's own joints: the slide along −y passes a y-limit at the second step."""
    p = O + np.array([-D, 0.0, 0.0])
    ends = slide(p, -Y, 2, 0.05)
    y_lim = 0.5 * (ends[0][1] + ends[1][1])
    arm = PointArm([-10, y_lim, -10, -1, -1, -1], [10] * 6)
    balls = balls_of([O], [0.0], [0.0])
    assert _look_ahead(arm, q_at(p), p, O, -Y, [], balls, D, -1.0, 0.0, 0.05, 1) > 0
    assert _look_ahead(arm, q_at(p), p, O, -Y, [], balls, D, -1.0, 0.0, 0.05, 2) == -np.inf
    # the same limit a margin further in stops the first step already
    margin = ends[0][1] - y_lim + 1e-3
    assert _look_ahead(arm, q_at(p), p, O, -Y, [], balls, D, -1.0, margin, 0.05, 1) == -np.inf
    arm = PointArm([-10] * 6, [10, 2 * p[1] - y_lim, 10, 1, 1, 1])  # the mirror: +y
    assert _look_ahead(arm, q_at(p), p, O, Y, [], balls, D, -1.0, 0.0, 0.05, 1) > 0
    assert _look_ahead(arm, q_at(p), p, O, Y, [], balls, D, -1.0, 0.0, 0.05, 2) == -np.inf


# -- bias_side: roomy_direction --------------------------------------------------------------
UP = Z
P0 = O + np.array([-D, 0.0, 0.0])  # u = +x: e1 = up, e2 = u × e1 = −y
T45 = np.array([0.0, -1.0, 1.0]) / math.sqrt(2)  # the second of 8 directions
#: a ball 0.15 m from the tool on the side opposite T45: sliding along T45 gets furthest
B_OPP = P0 - 0.15 * T45
#: a y-limit between the second and the third step along T45 (the default two pass)
Y_LIM = 0.5 * (slide(P0, T45, 3, 0.05)[1][1] + slide(P0, T45, 3, 0.05)[2][1])
ROOMY_ARM = PointArm([-10, Y_LIM, -10, -1, -1, -1], [10] * 6)
CENTERS = {3: O, 5: B_OPP}
ROOMY_BALLS = balls_of([O, B_OPP], [0.0, 0.01], [0.0, 0.0])


def directions(n: int = 8) -> list[np.ndarray]:
    e1, e2 = Z, -Y
    return [math.cos(2 * math.pi * i / n) * e1 + math.sin(2 * math.pi * i / n) * e2
            for i in range(n)]  # fmt: skip


def roomy(**kw) -> np.ndarray:
    return roomy_direction(ROOMY_ARM, q_at(P0), P0.copy(), 3, CENTERS, ROOMY_BALLS, D, UP,
                           -math.pi / 2, 0.0, **kw)  # fmt: skip


def scores(**kw) -> list[float]:
    step_m, steps = kw.get("step_m", 0.05), kw.get("steps", 2)
    return [_look_ahead(ROOMY_ARM, q_at(P0), P0, O, t, [B_OPP], ROOMY_BALLS, D, -1.0, 0.0,
                        step_m, steps) for t in directions(kw.get("n_dirs", 8))]  # fmt: skip


def test_roomy_direction_with_its_defaults_goes_away_from_the_other_ball() -> None:
    """Two steps of 5 cm, 8 directions, ties within 1 cm: T45 wins by 1.7 cm."""
    s = scores()
    assert int(np.argmax(s)) == 1 and s[1] - max(s[0], s[2]) > 0.015
    assert s[1] - s[0] < 0.02
    out = roomy()
    np.testing.assert_allclose(out, T45, atol=1e-15)
    assert np.linalg.norm(out) == pytest.approx(1.0)
    # the same with every argument spelled out
    np.testing.assert_allclose(roomy(step_m=0.05, steps=2, n_dirs=8, tie_m=0.01), T45, atol=1e-15)
    # a third step takes the T45 slide past the y-limit
    assert scores(steps=3)[1] == -np.inf
    assert np.abs(roomy(steps=3) - T45).max() > 0.1


def test_roomy_direction_takes_the_first_within_the_tie() -> None:
    s = scores()
    tie = s[1] - s[0]
    assert s[1] - tie == s[0]  # the boundary, exactly
    np.testing.assert_array_equal(roomy(tie_m=tie), UP)
    np.testing.assert_allclose(roomy(tie_m=np.nextafter(tie, 0.0)), T45, atol=1e-15)
    np.testing.assert_allclose(roomy(tie_m=0.0), T45, atol=1e-15)
    np.testing.assert_array_equal(roomy(tie_m=0.02), UP)


def test_roomy_direction_keeps_the_first_of_equal_best_scores() -> None:
    """A fixed base capsule near a ball bounds every direction's score at the same value;
    the preferred one (down) and its neighbours go under the elevation limit: of the five
    equal ones the first, +y (i = 2), wins over the last, −y (i = 6)."""
    arm = PointArm([-10] * 6, [10] * 6, base_radius=0.1)
    x_ball = np.array([-0.5, 0.0, 0.0])  # 0.5 m from the base: 0.2 − 0.05 inflation
    centers = {7: O, 1: x_ball}
    balls = balls_of([O, x_ball], [0.0, 0.2], [0.0, 0.05])
    down = -Z
    out = roomy_direction(arm, q_at(P0), P0, 7, centers, balls, D, down, math.asin(-0.1), 0.0)
    np.testing.assert_allclose(out, Y, atol=1e-15)


def test_roomy_direction_leaves_the_obstacle_out_of_the_others() -> None:
    """The chain's own obstacle is at distance d from every slid tool (score ≈ 0): counted
    among the others, it would make all directions tie and the first win."""
    arm = PointArm([-10] * 6, [10] * 6)
    out = roomy_direction(arm, q_at(P0), P0, 3, CENTERS, ROOMY_BALLS, D, UP, -math.pi / 2, 0.0)
    np.testing.assert_allclose(out, T45, atol=1e-15)
    # keyed the other way round, the same obstacles give the same answer
    centers = {5: O, 3: B_OPP}
    out = roomy_direction(arm, q_at(P0), P0, 5, centers, ROOMY_BALLS, D, UP, -math.pi / 2, 0.0)
    np.testing.assert_allclose(out, T45, atol=1e-15)


def test_roomy_direction_with_the_tool_on_the_centre_and_no_directions() -> None:
    pref = np.array([0.0, 3.0, 4.0])
    # on the centre: the preferred direction, made unit
    for gap in (0.0, 0.5e-9):
        c = {3: P0 + np.array([gap, 0.0, 0.0])}
        out = roomy_direction(WIDE, q_at(P0), P0, 3, c, ROOMY_BALLS, D, pref, -1.5, 0.0)
        np.testing.assert_allclose(out, [0.0, 0.6, 0.8], atol=1e-16)
    # 1e-9 away is not on it: e1, the preferred one's tangent part, wins a tie of equals
    c = {3: np.array([1e-9, 0.0, 0.0])}
    pref = np.array([0.6, 0.0, 0.8])
    out = roomy_direction(WIDE, q_at(np.zeros(3)), np.zeros(3), 3, c, balls_of([c[3]], [0.0],
                          [0.0]), D, pref, -math.pi / 2, 0.0)  # fmt: skip
    np.testing.assert_allclose(out, Z, atol=1e-15)
    # no directions to try: e1
    out = roomy(n_dirs=0)
    np.testing.assert_array_equal(out, UP)


def test_roomy_direction_under_the_elevation_limit() -> None:
    """A limit above the tool: every direction scores −∞ and the preferred one's stays."""
    out = roomy_direction(WIDE, q_at(P0), P0, 3, CENTERS, ROOMY_BALLS, D, UP, 0.5, 0.0)
    np.testing.assert_array_equal(out, UP)
    # a limit at sin = −0.1: going down (i = 3, 4, 5) is out; T45 still wins
    lim = math.asin(-0.1)
    out = roomy_direction(WIDE, q_at(P0), P0, 3, CENTERS, ROOMY_BALLS, D, UP, lim, 0.0)
    np.testing.assert_allclose(out, T45, atol=1e-15)


def test_roomy_direction_joint_margin_rules_a_side_out() -> None:
    """A margin that the T45 slide crosses on its second step at the y-limit: the next
    best, up (the preferred one), wins."""
    ends = slide(P0, T45, 2, 0.05)
    arm = PointArm([-10, ends[1][1] - 0.004, -10, -1, -1, -1], [10] * 6)
    out = roomy_direction(arm, q_at(P0), P0, 3, CENTERS, ROOMY_BALLS, D, UP, -math.pi / 2, 0.0)
    np.testing.assert_allclose(out, T45, atol=1e-15)
    out = roomy_direction(arm, q_at(P0), P0, 3, CENTERS, ROOMY_BALLS, D, UP, -math.pi / 2, 0.005)
    np.testing.assert_array_equal(out, UP)
