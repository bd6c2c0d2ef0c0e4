"""Kinect v2 depth noise: the axial model, incidence from normals, each part on its own."""

from __future__ import annotations

import numpy as np
import pytest

from vlink.data._bullet import p
from vlink.data.config import NoiseConfig
from vlink.data.kinect import apply_kinect_noise, axial_sigma, incidence_angle
from vlink.data.render import KinectCamera, connect
from vlink.geometry import intrinsics

K = intrinsics(365.0, 365.0, 255.5, 211.5)
PARTS = ["axial", "lateral", "flying_pixels", "dropout", "quantization"]


def only(*parts: str, **extra) -> NoiseConfig:
    return NoiseConfig(**{k: {"enabled": k in parts, **extra.get(k, {})} for k in PARTS})


def test_axial_sigma_matches_fankhauser():
    # sigma_z [mm] = 1.5 - 0.5 z + 0.3 z^2 at normal incidence
    for z, mm in [(1.0, 1.3), (2.0, 1.7), (3.0, 2.7), (4.0, 4.3)]:
        assert axial_sigma(z, 0.0) == pytest.approx(mm * 1e-3, rel=1e-9)
    z, th = 2.0, np.deg2rad(60)
    expect = 1.7 + 0.1 * z**1.5 * th**2 / (np.pi / 2 - th) ** 2
    assert axial_sigma(z, th) == pytest.approx(expect * 1e-3)
    s = axial_sigma(np.full(5, 2.0), np.deg2rad([0, 20, 40, 60, 80]))
    assert np.all(np.diff(s) > 0)
    f32 = axial_sigma(np.float32([2.0]), np.float32([1.0]))
    assert f32.dtype == np.float32 and f32[0] == pytest.approx(axial_sigma(2.0, 1.0), rel=1e-5)


def plane_depth(n: np.ndarray, d: float, shape=(424, 512)) -> np.ndarray:
    """z of the plane n . X = d along each pixel's ray (analytic)."""
    H, W = shape
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    ray = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)], -1)
    return d / (ray @ n), ray


@pytest.mark.parametrize("axis", ["x", "y", "xy"])
@pytest.mark.parametrize("tilt_deg", [0.0, 30.0, 60.0])
def test_incidence_angle_of_a_tilted_plane(tilt_deg, axis):
    """Tilted about y (the u-gradient), about x (the v-gradient: a table seen from above)
    and about both."""
    t = np.deg2rad(tilt_deg)
    s = np.sin(t) / np.sqrt(2) if axis == "xy" else np.sin(t)
    n = np.array([s if "y" in axis else 0.0, s if "x" in axis else 0.0, np.cos(t)])
    z, ray = plane_depth(n, 2.0)
    expect = np.arccos(np.abs(ray @ n) / np.linalg.norm(ray, axis=-1))
    ok = (z > 0.5) & (z < 5.0)
    got = incidence_angle(np.where(ok, z, 0).astype(np.float32), K)
    inner = ok.copy()
    inner[:, 1:-1] &= ok[:, :-2] & ok[:, 2:]
    inner[1:-1] &= ok[:-2] & ok[2:]
    assert inner.mean() > 0.5
    assert np.abs(got - expect)[inner].max() < np.deg2rad(0.5)


def test_incidence_ignores_depth_edges():
    z = np.full((60, 80), 2.0, np.float32)
    z[:, 40:] = 3.0  # a step: both sides face the camera
    th = incidence_angle(z, intrinsics(60, 60, 39.5, 29.5))
    assert np.rad2deg(th).max() < 40  # off-axis rays only, no grazing at the step


def test_noise_off_is_identity():
    z = np.random.default_rng(0).uniform(0.6, 4, (50, 60)).astype(np.float32)
    out = apply_kinect_noise(z, K, NoiseConfig(enabled=False), np.random.default_rng(1))
    assert np.array_equal(out, z) and out is not z


def test_same_rng_same_noise_other_rng_other_noise():
    z = np.full((100, 120), 1.5, np.float32)
    a = apply_kinect_noise(z, K, NoiseConfig(), np.random.default_rng([3, 4]))
    b = apply_kinect_noise(z, K, NoiseConfig(), np.random.default_rng([3, 4]))
    c = apply_kinect_noise(z, K, NoiseConfig(), np.random.default_rng([3, 5]))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_dropouts_out_of_range_and_grazing():
    z = np.full((40, 50), 2.0, np.float32)
    z[:, :10] = 0.3
    z[:, 10:20] = 5.0
    theta = np.zeros_like(z)
    theta[:, 20:30] = np.deg2rad(85)
    out = apply_kinect_noise(z, K, only("dropout"), np.random.default_rng(0), incidence=theta)
    assert np.all(out[:, :30] == 0)
    assert (out[:, 30:] == 2.0).mean() > 0.99  # only random dropouts (0.2 %)


def test_quantization_to_millimetres():
    z = np.random.default_rng(0).uniform(0.6, 4, (30, 30)).astype(np.float32)
    out = apply_kinect_noise(z, K, only("quantization"), np.random.default_rng(0))
    assert np.allclose(out * 1000, np.rint(out * 1000), atol=1e-3)
    assert np.abs(out - z).max() <= 0.0005 + 1e-6


def test_flying_pixels_only_on_edges_and_between_the_sides():
    z = np.full((40, 60), 1.0, np.float32)
    z[:, 30:] = 2.0
    out = apply_kinect_noise(z, K, only("flying_pixels"), np.random.default_rng(0))
    changed = np.argwhere(out != z)
    assert len(changed) > 10
    assert set(np.unique(changed[:, 1])) <= {29, 30}
    assert np.all((out >= 1.0) & (out <= 2.0))


def test_lateral_noise_moves_edges_not_flat_surfaces():
    z = np.full((60, 80), 1.0, np.float32)
    z[:, 40:] = 2.0
    out = apply_kinect_noise(z, K, only("lateral"), np.random.default_rng(0))
    moved = np.argwhere(out != z)
    assert len(moved) > 20 and np.abs(moved[:, 1] - 39.5).max() < 8
    assert np.all(np.isin(out, [1.0, 2.0]))


@pytest.fixture(scope="module")
def wall_depths():
    """Clean renders of a wall facing the camera at 1, 2 and 3 m (EGL or TinyRenderer)."""
    client = connect("auto")
    cam = KinectCamera.kinect_v2()
    out = {}
    for z in (1.0, 2.0, 3.0):
        vs = p.createVisualShape(p.GEOM_BOX, halfExtents=[5, 5, 0.01], physicsClientId=client.id)
        wall = p.createMultiBody(
            0, -1, vs, basePosition=[0, 0, z + 0.01], physicsClientId=client.id
        )
        _, depth, _ = cam.render(client, np.eye(4))
        p.removeBody(wall, physicsClientId=client.id)
        out[z] = depth
    client.disconnect()
    return cam, out


@pytest.mark.parametrize("z", [1.0, 2.0, 3.0])
def test_wall_noise_std_matches_the_model_within_10_percent(wall_depths, z):
    """Default noise (every part on) on a rendered wall: the per-pixel spread of depth about
    the clean render matches sqrt(sigma_z(z, theta)^2 + step^2 / 12) (axial model plus the
    1 mm quantisation). Lateral noise and flying pixels leave a flat wall alone; dropouts are
    excluded as invalid pixels."""
    cam, depths = wall_depths
    clean = depths[z]
    cfg = NoiseConfig()
    noisy = apply_kinect_noise(clean, cam.K, cfg, np.random.default_rng(int(z * 10)))
    theta = incidence_angle(clean, cam.K)
    ok = noisy > 0
    step = cfg.quantization.step_m
    model = np.sqrt(axial_sigma(clean.astype(np.float64), theta) ** 2 + step**2 / 12)
    res = (noisy.astype(np.float64) - clean)[ok]
    measured = res.std()
    expected = np.sqrt(np.mean(model[ok] ** 2))
    assert abs(res.mean()) < 0.1 * expected
    assert measured == pytest.approx(expected, rel=0.10), (z, measured, expected)
    assert (res / model[ok]).std() == pytest.approx(1.0, rel=0.10)


@pytest.mark.parametrize("sigma", [0.8, 1.6, 2.0])
def test_rounded_gaussian_table_has_the_rounded_normal_variance(sigma):
    from vlink.data.kinect import rounded_gaussian_lut

    lut = rounded_gaussian_lut(sigma)
    assert lut.shape == (256,) and np.array_equal(lut, -lut[::-1])  # symmetric, zero mean
    # rounding N(0, s^2) to integers adds ~1/12 to the variance (Sheppard)
    assert lut.var() == pytest.approx(sigma**2 + 1 / 12, rel=0.05)


def test_flying_pixels_on_a_horizontal_edge():
    parts = ["axial", "lateral", "flying_pixels", "dropout", "quantization"]
    cfg = NoiseConfig(**{k: {"enabled": k == "flying_pixels"} for k in parts})
    z = np.full((40, 60), 1.0, np.float32)
    z[20:] = 2.0
    out = apply_kinect_noise(z, K, cfg, np.random.default_rng(0))
    changed = np.argwhere(out != z)
    assert len(changed) > 10
    assert set(np.unique(changed[:, 0])) <= {19, 20}
    moved = out[out != z]
    assert np.all((moved > 1.0) & (moved < 2.0))
