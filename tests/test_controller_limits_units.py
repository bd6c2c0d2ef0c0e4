"""Eq. (1)'s pieces and the joint limits, one function at a time, on hand-built inputs.

:mod:`vlink.controller.limits` (speed scaling that keeps the direction, the priority scale
that slows only the operator's part, range locking and clamping) and
:mod:`vlink.controller.dls` (the Cholesky solve, the damped least-squares inverse, the
manipulability and its damping schedule, the orientation hold, the commanded twist), each
checked against identities and known answers, with the boundaries of every branch probed
on values that floating point represents exactly. No arm model, no simulation: the whole
file runs in well under a second.
"""

from __future__ import annotations

import numpy as np
import pytest

from vlink.controller.dls import (
    adaptive_damping,
    dls_inverse,
    dls_qdot,
    manipulability,
    orientation_error,
    spd_solve,
    teleop_twist,
)
from vlink.controller.limits import (
    clamp_step,
    joints_to_lock,
    priority_scale,
    scale_to_limits,
    speed_scale,
)
from vlink.errors import InputError


def _rot(axis, angle: float) -> np.ndarray:
    """Rodrigues: the rotation of ``angle`` [rad] about the unit ``axis``."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


def _spd(rng: np.random.Generator, n: int) -> np.ndarray:
    M = rng.standard_normal((n, n))
    return M @ M.T + n * np.eye(n)


# --- limits.speed_scale / scale_to_limits -------------------------------------------------


def test_speed_scale_is_the_largest_ratio_of_speed_to_limit() -> None:
    # ratios 0.5, 2, 0.25: the sign of q̇ does not matter, the largest ratio wins
    assert speed_scale([1.0, -4.0, 1.0], [2.0, 2.0, 4.0]) == 2.0
    assert speed_scale([0.0, 0.0], [1.0, 3.0]) == 0.0
    assert isinstance(speed_scale(np.array([1.0]), np.array([4.0])), float)


def test_scale_to_limits_leaves_a_command_within_the_limits_alone() -> None:
    qdot = np.array([0.5, -1.0, 0.25])
    out, ex, f = scale_to_limits(qdot, [1.0, 2.0, 1.0])
    assert f == 1.0
    assert ex is None
    np.testing.assert_array_equal(out, qdot)
    # s = 0.5 below the limit, extra kept as it is
    out, ex, f = scale_to_limits(qdot, [2.0, 2.0, 2.0], extra=[3.0, -6.0])
    assert f == 1.0
    np.testing.assert_array_equal(out, qdot)
    np.testing.assert_array_equal(ex, [3.0, -6.0])


def test_scale_to_limits_at_exactly_the_limit_is_not_scaled() -> None:
    out, ex, f = scale_to_limits([2.0, -1.0], [2.0, 2.0], [4.0])
    assert f == 1.0
    np.testing.assert_array_equal(out, [2.0, -1.0])
    np.testing.assert_array_equal(ex, [4.0])


@pytest.mark.parametrize("s", [1.25, 1.5, 4.0])
def test_scale_to_limits_divides_everything_by_s_over_the_limit(s: float) -> None:
    qd_max = np.array([1.0, 2.0, 4.0])
    qdot = np.array([0.5, -2.0 * s, 1.0])  # joint 1 at s times its limit
    out, ex, f = scale_to_limits(qdot, qd_max, np.array([8.0, -2.0]))
    assert f == 1.0 / s
    np.testing.assert_allclose(out, qdot / s, rtol=1e-15)
    np.testing.assert_allclose(ex, np.array([8.0, -2.0]) / s, rtol=1e-15)
    assert speed_scale(out, qd_max) == pytest.approx(1.0, rel=1e-15)
    # direction kept: out is a positive multiple of qdot
    np.testing.assert_allclose(out * s, qdot, rtol=1e-15)


def test_scale_to_limits_without_extra_returns_none_for_it() -> None:
    out, ex, f = scale_to_limits([3.0], [1.0])
    assert ex is None
    assert f == pytest.approx(1.0 / 3.0, rel=1e-15)
    np.testing.assert_allclose(out, [1.0], rtol=1e-15)


def test_scale_to_limits_computes_in_double_precision() -> None:
    out, ex, _ = scale_to_limits(
        np.array([3.0, 1.0], dtype=np.float32), [1.0, 1.0], np.array([1.0], dtype=np.float32)
    )
    assert out.dtype == np.float64
    assert ex.dtype == np.float64


# --- limits.priority_scale -----------------------------------------------------------------


def test_priority_scale_keeps_a_and_slows_only_b() -> None:
    a = np.array([0.5, 0.0, -0.2])
    b = np.array([1.0, 0.0, -2.0])
    L = np.array([1.0, 1.0, 1.0])
    out, s = priority_scale(a, b, L)
    # room per joint: (1 - 0.5) / 1 = 0.5 and (-1 + 0.2) / -2 = 0.4
    assert s == pytest.approx(0.4, rel=1e-15)
    np.testing.assert_allclose(out, [0.9, 0.0, -1.0], rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(out - s * b, a, atol=1e-15)
    assert np.all(np.abs(out) <= L + 1e-15)


def test_priority_scale_within_limits_takes_all_of_b() -> None:
    a = np.array([0.25, -0.5])
    b = np.array([0.25, 0.25])
    out, s = priority_scale(a, b, [1.0, 1.0])
    assert s == 1.0  # room 3 and 6, clipped to 1
    np.testing.assert_array_equal(out, a + b)


def test_priority_scale_takes_the_room_of_each_sign() -> None:
    # b < 0 heads for -L: room = (-L - a) / b
    out, s = priority_scale([0.5], [-3.0], [2.0])
    assert s == pytest.approx(2.5 / 3.0, rel=1e-15)
    np.testing.assert_allclose(out, [-2.0], rtol=1e-15)
    # b > 0 heads for +L with a limit other than 1
    out, s = priority_scale([0.5], [3.0], [2.0])
    assert s == 0.5
    np.testing.assert_array_equal(out, [2.0])


def test_priority_scale_with_a_exactly_at_the_limit() -> None:
    # |a| == L is allowed: b pushing outward gets no room, a is kept whole
    out, s = priority_scale([1.0], [1.0], [1.0])
    assert s == 0.0
    np.testing.assert_array_equal(out, [1.0])
    # ... b pulling inward is taken whole
    out, s = priority_scale([1.0, 0.0], [-0.5, 2.0], [1.0, 1.0])
    # joint 0: room (-1 - 1) / -0.5 = 4; joint 1: room 1 / 2 = 0.5
    assert s == 0.5
    np.testing.assert_array_equal(out, [0.75, 1.0])


def test_priority_scale_with_b_zero() -> None:
    a = np.array([0.3, -0.7])
    out, s = priority_scale(a, [0.0, 0.0], [1.0, 1.0])
    assert s == 1.0
    np.testing.assert_array_equal(out, a)
    # a joint with b = 0 sets no room, whatever a is there
    out, s = priority_scale([0.0, 0.9999], [1.0, 0.0], [1.0, 1.0])
    assert s == 1.0
    np.testing.assert_array_equal(out, [1.0, 0.9999])


@pytest.mark.parametrize("dtype", [np.float32, np.longdouble])
@pytest.mark.parametrize("which", [0, 1, 2])
def test_priority_scale_computes_in_double_precision(dtype, which: int) -> None:
    args64 = [np.array([0.5, 0.0, -0.2]), np.array([0.1, 0.0, -2.0]), np.array([1.0, 1.0, 1.0])]
    args = list(args64)
    args[which] = args64[which].astype(dtype)  # one argument in another precision
    args64[which] = args[which].astype(np.float64)
    out, s = priority_scale(*args)
    out64, s64 = priority_scale(*args64)
    assert out.dtype == np.float64
    assert s == s64
    np.testing.assert_array_equal(out, out64)
    np.testing.assert_array_equal(out, args64[0] + s64 * args64[1])


def test_priority_scale_of_a_long_double_limit_is_the_double_precision_answer() -> None:
    # (1 - 0.024) / 2.876 rounds differently when computed in long double then rounded
    out, s = priority_scale([0.024], [2.876], np.ones(1, dtype=np.longdouble))
    assert s == (1.0 - 0.024) / 2.876
    assert out.dtype == np.float64


def test_priority_scale_of_zero_vectors() -> None:
    out, s = priority_scale(np.zeros(3), np.zeros(3), np.ones(3))
    assert s == 1.0
    np.testing.assert_array_equal(out, np.zeros(3))


def test_priority_scale_ignores_unlimited_joints() -> None:
    # the virtual joints: limit inf, any speed allowed
    out, s = priority_scale([0.5, 100.0], [1.0, -50.0], [1.0, np.inf])
    assert s == 0.5
    np.testing.assert_array_equal(out, [1.0, 75.0])


def test_priority_scale_when_a_alone_is_over_scales_the_sum() -> None:
    # a > L: a + b = 3 scaled to L = 1, direction kept
    out, s = priority_scale([2.0], [1.0], [1.0])
    assert s == pytest.approx(1.0 / 3.0, rel=1e-15)
    np.testing.assert_allclose(out, [1.0], rtol=1e-15)
    # only one joint over its limit is enough; the tightest joint sets the factor
    out, s = priority_scale([0.5, -3.0], [0.5, 1.0], [2.0, 1.0])
    assert s == 0.5
    np.testing.assert_array_equal(out, [0.5, -1.0])


def test_priority_scale_when_a_alone_is_over_but_the_sum_is_not() -> None:
    # |a + b| = 0.5 within L = 1: factor min(1, 2) = 1, nothing scaled up
    out, s = priority_scale([2.0, 0.0], [-1.5, 0.0], [1.0, 1.0])
    assert s == 1.0
    np.testing.assert_array_equal(out, [0.5, 0.0])


def test_priority_scale_when_a_alone_is_over_with_a_small_sum() -> None:
    # |a + b| = 0.5 < 1 and L = 0.1: factor 0.2 exactly as L / |a + b|
    out, s = priority_scale([2.0], [-1.5], [0.1])
    assert s == pytest.approx(0.2, rel=1e-15)
    np.testing.assert_allclose(out, [0.1], rtol=1e-15)
    # a + b = 0 on one joint: that joint sets no factor
    out, s = priority_scale([2.0, 0.5], [-2.0, 0.5], [1.0, 0.5])
    assert s == 0.5
    np.testing.assert_array_equal(out, [0.0, 0.5])


# --- limits.joints_to_lock / clamp_step ----------------------------------------------------

# q_min = -1, q_max = 1, margin = 0.25, dt = 0.25: the band is |q| > 0.75; all exact in binary
_LO, _HI, _M, _DT = -np.ones(1), np.ones(1), 0.25, 0.25


@pytest.mark.parametrize(
    ("q", "qdot", "locked"),
    [
        (0.5, 1.0, False),  # lands exactly on the band's edge 0.75: not in it
        (0.6, 1.0, True),  # lands at 0.85, heading out
        (0.0, 1.0, False),  # lands at 0.25
        (0.9, 0.0, False),  # in the band, not moving
        (0.9, -1.0, False),  # in the band, heading in
        (0.9, 0.5, True),  # slow, still outward
        (-0.5, -1.0, False),  # lower edge exactly
        (-0.6, -1.0, True),
        (0.0, -1.0, False),
        (-0.9, 0.0, False),
        (-0.9, 1.0, False),
        (-0.9, 0.5, False),  # in the lower band, heading in slowly
        (-0.9, -0.5, True),
        (0.5, 3.0, True),  # lands at 1.25, past the limit
    ],
)
def test_joints_to_lock_one_joint(q: float, qdot: float, locked: bool) -> None:
    got = joints_to_lock([q], [qdot], _DT, _LO, _HI, _M)
    assert got.dtype == np.bool_
    assert got.tolist() == [locked]


def test_joints_to_lock_per_joint_with_their_own_limits() -> None:
    q = np.array([0.6, -0.6, 0.0, 1.6, -1.6])
    qdot = np.array([1.0, -1.0, 1.0, 1.0, -1.0])
    q_min = np.array([-1.0, -1.0, -1.0, -2.0, -2.0])
    q_max = np.array([1.0, 1.0, 1.0, 2.0, 2.0])
    got = joints_to_lock(q, qdot, 0.25, q_min, q_max, 0.25)
    np.testing.assert_array_equal(got, [True, True, False, True, True])
    # a wider margin takes in the middle joint too; a longer step carries it there
    assert joints_to_lock(q, qdot, 0.25, q_min, q_max, 0.8).tolist() == [True] * 5
    assert joints_to_lock([0.0], [1.0], 1.0, [-1.0], [1.0], 0.25).tolist() == [True]


def test_clamp_step_at_and_beyond_the_limits() -> None:
    q_min = np.array([-1.0, -1.0, -1.0, -1.0, -2.0])
    q_max = np.array([1.0, 1.0, 1.0, 1.0, 0.5])
    q = np.array([-1.5, -1.0, 0.25, 1.0, 3.0])
    np.testing.assert_array_equal(clamp_step(q, q_min, q_max), [-1.0, -1.0, 0.25, 1.0, 0.5])
    np.testing.assert_array_equal(clamp_step([5.0, -5.0], [-3.0, -4.0], [2.0, 1.0]), [2.0, -4.0])


def test_clamp_step_returns_double_precision() -> None:
    out = clamp_step(np.array([0.1, 2.0], dtype=np.float32), -1.0, 1.0)
    assert out.dtype == np.float64
    np.testing.assert_array_equal(out, [np.float32(0.1), 1.0])


# --- dls.spd_solve -------------------------------------------------------------------------


@pytest.mark.parametrize("n", [6, 7])
def test_spd_solve_matches_the_lu_solve(n: int) -> None:
    rng = np.random.default_rng(n)
    A = _spd(rng, n)
    B = rng.standard_normal((n, 3))
    b = rng.standard_normal(n)
    np.testing.assert_allclose(spd_solve(A, B), np.linalg.solve(A, B), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(spd_solve(A, b), np.linalg.solve(A, b), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(A @ spd_solve(A, B), B, atol=1e-10)


@pytest.mark.parametrize(
    "A",
    [
        np.array([[-2.0, 1.0], [1.0, 3.0]]),  # first pivot negative (dposv's info = 1)
        np.array([[1.0, 2.0], [2.0, 1.0]]),  # second pivot negative (info = 2)
    ],
)
def test_spd_solve_falls_back_on_an_indefinite_matrix(A: np.ndarray) -> None:
    B = np.array([[1.0, 0.5], [2.0, -1.0]])
    np.testing.assert_allclose(spd_solve(A, B), np.linalg.solve(A, B), rtol=1e-12)
    np.testing.assert_allclose(A @ spd_solve(A, B[:, 0]), B[:, 0], atol=1e-12)


def test_spd_solve_of_a_singular_matrix_raises() -> None:
    with pytest.raises(np.linalg.LinAlgError):
        spd_solve(np.zeros((3, 3)), np.ones(3))


# --- dls.dls_inverse / dls_qdot ------------------------------------------------------------


@pytest.mark.parametrize("lam", [0.3, 0.5, 2.0])
def test_dls_inverse_is_its_formula(lam: float) -> None:
    rng = np.random.default_rng(11)
    J = rng.standard_normal((6, 7))
    expected = J.T @ np.linalg.inv(J @ J.T + lam**2 * np.eye(6))
    got = dls_inverse(J, lam)
    assert got.shape == (7, 6)
    np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-12)


def test_dls_inverse_at_zero_damping_is_the_pseudo_inverse() -> None:
    rng = np.random.default_rng(3)
    for shape in [(6, 7), (2, 3), (3, 3)]:
        J = rng.standard_normal(shape)
        np.testing.assert_allclose(dls_inverse(J, 0.0), np.linalg.pinv(J), atol=1e-10)
        np.testing.assert_allclose(J @ dls_inverse(J, 0), np.eye(shape[0]), atol=1e-10)


def test_dls_inverse_maps_each_singular_value_to_its_damped_inverse() -> None:
    # J = diag(2, 0.5) padded with a zero column: σ -> σ / (σ² + λ²)
    J = np.array([[2.0, 0.0, 0.0], [0.0, 0.5, 0.0]])
    lam = 0.5
    expected = np.zeros((3, 2))
    expected[0, 0] = 2.0 / (4.0 + 0.25)
    expected[1, 1] = 0.5 / (0.25 + 0.25)
    np.testing.assert_allclose(dls_inverse(J, lam), expected, rtol=1e-14)
    # a zero row (a lost direction) maps to zero instead of blowing up
    Js = np.array([[1.0, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(dls_inverse(Js, 0.5), [[1.0 / 1.25, 0.0], [0.0, 0.0]], rtol=1e-14)


def test_dls_inverse_takes_integer_jacobians() -> None:
    np.testing.assert_allclose(
        dls_inverse([[1, 0, 0], [0, 2, 0]], 0.5), [[0.8, 0.0], [0.0, 2.0 / 4.25], [0.0, 0.0]]
    )


@pytest.mark.parametrize("lam", [-1e-9, -1.0, float("nan")])
def test_dls_inverse_refuses_a_bad_damping(lam: float) -> None:
    with pytest.raises(InputError, match="damping must be >= 0"):
        dls_inverse(np.eye(2), lam)


@pytest.mark.parametrize("J", [np.ones(3), np.ones((2, 2, 2)), np.float64(1.0)])
def test_dls_inverse_refuses_a_jacobian_not_2d(J: np.ndarray) -> None:
    with pytest.raises(InputError, match="J must be 2-D"):
        dls_inverse(J, 0.1)


def test_dls_qdot_reproduces_the_twist_when_undamped() -> None:
    rng = np.random.default_rng(5)
    J = rng.standard_normal((6, 7)) + np.hstack([3.0 * np.eye(6), np.zeros((6, 1))])
    twist = rng.standard_normal(6)
    for lam in [1e-4, 1e-6, 0.0]:
        np.testing.assert_allclose(J @ dls_qdot(J, twist, lam), twist, atol=10 * lam + 1e-12)
    # and it is the minimum-norm solution: no part along J's null space
    qdot = dls_qdot(J, twist, 0.0)
    np.testing.assert_allclose(qdot, np.linalg.pinv(J) @ twist, atol=1e-12)


@pytest.mark.parametrize("lam", [0.0, 0.1, 0.7])
def test_dls_qdot_is_the_inverse_times_the_twist(lam: float) -> None:
    rng = np.random.default_rng(8)
    J = rng.standard_normal((6, 7))
    twist = list(rng.standard_normal(6))
    np.testing.assert_allclose(dls_qdot(J, twist, lam), dls_inverse(J, lam) @ np.array(twist))


@pytest.mark.parametrize("dtype", [np.float32, np.longdouble, np.int64])
def test_dls_qdot_returns_double_precision(dtype) -> None:
    J = np.array([[2.0, 0.0, 0.0], [0.0, 4.0, 0.0]])
    qdot = dls_qdot(J, np.array([1, -2], dtype=dtype), 0.0)
    assert qdot.dtype == np.float64
    np.testing.assert_array_equal(qdot, [0.5, -0.5, 0.0])


def test_dls_qdot_damped_is_shorter_than_undamped() -> None:
    J = np.array([[1.0, 0.0], [0.0, 1e-3]])
    twist = np.array([0.0, 1.0])
    assert np.linalg.norm(dls_qdot(J, twist, 0.0)) == pytest.approx(1e3)
    # σ / (σ² + λ²) with σ = 1e-3, λ = 0.1
    assert np.linalg.norm(dls_qdot(J, twist, 0.1)) == pytest.approx(1e-3 / (1e-6 + 1e-2))


# --- dls.manipulability / adaptive_damping -------------------------------------------------


def test_manipulability_known_answers() -> None:
    assert manipulability([[2.0, 0.0, 0.0], [0.0, 3.0, 0.0]]) == pytest.approx(6.0, rel=1e-15)
    assert manipulability(np.eye(6)) == 1.0
    assert manipulability([[0.0, -0.5]]) == 0.5
    rng = np.random.default_rng(2)
    J = rng.standard_normal((6, 7))
    assert manipulability(J) == pytest.approx(np.sqrt(np.linalg.det(J @ J.T)), rel=1e-10)


@pytest.mark.parametrize(
    "J",
    [
        [[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]],  # zero first row: the first pivot fails
        [[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]],  # parallel rows: the second pivot fails
        np.zeros((6, 7)),
    ],
)
def test_manipulability_of_a_rank_deficient_jacobian_is_zero(J) -> None:
    w = manipulability(J)
    assert w == 0.0
    assert isinstance(w, float)


def test_manipulability_of_rows_parallel_up_to_rounding_is_not_negative() -> None:
    # J Jᵀ singular up to rounding: its second pivot may come out as -4e-16, never a w < 0
    r = np.array([0.13, -0.13, 0.64])
    w = manipulability(np.stack([r, -2.9 * r]))
    assert 0.0 <= w <= 1e-12


def test_manipulability_computes_in_double_precision() -> None:
    # J Jᵀ = [[1 + e², 1 - e²], [1 - e², 1 + e²]]: e² = 1e-8 is lost in single precision
    J = np.array([[1.0, 1e-4], [1.0, -1e-4]], dtype=np.float32)
    e = float(J[0, 1])
    assert manipulability(J) == pytest.approx(2.0 * e, rel=1e-6)  # |det J| for a square J


def test_adaptive_damping_at_and_above_w0_is_lam_min() -> None:
    assert adaptive_damping(0.01, 0.01, 0.05, 0.002) == 0.002
    assert adaptive_damping(0.5, 0.01, 0.05, 0.002) == 0.002
    assert adaptive_damping(0.01, 0.01, 0.05) == 0.0
    assert adaptive_damping(1.0, 0.01, 0.05) == 0.0
    # a zero threshold: w = w0 = 0 is at the threshold, no damping (and no 0 / 0)
    assert adaptive_damping(0.0, 0.0, 0.05, 0.002) == 0.002


def test_adaptive_damping_at_a_singularity_is_lam_max() -> None:
    assert adaptive_damping(0.0, 0.01, 0.05) == 0.05
    assert adaptive_damping(0.0, 1.0, 0.5) == 0.5
    # with λ_min: λ² = λ_min² + λ_max²
    assert adaptive_damping(0.0, 0.01, 0.3, 0.4) == pytest.approx(0.5, rel=1e-15)


@pytest.mark.parametrize("frac", [0.0, 0.125, 0.25, 0.5, 0.75, 0.999])
def test_adaptive_damping_below_w0_is_its_formula(frac: float) -> None:
    w0, lam_max, lam_min = 0.02, 0.3, 0.04
    w = frac * w0
    expected = np.sqrt(lam_min**2 + lam_max**2 * (1.0 - w / w0) ** 2)
    got = adaptive_damping(w, w0, lam_max, lam_min)
    assert isinstance(got, float)
    assert got == pytest.approx(expected, rel=1e-14)
    # without λ_min: λ = λ_max (1 − w/w₀)
    assert adaptive_damping(w, w0, lam_max) == pytest.approx(lam_max * (1.0 - frac), rel=1e-14)


def test_adaptive_damping_known_values() -> None:
    # λ_max (1 − w/w₀) = 0.5 · 0.8 = 0.4 and λ_min = 0.3: λ = 0.5
    assert adaptive_damping(0.2, 1.0, 0.5, 0.3) == pytest.approx(0.5, rel=1e-15)
    assert adaptive_damping(0.5, 2.0, 0.4) == pytest.approx(0.3, rel=1e-15)


# --- dls.orientation_error / teleop_twist --------------------------------------------------


@pytest.mark.parametrize("angle", [1e-6, 1e-3, 0.4, 1.5, 2.5, 3.0])
@pytest.mark.parametrize("axis", [(0.3, -0.5, 0.8), (1.0, 0.0, 0.0), (0.0, -1.0, 1.0)])
def test_orientation_error_is_the_world_frame_rotation_vector(axis, angle: float) -> None:
    k = np.asarray(axis) / np.linalg.norm(axis)
    R = _rot([0.2, 0.9, -0.4], 1.1)
    R_des = _rot(k, angle) @ R  # R rotated by `angle` about `k` in the world frame
    np.testing.assert_allclose(orientation_error(R_des, R), angle * k, atol=1e-12)
    # the other way round: the opposite rotation
    np.testing.assert_allclose(orientation_error(R, R_des), -angle * k, atol=1e-12)


def test_orientation_error_of_a_body_frame_rotation_is_turned_into_the_world_frame() -> None:
    R = _rot([0.0, 0.0, 1.0], np.pi / 2)
    k = np.array([1.0, 0.0, 0.0])
    R_des = R @ _rot(k, 0.3)  # about the tool's own x axis = world y
    np.testing.assert_allclose(orientation_error(R_des, R), 0.3 * (R @ k), atol=1e-12)
    np.testing.assert_allclose(orientation_error(R_des, R), [0.0, 0.3, 0.0], atol=1e-12)


@pytest.mark.parametrize("dtype", [np.float32, np.longdouble, np.int64])
@pytest.mark.parametrize("which", [0, 1])
def test_orientation_error_takes_matrices_of_any_real_dtype(dtype, which: int) -> None:
    Rs = [np.diag([1.0, -1.0, -1.0]), np.eye(3)]  # a half turn about x, exact in any dtype
    Rs[which] = Rs[which].astype(dtype)
    err = orientation_error(*Rs)
    assert err.dtype == np.float64
    np.testing.assert_allclose(np.abs(err), [np.pi, 0.0, 0.0], atol=1e-12)


def test_orientation_error_of_identical_rotations_is_zero() -> None:
    R = _rot([0.3, -0.5, 0.8], 2.0)
    np.testing.assert_allclose(orientation_error(R, R), np.zeros(3), atol=1e-14)
    np.testing.assert_array_equal(orientation_error(np.eye(3), np.eye(3)), np.zeros(3))
    assert orientation_error(R.tolist(), R.tolist()).shape == (3,)


def test_teleop_twist_stacks_linear_and_orientation_hold() -> None:
    R = _rot([0.2, 0.9, -0.4], 1.1)
    k = np.array([0.0, 0.6, 0.8])
    R_des = _rot(k, 0.5) @ R
    tw = teleop_twist([0.1, -0.2, 0.3], R_des, R, 2.0)
    assert tw.shape == (6,)
    np.testing.assert_array_equal(tw[:3], [0.1, -0.2, 0.3])
    np.testing.assert_allclose(tw[3:], 2.0 * 0.5 * k, atol=1e-12)
    np.testing.assert_allclose(tw[3:], 2.0 * orientation_error(R_des, R), rtol=1e-15)
    # the gain scales the angular part only; with it at 0 or the tool on target, ω = 0
    np.testing.assert_array_equal(teleop_twist([1.0, 2.0, 3.0], R_des, R, 0.0)[3:], np.zeros(3))
    tw = teleop_twist(np.zeros(3), R, R, 4.0)
    np.testing.assert_allclose(tw, np.zeros(6), atol=1e-13)
    np.testing.assert_allclose(teleop_twist([0, 0, 0], R_des, R, 0.5)[3:], 0.25 * k, atol=1e-12)
