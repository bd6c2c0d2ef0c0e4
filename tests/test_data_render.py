"""The synthetic Kinect's K is measured against the renderer: a ball's centre recovered from its
depth pixels (noise off) lands within 0.1 mm of where it was put, for every renderer."""

from __future__ import annotations

import numpy as np
import pytest

from vlink.data._bullet import p
from vlink.data.render import KinectCamera, connect
from vlink.data.scene import add_ball
from vlink.geometry import depth_to_points, intrinsics, make_transform


def fit_sphere(pts: np.ndarray) -> tuple[np.ndarray, float]:
    """Algebraic least-squares sphere: |x|^2 = 2 c.x + (r^2 - |c|^2)."""
    A = np.c_[2 * pts, np.ones(len(pts))]
    sol = np.linalg.lstsq(A, (pts**2).sum(1), rcond=None)[0]
    c = sol[:3]
    return c, float(np.sqrt(sol[3] + c @ c))


@pytest.fixture(scope="module", params=["egl", "tiny"])
def client(request):
    c = connect(request.param)
    if c.renderer != request.param:  # pragma: no cover - EGL missing on this machine
        c.disconnect()
        pytest.skip(f"{request.param} renderer unavailable")
    yield c
    c.disconnect()


# camera frame = world frame, so centres are given in the optical frame directly
CASES = [
    ((0.0, 0.0, 1.2), 0.05),
    ((0.31, -0.17, 1.6), 0.08),
    ((-0.45, 0.28, 2.3), 0.10),
    ((0.12, 0.22, 0.9), 0.03),
]


@pytest.mark.parametrize("center, radius", CASES)
def test_ball_centre_from_depth_within_0p1mm(client, center, radius):
    cam = KinectCamera.kinect_v2()
    body = add_ball(client, np.array(center), radius, (0.8, 0.1, 0.1, 1.0))
    try:
        _, depth, seg = cam.render(client, np.eye(4))
    finally:
        p.removeBody(body, physicsClientId=client.id)
    pts, _, _ = depth_to_points(depth, cam.K, seg == body)
    assert len(pts) > 100
    c, r = fit_sphere(pts)
    err_mm = np.linalg.norm(c - np.array(center)) * 1e3
    assert err_mm < 0.1, f"{client.renderer}: centre off by {err_mm:.3f} mm ({c} vs {center})"
    assert abs(r - radius) * 1e3 < 0.1


def test_rows_and_columns_follow_the_optical_frame(client):
    """+x of the camera is to the right (larger u), +y is down (larger v)."""
    cam = KinectCamera.kinect_v2()
    body = add_ball(client, np.array([0.2, 0.15, 1.5]), 0.05, (1, 1, 1, 1))
    try:
        _, _, seg = cam.render(client, np.eye(4))
    finally:
        p.removeBody(body, physicsClientId=client.id)
    v, u = np.nonzero(seg == body)
    assert u.mean() > cam.K[0, 2] + 30 and v.mean() > cam.K[1, 2] + 20


def test_depth_is_metric_z_on_a_plane(client):
    """A wall facing the camera at z = 2 m reads 2 m everywhere (near/far linearisation);
    EGL's depth buffer quantises to ~0.05 mm there (render.py docstring)."""
    cam = KinectCamera(intrinsics(200.0, 200.0, 79.5, 59.5), 160, 120, near=0.4, far=8.0)
    vs = p.createVisualShape(p.GEOM_BOX, halfExtents=[3, 3, 0.01], physicsClientId=client.id)
    wall = p.createMultiBody(0, -1, vs, basePosition=[0, 0, 2.01], physicsClientId=client.id)
    try:
        _, depth, _ = cam.render(client, np.eye(4))
    finally:
        p.removeBody(wall, physicsClientId=client.id)
    assert np.abs(depth - 2.0).max() < 1e-4


def test_camera_pose_moves_the_image(client):
    """Rendering from T_world_cam equals rendering the world moved by its inverse."""
    cam = KinectCamera.kinect_v2()
    c_world = np.array([1.0, 0.5, 0.3])
    body = add_ball(client, c_world, 0.06, (0.2, 0.9, 0.2, 1.0))
    R = np.array([[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]])  # camera z along world +x
    T_world_cam = make_transform(R, [-0.5, 0.45, 0.35])
    try:
        _, depth, seg = cam.render(client, T_world_cam)
    finally:
        p.removeBody(body, physicsClientId=client.id)
    pts, _, _ = depth_to_points(depth, cam.K, seg == body)
    c_cam, _ = fit_sphere(pts)
    c_back = R @ c_cam + T_world_cam[:3, 3]
    assert np.linalg.norm(c_back - c_world) < 1e-4


def test_projection_matrix_maps_pixel_centres():
    """P sends the ray of pixel index (u, v) to the NDC of that pixel's centre."""
    cam = KinectCamera.kinect_v2()
    P = cam.projection_matrix("egl")
    W, H = cam.width, cam.height
    for u, v in [(0, 0), (511, 423), (100.0, 300.0)]:
        x = (u - cam.K[0, 2]) / cam.K[0, 0]
        y = (v - cam.K[1, 2]) / cam.K[1, 1]
        clip = P @ np.array([x, -y, -1.0, 1.0])  # OpenGL eye frame of the optical ray
        ndc = clip[:2] / clip[3]
        assert np.allclose(ndc, [2 * (u + 0.5) / W - 1, 1 - 2 * (v + 0.5) / H])


def test_falls_back_to_tinyrenderer_when_egl_is_missing(monkeypatch):
    """No EGL plugin on the machine: auto gives TinyRenderer, egl is a one-line DataError."""
    import vlink.data.render as render
    from vlink.errors import DataError

    monkeypatch.setattr(render, "egl_plugin_path", lambda: None)
    c = render.connect("auto")
    try:
        assert c.renderer == "tiny"
        _, depth, _ = KinectCamera.kinect_v2().render(c, np.eye(4))  # renders (nothing in view)
        assert depth.shape == (424, 512) and not depth.any()
    finally:
        c.disconnect()
    with pytest.raises(DataError, match="renderer=tiny"):
        render.connect("egl")


def test_where_nothing_is_hit_depth_is_zero_without_the_segmentation_pass(client):
    """A ball against empty space: the background reads 0 (no return), for each renderer,
    also when no segmentation pass runs (TinyRenderer clears its depth buffer to the
    float32 below 1.0, not 1.0, and read as 8 m there)."""
    cam = KinectCamera.kinect_v2()
    body = add_ball(client, np.array([0.0, 0.0, 1.5]), 0.08, (0.8, 0.1, 0.1, 1.0))
    try:
        _, with_seg, seg = cam.render(client, np.eye(4))
        _, without, none = cam.render(client, np.eye(4), segmentation=False)
    finally:
        p.removeBody(body, physicsClientId=client.id)
    assert none is None and (seg < 0).sum() > 100_000
    np.testing.assert_array_equal(without, with_seg)
    assert np.all(without[seg < 0] == 0) and without.max() < 2.0
