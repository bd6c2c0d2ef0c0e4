"""Fine sphere meshes: topology, area-mean radius, deterministic files, per-radius names; and the
rendered difference between pybullet's coarse sphere and the icosphere."""

from __future__ import annotations

import numpy as np
import pytest

from vlink.data._bullet import p
from vlink.data.mesh import ball_mesh_file, icosphere, obj_text, sphere_mesh_file
from vlink.data.render import KinectCamera, connect
from vlink.data.scene import add_ball
from vlink.geometry import depth_to_points


@pytest.mark.parametrize("s", [0, 1, 3])
def test_icosphere_is_closed_outward_and_unit_mean(s):
    v, f = icosphere(s)
    assert v.shape == (10 * 4**s + 2, 3) and f.shape == (20 * 4**s, 3)
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2)  # closed 2-manifold
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    normal = np.cross(b - a, c - a)
    assert np.all(np.einsum("ij,ij->i", normal, a + b + c) > 0)  # counter-clockwise outside
    r = np.linalg.norm(v, axis=1)
    assert np.ptp(r) < 1e-12  # vertices on one sphere, slightly outside the unit one
    assert 1.0 < r[0] < 1.0 + 0.2 / 4**s


def test_obj_file_is_deterministic_and_cached(tmp_path):
    a = sphere_mesh_file(2, tmp_path)
    text = a.read_text()
    assert text == obj_text(*icosphere(2))
    assert text.count("\nf ") == 320
    assert sphere_mesh_file(2, tmp_path) == a


def test_each_radius_gets_its_own_name_for_one_mesh(tmp_path):
    a = ball_mesh_file(0.05, 3, tmp_path)
    b = ball_mesh_file(0.0505, 3, tmp_path)
    assert a != b and a.resolve() == b.resolve() == sphere_mesh_file(3, tmp_path).resolve()
    assert ball_mesh_file(0.05, 3, tmp_path) == a
    with pytest.raises(ValueError):
        ball_mesh_file(-0.01)


def test_fine_mesh_fits_a_sphere_coarse_builtin_does_not():
    """8 cm ball at 1.5 m, depth-fitted: pybullet's GEOM_SPHERE comes out ~3.4 mm small, the
    icosphere within 0.05 mm (benchmarks/bench_synth.py prints the figures)."""
    client = connect("auto")
    cam = KinectCamera.kinect_v2()
    center, r = np.array([0.07, -0.05, 1.5]), 0.08
    vs = p.createVisualShape(p.GEOM_SPHERE, radius=r, physicsClientId=client.id)
    coarse = p.createMultiBody(0, -1, vs, basePosition=[1.0, 0, 1.5], physicsClientId=client.id)
    fine = add_ball(client, center, r, (1, 0, 0, 1), subdivisions=4)
    _, depth, seg = cam.render(client, np.eye(4))
    client.disconnect()
    radii = {}
    for name, body, c in (("coarse", coarse, [1.0, 0, 1.5]), ("fine", fine, center)):
        pts, _, _ = depth_to_points(depth, cam.K, seg == body)
        A = np.c_[2 * pts, np.ones(len(pts))]
        sol = np.linalg.lstsq(A, (pts**2).sum(1), rcond=None)[0]
        radii[name] = np.sqrt(sol[3] + sol[:3] @ sol[:3])
        if name == "fine":
            assert np.linalg.norm(sol[:3] - c) < 5e-5
    assert abs(radii["fine"] - r) < 5e-5
    assert r - radii["coarse"] > 1e-3
