"""Masks -> labels: analytic silhouettes against the renderer, tight boxes, RLE round trips."""

from __future__ import annotations

import numpy as np
import pytest
from pycocotools import mask as mask_utils

from vlink.data._bullet import p
from vlink.data.labels import (
    ball_annotations,
    encode_rle,
    on_sphere,
    silhouette_pixels,
    tight_box,
)
from vlink.data.render import KinectCamera, connect
from vlink.data.scene import add_ball
from vlink.geometry import deproject, make_transform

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
    seg = np.full((424, 512), -1, np.int32)
    seg[100:120, 200:230] = 7  # 600 px
    seg[300:303, 50:53] = 8  # 9 px
    T = make_transform(np.eye(3), [0.5, 0.0, 0.2])
    balls = [(7, 1, np.array([0.5, 0.0, 2.2]), 0.05), (8, 2, np.array([0.1, 0.2, 3.2]), 0.03),
             (9, 3, np.array([0.0, 0.0, 2.0]), 0.05)]  # fmt: skip
    anns = ball_annotations(seg, balls, K, T, min_visible_pixels=40)
    assert [a["category_id"] for a in anns] == [1, 2]
    assert anns[0]["bbox"] == [200.0, 100.0, 30.0, 20.0] and anns[0]["iscrowd"] == 0
    assert anns[1]["iscrowd"] == 1 and anns[1]["area"] == 9
    assert np.allclose(anns[0]["center_cam"], [0.0, 0.0, 2.0])
    assert 0 < anns[0]["visible_fraction"] <= 1


def _hits(c, r, K, u, v):
    x, y = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    cd = c[0] * x + c[1] * y + c[2]
    return c @ c - cd**2 / (x**2 + y**2 + 1) <= r**2


def test_on_sphere_drops_pixels_whose_depth_is_off_the_ball():
    """A rim pixel the segmentation pass gives the ball but the depth pass gives the floor."""
    K = KinectCamera.kinect_v2().K
    c, r = np.array([0.0, 0.0, 1.5]), 0.1
    v, u = np.mgrid[0:424, 0:512]
    hit = _hits(c, r, K, u, v)
    x, y = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    d2 = x**2 + y**2 + 1
    cd = c[0] * x + c[1] * y + c[2]
    t = (cd - np.sqrt(np.maximum(cd**2 - d2 * (c @ c - r**2), 0))) / d2  # near intersection
    depth = np.where(hit, t, 4.0)
    mask = hit.copy()
    stray = tuple(np.argwhere(~hit & np.roll(hit, 1, axis=1))[0])
    mask[stray] = True
    kept = on_sphere(mask, depth, K, c, r)
    assert np.array_equal(kept, hit)
    pts = deproject(u[kept], v[kept], depth[kept], K)
    assert np.allclose(np.linalg.norm(pts - c, axis=1), r)
