"""Camera and transform identities: project/deproject and world/camera round trips."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vlink.geometry import (
    box_center_index,
    check_K,
    deproject,
    depth_to_points,
    intrinsics,
    invert_transform,
    make_transform,
    project,
    transform_points,
)

K = intrinsics(365.0, 364.0, 255.5, 211.5)
finite = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(x=finite, y=finite, z=st.floats(0.3, 5.0))
def test_project_deproject_round_trip(x, y, z):
    p = np.array([x, y, z])
    uv = project(p, K)
    assert np.allclose(deproject(uv[0], uv[1], z, K), p, atol=1e-12)


def test_skewed_intrinsics_are_the_matrix_product():
    """With skew s = K[0, 1]: (u, v, 1) z = K p, and deproject inverts it."""
    Ks = K.copy()
    Ks[0, 1] = 2.5
    rng = np.random.default_rng(0)
    p = rng.uniform([-0.8, -0.6, 0.5], [0.8, 0.6, 4.0], (20, 3))
    uv = project(p, Ks)
    hom = p @ Ks.T
    np.testing.assert_allclose(uv, hom[:, :2] / hom[:, 2:], atol=1e-12)
    np.testing.assert_allclose(deproject(uv[:, 0], uv[:, 1], p[:, 2], Ks), p, atol=1e-12)
    assert not np.allclose(uv, project(p, K))  # the skew moved the pixels


def test_principal_point_looks_down_the_axis():
    assert np.allclose(deproject(255.5, 211.5, 2.0, K), [0, 0, 2.0])


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q * np.linalg.det(q)


def test_transform_inverse_round_trip():
    rng = np.random.default_rng(0)
    T = make_transform(random_rotation(rng), rng.normal(size=3))
    p = rng.normal(size=(10, 3))
    assert np.allclose(transform_points(invert_transform(T), transform_points(T, p)), p)
    assert np.allclose(invert_transform(T) @ T, np.eye(4))


def test_depth_to_points_skips_invalid_pixels():
    d = np.full((4, 5), 2.0, dtype=np.float32)
    d[0, 0] = 0.0
    d[1, 1] = np.nan
    pts, v, u = depth_to_points(d, K)
    assert pts.shape == (18, 3) and not ((v == 0) & (u == 0)).any()
    assert np.allclose(pts[:, 2], 2.0)


def test_box_center_is_half_a_pixel_from_edges():
    # the tight box of pixels 10..19 x 4..5 has edges 10..20 x 4..6 and its centre pixel 14.5, 4.5
    assert np.allclose(box_center_index([10, 4, 20, 6]), [14.5, 4.5])


@pytest.mark.parametrize("bad", [np.eye(2), np.full((3, 3), np.nan), np.diag([-1.0, 1.0, 1.0])])
def test_check_K_rejects_malformed(bad):
    with pytest.raises(ValueError, match="K"):
        check_K(bad)
