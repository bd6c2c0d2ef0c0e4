"""Fast unit tests of the whole-arm protection's geometry (:mod:`vlink.controller.clearance`,
:mod:`vlink.controller.capsules`): closest points, clearances and their rates against hand
answers and finite differences, STL reading, the capsule fit and the arm's capsules on a
two-link URDF written here. Nothing here steps a simulation; the file runs in seconds."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from vlink.controller import capsules as capsules_mod
from vlink.controller.capsules import (
    HULL_MARGIN_M,
    LinkCapsule,
    _capsule_for_axis,
    arm_capsules,
    capsule_excess,
    fit_capsule,
    read_stl,
)
from vlink.controller.clearance import Balls, clearances, rows, segment_points
from vlink.controller.kinematics import ArmModel

#: an orthonormal frame with exact thirds: the axis and two normals to it
U = np.array([1.0, 2.0, 2.0]) / 3
E1 = np.array([2.0, 1.0, -2.0]) / 3
E2 = np.array([-2.0, 2.0, -1.0]) / 3
#: the Rodrigues rotation by 90 deg about z: (x, y, z) -> (-y, x, z)
RZ90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])

fails_on_unknown_options = pytest.mark.filterwarnings("error::scipy.optimize.OptimizeWarning")


def balls_of(centers, radii, velocities=None) -> Balls:
    c = np.atleast_2d(np.asarray(centers, dtype=np.float64))
    v = np.zeros_like(c) if velocities is None else np.atleast_2d(velocities).astype(np.float64)
    return Balls(c, np.asarray(radii, dtype=np.float64), v, np.zeros(len(c)))


# -- Balls --------------------------------------------------------------------------------
def test_empty_balls_have_the_shapes_callers_index_and_no_length() -> None:
    e = Balls.empty()
    assert len(e) == 0
    assert e.centers.shape == (0, 3) and e.velocities.shape == (0, 3)
    assert e.radii.shape == (0,) and e.inflation.shape == (0,)
    for arr in (e.centers, e.radii, e.velocities, e.inflation):
        assert arr.dtype == np.float64


def test_the_length_of_balls_is_their_count() -> None:
    assert len(balls_of([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [0.1, 0.2, 0.3])) == 3


# -- segment_points -----------------------------------------------------------------------
def test_segment_points_interior_beyond_each_end_and_a_zero_length_segment() -> None:
    A = np.array([[1.0, 2.0, 3.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    B = np.array([[5.0, 2.0, 3.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]])  # |AB|^2: 16, 0, 4
    C = np.array([[2.0, 7.0, 3.0], [-1.0, 0.0, 0.0], [9.0, 1.0, 1.0]])
    P = segment_points(A, B, C)
    assert P.shape == (3, 3, 3) and P.dtype == np.float64
    expected = np.array(
        [
            [[2.0, 2.0, 3.0], [1.0, 2.0, 3.0], [5.0, 2.0, 3.0]],  # interior, before A, past B
            [[0.0, 1.0, 0.0]] * 3,  # a point segment: its one point
            [[0.0, 0.0, 2.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]],  # past B, at A, the middle
        ]
    )
    np.testing.assert_array_equal(P, expected)


def test_segment_points_of_no_points_is_empty() -> None:
    P = segment_points(np.zeros((2, 3)), np.ones((2, 3)), np.zeros((0, 3)))
    assert P.shape == (2, 0, 3)


# -- clearances ---------------------------------------------------------------------------
#: joint placements: the world, a shifted joint and a turned, shifted one
OMI = [
    pin.SE3.Identity(),
    pin.SE3(np.eye(3), np.array([0.5, -1.0, 2.0])),
    pin.SE3(RZ90, np.array([-2.0, 1.0, 0.5])),
]


def capsule_at(name: str, joint: int, a_world, b_world, radius: float) -> LinkCapsule:
    """The capsule on ``joint`` whose ends lie at ``a_world``, ``b_world`` under :data:`OMI`."""
    M = OMI[joint]
    to_local = M.inverse()
    a = to_local.act(np.asarray(a_world, dtype=np.float64))
    b = to_local.act(np.asarray(b_world, dtype=np.float64))
    return LinkCapsule(name, joint, a, b, radius)


#: capsule 0 on joint 2: x = 1, y = 0, z in [0, 4]; capsule 1 on joint 1: y = 2, z = 0, x in [0, 3]
CAPS = (
    capsule_at("upright", 2, [1.0, 0.0, 0.0], [1.0, 0.0, 4.0], 0.5),
    capsule_at("flat", 1, [0.0, 2.0, 0.0], [3.0, 2.0, 0.0], 0.25),
)
#: beside capsule 0's middle (5 off), past its top (3 off), below it (2 off), 0.6 beside it
CENTERS = np.array([[4.0, 4.0, 2.0], [1.0, 0.0, 7.0], [1.0, 0.0, -2.0], [1.6, 0.0, 1.0]])
RADII = np.array([0.125, 0.25, 0.375, 0.0625])


def test_clearances_are_distances_to_the_closest_points_less_both_radii() -> None:
    cl = clearances(CAPS, OMI, balls_of(CENTERS, RADII))
    P = np.array(
        [
            [[1.0, 0.0, 2.0], [1.0, 0.0, 4.0], [1.0, 0.0, 0.0], [1.0, 0.0, 1.0]],
            [[3.0, 2.0, 0.0], [1.0, 2.0, 0.0], [1.0, 2.0, 0.0], [1.6, 2.0, 0.0]],
        ]
    )
    gap = np.array(
        [[5.0, 3.0, 2.0, 0.6], [3.0, np.sqrt(53.0), np.sqrt(8.0), np.sqrt(5.0)]]
    )  # |P - c| by hand
    np.testing.assert_allclose(cl.points, P, rtol=0, atol=1e-12)
    expected = gap - np.array([0.5, 0.25])[:, None] - RADII[None, :]
    np.testing.assert_allclose(cl.distance, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(cl.normals, (P - CENTERS) / gap[..., None], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(cl.normals, axis=2), 1.0, rtol=0, atol=1e-12)
    for arr in (cl.distance, cl.points, cl.normals):
        assert arr.dtype == np.float64
    # the pair WholeArmFilter reports: ball 3, 0.6 m from the upright capsule's axis
    k, b = np.unravel_index(int(np.argmin(cl.distance)), cl.distance.shape)
    assert (int(k), int(b)) == (0, 3)
    assert cl.distance[0, 3] == pytest.approx(0.6 - 0.5 - 0.0625, abs=1e-12)


def test_a_centre_on_the_axis_has_no_normal_and_clears_by_minus_both_radii() -> None:
    cl = clearances(CAPS, OMI, balls_of([[1.0, 0.0, 3.0]], [0.125]))
    np.testing.assert_array_equal(cl.normals[0, 0], np.zeros(3))
    assert cl.distance[0, 0] == pytest.approx(-0.625, abs=1e-12)


@pytest.mark.parametrize("off", [1e-13, 5e-13])
def test_a_centre_within_1e_12_of_the_axis_has_no_normal_and_a_unit_row(off: float) -> None:
    """Within 1e-12 m of the segment (not exactly on it) the normal is zero, not the tiny
    offset: :func:`rows` then turns it away from the joint's origin, a unit row, where the
    offset itself would give a row of norm ~1e-12 (a damper that does nothing)."""
    balls = balls_of([[1.0 + off, 0.0, 3.0]], [0.125])
    cl = clearances(CAPS, OMI, balls)
    np.testing.assert_array_equal(cl.normals[0, 0], np.zeros(3))
    a, _ = rows(CAPS, OMI, _unit_jacobians(linear=True), cl, np.array([[0, 0]]), balls)
    assert np.linalg.norm(a[0]) == pytest.approx(1.0, abs=1e-12)
    # just beyond the guard the normal is the offset's own direction, unit length
    cl = clearances(CAPS, OMI, balls_of([[1.0 + 4e-12, 0.0, 3.0]], [0.125]))
    np.testing.assert_allclose(cl.normals[0, 0], [-1.0, 0.0, 0.0], atol=1e-3)


def test_clearances_to_no_balls_are_empty() -> None:
    cl = clearances(CAPS, OMI, Balls.empty())
    assert cl.distance.shape == (2, 0) and cl.points.shape == (2, 0, 3)
    assert cl.normals.shape == (2, 0, 3)


# -- rows: hand cases ---------------------------------------------------------------------
def _unit_jacobians(linear: bool) -> list:
    """Joint Jacobians (6, 3) with the identity in the linear (or the angular) rows."""
    J = np.zeros((6, 3))
    J[:3] = np.eye(3) if linear else 0.0
    J[3:] = 0.0 if linear else np.eye(3)
    return [J.copy() for _ in OMI]


#: (capsule, ball) pairs whose indices differ, and the balls' distinct velocities
PAIRS = np.array([[0, 3], [1, 0], [0, 1], [1, 2]])
VEL = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 3.0], [-4.0, 0.0, 0.0]])


def test_rows_with_unit_linear_jacobians_are_the_normals_and_nv_their_ball_velocities() -> None:
    balls = balls_of(CENTERS, RADII, VEL)
    cl = clearances(CAPS, OMI, balls)
    a, nv = rows(CAPS, OMI, _unit_jacobians(linear=True), cl, PAIRS, balls)
    n = cl.normals[PAIRS[:, 0], PAIRS[:, 1]]
    np.testing.assert_allclose(a, n, rtol=0, atol=1e-15)
    np.testing.assert_allclose(nv, np.einsum("pi,pi->p", n, VEL[PAIRS[:, 1]]), atol=1e-15)
    # by hand: pair (0, 3) pushes along -x and ball 3 moves at -4 x; (1, 0) along (-1, -2, -2)/3
    np.testing.assert_allclose(a[0], [-1.0, 0.0, 0.0], atol=1e-15)
    assert nv[0] == pytest.approx(4.0, abs=1e-15)
    np.testing.assert_allclose(a[1], [-1.0 / 3, -2.0 / 3, -2.0 / 3], atol=1e-15)
    assert nv[1] == pytest.approx(-1.0 / 3, abs=1e-15)


def test_rows_with_unit_angular_jacobians_are_the_moments_about_the_joint_origin() -> None:
    """With J_ang = I, a q̇ is n · (ω × (P − o_j)) for ω = q̇: the point's speed along n."""
    balls = balls_of(CENTERS, RADII, VEL)
    cl = clearances(CAPS, OMI, balls)
    a, _ = rows(CAPS, OMI, _unit_jacobians(linear=False), cl, PAIRS, balls)
    for i, (k, b) in enumerate(PAIRS):
        r = cl.points[k, b] - OMI[CAPS[k].joint].translation
        for axis in range(3):
            w = np.eye(3)[axis]
            assert a[i, axis] == pytest.approx(cl.normals[k, b] @ np.cross(w, r), abs=1e-14)
    # by hand: pair (0, 3) at P = (1, 0, 1), o = (-2, 1, 0.5), n = -x: a = (0, -0.5, -1)
    np.testing.assert_allclose(a[0], [0.0, -0.5, -1.0], atol=1e-14)


def test_rows_push_centres_on_a_segment_away_from_the_joints_origin() -> None:
    """Two centres on capsule 0's axis (0.5 and 0.3 m from joint 2's origin, which lies on
    the axis's line here) get unit normals away from it; the third pair keeps its own."""
    omi = [OMI[0], OMI[1], pin.SE3(RZ90, np.array([1.0, 0.0, 1.5]))]
    caps = (LinkCapsule("upright", 2, np.array([0.0, 0.0, -1.5]), np.array([0.0, 0.0, 2.5]), 0.5),)
    centers = np.array([[1.0, 0.0, 2.0], [4.0, 4.0, 2.0], [1.0, 0.0, 1.2]])
    balls = balls_of(centers, [0.1, 0.1, 0.1], VEL[:3])
    cl = clearances(caps, omi, balls)
    pairs = np.array([[0, 0], [0, 1], [0, 2]])
    a, nv = rows(caps, omi, [np.vstack([np.eye(3), np.zeros((3, 3))])] * 3, cl, pairs, balls)
    np.testing.assert_allclose(
        a, [[0.0, 0.0, 1.0], [-0.6, -0.8, 0.0], [0.0, 0.0, -1.0]], atol=1e-15
    )
    np.testing.assert_allclose(nv, [0.0, -1.6, -3.0], atol=1e-15)


def test_rows_of_no_pairs_are_empty() -> None:
    balls = balls_of(CENTERS, RADII)
    cl = clearances(CAPS, OMI, balls)
    a, nv = rows(CAPS, OMI, _unit_jacobians(True), cl, np.zeros((0, 2), np.int64), balls)
    assert a.shape == (0, 3) and nv.shape == (0,)


# -- rows: finite differences on the arm --------------------------------------------------
ARM = ArmModel()


def test_rows_are_the_clearances_derivatives_on_the_arm() -> None:
    """ḋ = a q̇ − n·v_b against central differences in q (and the balls' motion), for every
    pair of hand-placed capsules on joints 1..7 and three balls."""
    rng = np.random.default_rng(11)
    lift = np.array([0.0, 0.0, 0.15])
    caps = tuple(
        LinkCapsule(f"l{j}", j, rng.normal(0, 0.05, 3), rng.normal(0, 0.05, 3) + lift, 0.04)
        for j in range(1, 8)
    )
    pairs = np.argwhere(np.ones((len(caps), 3), dtype=bool))
    for _ in range(4):
        q = rng.uniform(0.7 * ARM.q_min, 0.7 * ARM.q_max)
        qd = rng.normal(0, 0.5, 7)
        _, _, _, oMi, Jj = ARM.joint_kinematics(q)
        c = np.array([oMi[j].translation for j in (2, 4, 6)]) + rng.normal(0, 0.15, (3, 3))
        v = rng.normal(0, 0.2, (3, 3))
        balls = balls_of(c, [0.05, 0.06, 0.07], v)
        cl = clearances(caps, oMi, balls)
        a, nv = rows(caps, oMi, Jj, cl, pairs, balls)
        eps = 1e-6

        def dist(s: float, q=q, qd=qd, c=c, v=v) -> np.ndarray:
            o = ARM.joint_kinematics(q + s * qd)[3]
            return clearances(caps, o, balls_of(c + s * v, [0.05, 0.06, 0.07])).distance

        fd = (dist(eps) - dist(-eps)) / (2 * eps)
        np.testing.assert_allclose(a @ qd - nv, fd[pairs[:, 0], pairs[:, 1]], rtol=1e-5, atol=1e-7)


# -- read_stl -----------------------------------------------------------------------------
ASCII_STL = """solid t\xe9st
 facet normal 0 0 1
  outer loop
   vertex 1 2 3
   vertex 4.5 -5 6e-1
   vertex 7 8 9
  endloop
 endfacet
 facet normal 1 0 0
  outer loop
   vertex -1 0 0
   vertex 0 -2.25 0
   vertex 0 0 -3
  endloop
 endfacet
endsolid t\xe9st
"""
ASCII_VERTICES = [[1, 2, 3], [4.5, -5, 0.6], [7, 8, 9], [-1, 0, 0], [0, -2.25, 0], [0, 0, -3]]


def test_read_stl_ascii_gives_every_vertex_even_with_a_non_ascii_name(tmp_path: Path) -> None:
    path = tmp_path / "a.stl"
    path.write_bytes(ASCII_STL.encode("latin-1"))
    V = read_stl(path)
    assert V.dtype == np.float64
    np.testing.assert_array_equal(V, ASCII_VERTICES)
    np.testing.assert_array_equal(read_stl(str(path)), ASCII_VERTICES)


def binary_stl(header: bytes, triangles: np.ndarray, trailing: bytes = b"") -> bytes:
    """A binary STL: 80-byte header, the count, then per triangle a normal, 3 vertices, 0."""
    out = header.ljust(80, b" ") + struct.pack("<I", len(triangles))
    for tri in triangles:
        out += struct.pack("<12fH", 0.0, 0.0, 1.0, *np.ravel(tri), 7)
    return out + trailing


TRIS = np.array(
    [
        [[0.5, -1.25, 3.0], [2.0, 0.0, -0.75], [1.0, 1.0, 1.0]],
        [[-8.0, 0.25, 0.125], [4.0, 5.0, 6.0], [0.0, -0.5, 9.5]],
    ]
)


def test_read_stl_binary_reads_the_counted_triangles_only(tmp_path: Path) -> None:
    path = tmp_path / "b.stl"
    extra = struct.pack("<12fH", *([99.0] * 12), 0)  # one more record, past the count
    path.write_bytes(binary_stl(b"binary facet header", TRIS, trailing=extra))
    V = read_stl(path)
    assert V.dtype == np.float64
    np.testing.assert_array_equal(V, TRIS.reshape(-1, 3))


def test_read_stl_binary_with_no_triangles(tmp_path: Path) -> None:
    path = tmp_path / "e.stl"
    path.write_bytes(binary_stl(b"empty", TRIS[:0]))
    assert len(path.read_bytes()) == 84
    assert read_stl(path).shape == (0, 3)


def test_a_binary_stl_whose_header_says_solid_is_told_by_facet_in_the_first_512_bytes(
    tmp_path: Path,
) -> None:
    """'facet' at bytes 508-512 ends one byte past the 512 looked at: the file is binary."""
    tris = np.arange(10 * 9, dtype=np.float64).reshape(10, 3, 3) * 0.5
    raw = bytearray(binary_stl(b"solid exported as binary", tris))
    raw[508:513] = b"facet"
    path = tmp_path / "s.stl"
    path.write_bytes(bytes(raw))
    rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    expected = np.frombuffer(bytes(raw[84:]), dtype=rec)["v"].reshape(-1, 3)
    V = read_stl(path)
    assert V.shape == (30, 3)
    np.testing.assert_array_equal(V, expected)
    assert not np.array_equal(V, tris.reshape(-1, 3))  # the planted bytes are read as floats


# -- capsule_excess -----------------------------------------------------------------------
A0, B0 = np.array([1.0, 2.0, 3.0]), np.array([1.0, 2.0, 11.0])  # along z, length 8


@pytest.mark.parametrize(
    ("point", "excess"),
    [
        ([4.0, 6.0, 7.0], 3.0),  # 5 from the axis beside the middle
        ([1.0, 2.0, 16.0], 3.0),  # 5 past b
        ([1.0, 2.0, -2.0], 3.0),  # 5 before a
        ([3.0, 2.0, 5.0], 0.0),  # on the surface: holds, exactly
        ([1.0, 2.0, 9.0], -2.0),  # on the axis
    ],
)
def test_capsule_excess_of_one_point(point, excess) -> None:
    assert capsule_excess(np.array([point]), A0, B0, 2.0) == excess


def test_capsule_excess_is_the_largest_over_the_points() -> None:
    V = np.array([[1.0, 2.0, 7.0], [2.0, 2.0, 5.0], [1.0, 5.0, 13.0], [1.0, 2.0, 3.0]])
    assert capsule_excess(V, A0, B0, 2.0) == pytest.approx(np.sqrt(13.0) - 2.0, abs=1e-15)
    assert capsule_excess(V[:2], A0, B0, 2.0) == -1.0


def test_capsule_excess_of_a_point_segment_is_a_spheres() -> None:
    V = np.array([[4.0, 6.0, 3.0], [1.0, 2.0, 4.0]])
    assert capsule_excess(V, A0, A0.copy(), 2.0) == 3.0


# -- _capsule_for_axis --------------------------------------------------------------------
O_AXIS = np.array([0.4, -0.3, 1.1])


def on_axis(t: float, rho: float, phi: float) -> np.ndarray:
    return O_AXIS + t * U + rho * (np.cos(phi) * E1 + np.sin(phi) * E2)


def test_capsule_for_axis_takes_the_farthest_radius_and_the_shortest_holding_segment() -> None:
    """Rims of radius 0.3 at t = 0.2 and 0.9; inner points (0.18 off the axis, cap 0.24) at
    t = 1.2 and -0.1 push the ends to 0.96 and 0.14."""
    V = np.array(
        [on_axis(t, 0.3, phi) for t in (0.2, 0.9) for phi in (0.0, 2.0, 4.0)]
        + [on_axis(1.2, 0.18, 1.0), on_axis(-0.1, 0.18, 3.0), on_axis(0.5, 0.0, 0.0)]
    )
    a, b, r = _capsule_for_axis(V, U, O_AXIS)
    assert r == pytest.approx(0.3, abs=1e-12)
    np.testing.assert_allclose(a, O_AXIS + 0.14 * U, atol=1e-12)
    np.testing.assert_allclose(b, O_AXIS + 0.96 * U, atol=1e-12)


def test_capsule_for_axis_of_one_point_is_a_sphere_round_its_foot() -> None:
    """r² rounding above ρ² leaves the caps overlapping (t_a > t_b): both ends go to their
    middle, the point's foot on the axis."""
    V = on_axis(0.7, 0.07, 0.0)[None]
    rel = V - O_AXIS
    rho2 = float(rel[0] @ rel[0] - (rel[0] @ U) ** 2)
    assert np.sqrt(rho2) ** 2 > rho2  # the case the branch is for
    a, b, r = _capsule_for_axis(V, U, O_AXIS)
    assert r == pytest.approx(0.07, abs=1e-12)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(a, O_AXIS + 0.7 * U, atol=1e-12)


# -- fit_capsule --------------------------------------------------------------------------
P0, P1, R_CAP = np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.1, 0.9]), 0.07
AXIS = (P1 - P0) / np.linalg.norm(P1 - P0)
N1 = np.cross(AXIS, [1.0, 0.0, 0.0]) / np.linalg.norm(np.cross(AXIS, [1.0, 0.0, 0.0]))
N2 = np.cross(AXIS, N1)


def capsule_surface(n_t: int = 7, n_phi: int = 12, n_polar: int = 4) -> np.ndarray:
    """Points on the capsule [P0, P1], radius R_CAP: rims along the cylinder and rings on
    both hemispheres up to the poles (symmetric: the mean is the middle of the axis)."""
    phi = 2 * np.pi * np.arange(n_phi) / n_phi
    ring = np.cos(phi)[:, None] * N1 + np.sin(phi)[:, None] * N2
    L = float(np.linalg.norm(P1 - P0))
    pts = [P0 + t * AXIS + R_CAP * ring for t in np.linspace(0.0, L, n_t)]
    for th in np.pi / 2 * np.arange(1, n_polar + 1) / n_polar:
        pts.append(P1 + R_CAP * np.cos(th) * ring + R_CAP * np.sin(th) * AXIS)
        pts.append(P0 + R_CAP * np.cos(th) * ring - R_CAP * np.sin(th) * AXIS)
    return np.concatenate(pts)


def ends_match(a, b, tol: float) -> bool:
    """The fit's ends are P0, P1 in either order."""
    d = max(np.abs(a - P0).max(), np.abs(b - P1).max())
    d_swapped = max(np.abs(a - P1).max(), np.abs(b - P0).max())
    return min(d, d_swapped) < tol


@fails_on_unknown_options
def test_fit_recovers_the_capsule_its_surface_points_were_drawn_from() -> None:
    V = capsule_surface()
    V = np.concatenate([V, V[:10]])  # repeated vertices, as an STL's are
    a, b, r = fit_capsule(V)
    assert ends_match(a, b, 1e-12)
    assert r - R_CAP == pytest.approx(1e-9, abs=1e-12)  # the fit's 1 nm of slack
    excess = capsule_excess(V, a, b, r)
    assert -1e-9 - 1e-12 < excess <= -1e-9 + 1e-12


@fails_on_unknown_options
def test_fit_of_single_precision_points_is_computed_in_double() -> None:
    """float32 vertices (an STL's own precision) give the fit of the same values as float64."""
    V32 = capsule_surface().astype(np.float32)
    a, b, r = fit_capsule(V32)
    a64, b64, r64 = fit_capsule(V32.astype(np.float64))
    np.testing.assert_array_equal(a, a64)
    np.testing.assert_array_equal(b, b64)
    assert r == r64


@fails_on_unknown_options
def test_fit_moves_off_a_principal_axis_that_an_inner_cluster_tilts() -> None:
    """40 points inside, 3 cm off the axis near P0, tilt the principal axis (the capsule on
    it is more than 5 mm too wide); the volume search still reaches the drawn capsule."""
    V = capsule_surface()
    cluster = P0 + 0.15 * AXIS + 0.03 * N1 + np.random.default_rng(1).normal(0, 0.002, (40, 3))
    assert capsule_excess(cluster, P0, P1, R_CAP) < -0.02
    V = np.concatenate([V, cluster])
    c = V.mean(axis=0)
    _, _, start_r = _capsule_for_axis(V, np.linalg.svd(V - c)[2][0], c)
    assert start_r > R_CAP + 0.005
    a, b, r = fit_capsule(V)
    assert ends_match(a, b, 1e-8)
    assert r - R_CAP == pytest.approx(1e-9, abs=1e-10)
    assert capsule_excess(V, a, b, r) <= 0.0


def _spy_minimize(monkeypatch) -> list:
    """Record what fit_capsule hands scipy's minimize (then minimise as it asked)."""
    calls: list = []
    real = capsules_mod.minimize

    def spy(fun, x0, **kw):
        calls.append((fun, np.array(x0, dtype=np.float64), kw))
        return real(fun, x0, **kw)

    monkeypatch.setattr(capsules_mod, "minimize", spy)
    return calls


def test_fit_minimises_the_capsule_volume_over_axis_tilts_and_shifts(monkeypatch) -> None:
    """The objective at x = (tilt along e1, e2; shift along e1, e2) is πr²L + 4/3 πr³ of the
    capsule on the axis û = (u0 + x0 e1 + x1 e2)/|…| through c + x2 e1 + x3 e2, where c is the
    mean of the distinct points and u0, e1, e2 their principal directions."""
    calls = _spy_minimize(monkeypatch)
    V = capsule_surface()
    fit_capsule(np.concatenate([V, V[:5]]))
    (fun, x0, kw) = calls[0]
    np.testing.assert_array_equal(x0, np.zeros(4))
    assert kw["method"] == "Nelder-Mead"
    assert kw["options"]["xatol"] <= 1e-6 and kw["options"]["fatol"] <= 1e-12
    L = float(np.linalg.norm(P1 - P0))
    assert fun(np.zeros(4)) == pytest.approx(
        np.pi * R_CAP**2 * L + 4.0 / 3.0 * np.pi * R_CAP**3, rel=1e-12
    )
    Vu = np.unique(V, axis=0)
    c = Vu.mean(axis=0)
    u0, e1, e2 = np.linalg.svd(Vu - c, full_matrices=False)[2]
    for x in np.random.default_rng(2).normal(0, 0.05, (6, 4)):
        u = u0 + x[0] * e1 + x[1] * e2
        a, b, r = _capsule_for_axis(Vu, u / np.linalg.norm(u), c + x[2] * e1 + x[3] * e2)
        volume = np.pi * r**2 * np.linalg.norm(b - a) + 4.0 / 3.0 * np.pi * r**3
        assert fun(x) == pytest.approx(volume, rel=1e-12)


def test_fit_widens_the_radius_by_what_the_enclosure_check_finds(monkeypatch) -> None:
    """An axis fit that comes back 1 cm short is widened to hold every point, plus 1 nm."""
    real = capsules_mod._capsule_for_axis

    def short(V, u, o):
        a, b, r = real(V, u, o)
        return a, b, r - 0.01

    monkeypatch.setattr(capsules_mod, "_capsule_for_axis", short)
    V = capsule_surface()
    a, b, r = fit_capsule(V)
    assert ends_match(a, b, 1e-12)
    assert r - R_CAP == pytest.approx(1e-9, abs=1e-12)
    assert capsule_excess(V, a, b, r) == pytest.approx(-1e-9, abs=1e-12)


# -- arm_capsules -------------------------------------------------------------------------
BOX_FACES = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
             (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]  # fmt: skip


def box_triangles(lo, hi) -> np.ndarray:
    corners = np.array([[(lo, hi)[i >> 2 & 1][0], (lo, hi)[i >> 1 & 1][1], (lo, hi)[i & 1][2]]
                        for i in range(8)])  # fmt: skip
    return corners[np.array(BOX_FACES)]


TWO_LINKS = """<robot name="two">
 <link name="base"><collision><origin xyz="0.1 0 0.02" rpy="0 0 0.3"/>
  <geometry><mesh filename="{a}" scale="1 1 2"/></geometry></collision></link>
 <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
  <origin xyz="0 0 0.3"/><axis xyz="0 0 1"/>
  <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
 <link name="l1"><collision><origin xyz="0 0.01 0" rpy="0.2 0 0"/>
  <geometry><mesh filename="{b}"/></geometry></collision></link>
</robot>
"""


def test_arm_capsules_enclose_each_mesh_and_end_with_the_tool(tmp_path: Path) -> None:
    """Two box links: each capsule is the fit of its mesh's vertices (scaled, placed in the
    parent joint's frame) grown by HULL_MARGIN_M; the tool capsule is exactly as given."""
    meshes = {
        "a": box_triangles((-0.05, -0.05, 0.0), (0.05, 0.05, 0.3)),
        "b": box_triangles((-0.04, -0.03, 0.0), (0.04, 0.03, 0.2)),
    }
    for name, tris in meshes.items():
        (tmp_path / f"{name}.stl").write_bytes(binary_stl(b"box", tris))
    urdf = tmp_path / "two.urdf"
    urdf.write_text(TWO_LINKS.format(a=tmp_path / "a.stl", b=tmp_path / "b.stl"))
    caps = arm_capsules(urdf, 1, [0, 0, 1], [0, 0, 2], 1)
    assert [c.name for c in caps] == ["base", "l1", "vlink_tool"]
    assert [c.joint for c in caps] == [0, 1, 1]
    scale = [np.array([1.0, 1.0, 2.0]), np.ones(3)]
    placement = [
        pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, 0.3), np.array([0.1, 0.0, 0.02])),
        pin.SE3(pin.rpy.rpyToMatrix(0.2, 0.0, 0.0), np.array([0.0, 0.01, 0.0])),
    ]
    for cap, name, s, M in zip(caps[:2], meshes, scale, placement, strict=True):
        V = (read_stl(tmp_path / f"{name}.stl") * s) @ M.rotation.T + M.translation
        a, b, r = fit_capsule(V)
        np.testing.assert_allclose(cap.a, a, atol=1e-9)
        np.testing.assert_allclose(cap.b, b, atol=1e-9)
        assert cap.radius == pytest.approx(r + HULL_MARGIN_M, abs=1e-9)
        excess = capsule_excess(V, cap.a, cap.b, cap.radius)
        assert -HULL_MARGIN_M - 1e-6 < excess <= -HULL_MARGIN_M + 1e-8
    tool = caps[2]
    assert tool.a.dtype == tool.b.dtype == np.float64
    np.testing.assert_array_equal(tool.a, [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(tool.b, [0.0, 0.0, 2.0])
    assert tool.radius == 1.0 and isinstance(tool.radius, float)
    assert isinstance(tool.joint, int)
    again = arm_capsules(str(urdf), 1, [0, 0, 1], [0, 0, 2], 0.5)  # the mesh fit is cached
    assert all(x is y for x, y in zip(again[:2], caps[:2], strict=True))
    assert again[2].radius == 0.5
