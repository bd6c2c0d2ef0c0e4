"""Masks -> labels: analytic silhouettes against the renderer, tight boxes, RLE round trips."""

from __future__ import annotations

import numpy as np
import pytest
from pycocotools import mask as mask_utils

from vlink.data._bullet import p
from vlink.data.labels import (
    ball_annotations,
    encode_rle,
    silhouette_pixels,
    tight_box,
    visible_masks,
)
from vlink.data.render import KinectCamera, connect
from vlink.data.scene import add_ball
from vlink.geometry import deproject, intrinsics, make_transform, transform_points
from vlink.localizer.analytic import render_depth

# pycocotools 2.0 calls numpy's __array__ without copy=: numpy 2 warns on every mask
pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning:pycocotools")


@pytest.fixture(scope="module")
def client():
    c = connect("auto")
    yield c
    c.disconnect()


@pytest.mark.parametrize(
    "center, radius", [((0.1, 0.05, 1.4), 0.08), ((-0.3, 0.2, 2.5), 0.04), ((0.0, 0.0, 0.8), 0.1)]
)
def test_silhouette_count_matches_rendered_ball(client, center, radius):
    cam = KinectCamera.kinect_v2()
    body = add_ball(client, np.array(center), radius, (1, 1, 1, 1))
    try:
        _, _, seg = cam.render(client, np.eye(4))
    finally:
        p.removeBody(body, physicsClientId=client.id)
    n_render = int((seg == body).sum())
    n_model = silhouette_pixels(np.array(center), radius, cam.K, seg.shape)
    # the mesh's rim differs from the sphere's by < 0.04 % of r: a few rim pixels at most
    assert abs(n_render - n_model) <= max(3, 0.01 * n_model), (n_render, n_model)


def test_silhouette_counts_beyond_the_image_border():
    cam = KinectCamera.kinect_v2()
    K = cam.K
    # centre projected on the left border column: about half the disc lies outside the image
    c = np.array([(0 - K[0, 2]) / K[0, 0] * 1.5, 0.0, 1.5])
    edge = silhouette_pixels(c, 0.1, K, (424, 512))
    K_wide = K.copy()
    K_wide[0, 2] += 200  # the same rays, in an image 200 px wider on the left
    whole = silhouette_pixels(c, 0.1, K_wide, (424, 712))
    assert edge == whole  # counted over the whole image plane, not just inside the image
    v, u = np.mgrid[0:424, 0:712]
    assert 0.4 < ((u >= 200) & _hits(c, 0.1, K_wide, u, v)).sum() / whole < 0.6
    assert silhouette_pixels(np.array([0.0, 0.0, 0.05]), 0.1, K, (424, 512)) == 424 * 512


def test_tight_box_and_rle_round_trip():
    m = np.zeros((30, 40), bool)
    m[5:9, 10:21] = True
    m[12, 3] = True
    assert tight_box(m) == (3.0, 5.0, 21.0, 13.0)
    rle = encode_rle(m)
    assert rle["size"] == [30, 40] and isinstance(rle["counts"], str)
    back = mask_utils.decode({"size": rle["size"], "counts": rle["counts"].encode()})
    assert np.array_equal(back.astype(bool), m)
    assert mask_utils.area({"size": rle["size"], "counts": rle["counts"].encode()}) == m.sum()
    with pytest.raises(ValueError):
        tight_box(np.zeros((3, 3), bool))


def test_annotations_skip_hidden_balls_and_mark_small_ones_crowd():
    K = KinectCamera.kinect_v2().K
    T = make_transform(np.eye(3), [0.5, 0.0, 0.2])  # T_world_cam
    T_cam_world = np.linalg.inv(T)
    big = (np.array([0.5, 0.0, 2.2]), 0.05)  # world; 2.0 m straight ahead of the camera
    small = (np.array([0.9, 0.4, 4.2]), 0.012)  # a few pixels at 4 m
    hidden = (np.array([0.5, 0.0, 3.0]), 0.04)  # right behind the big one
    balls = [(1, *big), (2, *small), (3, *hidden)]
    spheres = [(transform_points(T_cam_world, c), r) for _, c, r in balls]
    depth = render_depth(K, (424, 512), spheres, (np.array([0.0, 0.0, 1.0]), 5.0))
    anns = ball_annotations(balls, K, T, 40, depth)
    assert [a["category_id"] for a in anns] == [1, 2]
    assert anns[0]["iscrowd"] == 0 and anns[1]["iscrowd"] == 1 and 0 < anns[1]["area"] < 40
    assert np.allclose(anns[0]["center_cam"], [0.0, 0.0, 2.0])
    n_full = silhouette_pixels(spheres[0][0], 0.05, K, (424, 512))
    assert anns[0]["area"] == n_full and anns[0]["visible_fraction"] == 1.0


def _hits(c, r, K, u, v):
    x, y = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    cd = c[0] * x + c[1] * y + c[2]
    return c @ c - cd**2 / (x**2 + y**2 + 1) <= r**2


def test_visible_masks_are_the_analytic_visible_sets_with_occlusion():
    """Two balls, the nearer hiding part of the farther, in front of a wall: each mask is the
    set of pixels whose first hit is that ball, and its depth deprojects onto the sphere."""
    K = KinectCamera.kinect_v2().K
    near, far = (np.array([0.0, 0.0, 1.5]), 0.1), (np.array([0.12, 0.03, 2.0]), 0.12)
    depth = render_depth(K, (424, 512), [near, far], (np.array([0.0, 0.0, 1.0]), 3.0))
    m_near, m_far = visible_masks([near, far], K, depth)
    v, u = np.mgrid[0:424, 0:512]
    hit_near = _hits(*near, K, u, v)
    hit_far = _hits(*far, K, u, v) & ~hit_near
    assert np.array_equal(m_near, hit_near) and np.array_equal(m_far, hit_far)
    assert 0 < m_far.sum() < silhouette_pixels(*far, K, (424, 512))  # partly hidden
    for (c, r), m in ((near, m_near), (far, m_far)):
        pts = deproject(u[m], v[m], depth[m], K)
        assert np.allclose(np.linalg.norm(pts - c, axis=1), r, atol=1e-5)


def test_visible_masks_drop_pixels_whose_depth_is_off_the_ball():
    """A rim pixel reading the wall, and an occluder 5 cm in front of part of the ball."""
    K = KinectCamera.kinect_v2().K
    c, r = np.array([0.0, 0.0, 1.5]), 0.1
    depth = render_depth(K, (424, 512), [(c, r)], (np.array([0.0, 0.0, 1.0]), 4.0))
    v, u = np.mgrid[0:424, 0:512]
    hit = _hits(c, r, K, u, v)
    depth[200:210, 240:250] -= 0.05  # something in front of the ball there
    stray = tuple(np.argwhere(hit & ~np.roll(hit, 1, axis=1))[0])
    depth[stray] = 4.0  # a rim pixel that reads the wall
    (m,) = visible_masks([(c, r)], K, depth)
    expect = hit.copy()
    expect[200:210, 240:250] = False
    expect[stray] = False
    assert np.array_equal(m, expect)


def test_masks_agree_with_the_renderers_segmentation_pass(client):
    """The depth-derived masks against pybullet's own segmentation of a rendered frame: two
    balls (one partly behind the other) and a box occluder in front."""
    cam = KinectCamera.kinect_v2()
    spheres = [(np.array([0.05, 0.0, 1.4]), 0.08), (np.array([0.15, 0.02, 1.8]), 0.1)]
    bodies = [add_ball(client, c, r, (1, 1, 1, 1)) for c, r in spheres]
    vs = p.createVisualShape(p.GEOM_BOX, halfExtents=[0.03, 0.2, 0.03], physicsClientId=client.id)
    box = p.createMultiBody(0, -1, vs, basePosition=[0.0, 0.0, 1.2], physicsClientId=client.id)
    try:
        _, depth, seg = cam.render(client, np.eye(4))
    finally:
        for b in [*bodies, box]:
            p.removeBody(b, physicsClientId=client.id)
    masks = visible_masks(spheres, cam.K, depth)
    for body, m in zip(bodies, masks, strict=True):
        ref = seg == body
        inter, union = (m & ref).sum(), (m | ref).sum()
        assert inter / union >= 0.995, (body, inter, union)
        assert not (m & (seg == box)).any()


def test_balls_outside_the_image_or_behind_the_camera_get_empty_masks():
    K = KinectCamera.kinect_v2().K
    depth = np.full((424, 512), 3.0, np.float32)
    spheres = [(np.array([-3.0, 0.0, 1.0]), 0.1), (np.array([0.0, 0.0, -1.0]), 0.1)]
    assert [m.sum() for m in visible_masks(spheres, K, depth)] == [0, 0]


K = intrinsics(300.0, 300.0, 79.5, 59.5)


def _depth_of_sphere(c, r, shape=(120, 160)):
    H, W = shape
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones((H, W))], -1)
    b = d @ c
    dd = (d * d).sum(-1)
    disc = b * b - dd * (c @ c - r * r)
    z = np.where(disc >= 0, (b - np.sqrt(np.maximum(disc, 0))) / dd, 0.0)
    return z


def test_depth_within_the_tolerance_is_on_the_sphere():
    c, r = np.array([0.02, -0.01, 1.0]), 0.05
    full = silhouette_pixels(c, r, K, (120, 160))
    near = visible_masks([(c, r)], K, _depth_of_sphere(c, r + 0.0012))[0]
    # every pixel of the r-silhouette sees the r + 1.2 mm sphere at residual 1.2 mm
    assert near.sum() == full > 100
    far = visible_masks([(c, r)], K, _depth_of_sphere(c, r + 0.002))[0]
    assert far.sum() == 0
