"""Workspace building and scene randomisation (no rendering)."""

from __future__ import annotations

import numpy as np
import pytest

import vlink.data as vdata
from vlink.data import workspace as ws
from vlink.data._bullet import p
from vlink.data.config import SynthConfig
from vlink.data.render import connect
from vlink.data.scene import add_ball, build_workspace, random_camera_pose, randomize_scene


@pytest.fixture(scope="module")
def world():
    client = connect("tiny")  # no rendering here
    yield build_workspace(client)
    client.disconnect()


def test_public_surface_imports():
    for name in vdata.__all__:
        assert getattr(vdata, name) is not None, name


def test_workspace_bodies(world):
    c = world.client.id
    assert len(world.arm_joints) == 7 and world.joint_limits.shape == (7, 2)
    aabb_min, aabb_max = p.getAABB(world.table, physicsClientId=c)
    assert aabb_max[2] == pytest.approx(ws.TABLE.top_z, abs=1e-3)
    assert aabb_min[0] == pytest.approx(ws.TABLE.x_range[0], abs=1e-3)
    com = p.getBasePositionAndOrientation(world.robot, physicsClientId=c)[0]
    com_in_base = p.getDynamicsInfo(world.robot, -1, physicsClientId=c)[3]
    assert np.allclose(np.subtract(com, com_in_base), ws.ROBOT_BASE_XYZ)


def test_add_ball_has_an_exact_sphere_collision(world):
    c = world.client.id
    body = add_ball(world.client, np.array([0.6, 0.1, 0.3]), 0.0425, (1, 0, 0, 1))
    shape = p.getCollisionShapeData(body, -1, physicsClientId=c)[0]
    assert shape[2] == p.GEOM_SPHERE and shape[3][0] == pytest.approx(0.0425)
    p.removeBody(body, physicsClientId=c)


def test_same_rng_same_scene_and_balls_are_placed_legally(world):
    cfg = SynthConfig()
    n_bodies = p.getNumBodies(physicsClientId=world.client.id)
    scenes = []
    for _ in range(2):
        s = randomize_scene(world, np.random.default_rng([0, 11]), cfg)
        scenes.append([(b.class_id, tuple(b.center_world), b.radius) for b in s.balls])
        for b in s.balls:
            assert cfg.balls.radius_min <= b.radius <= cfg.balls.radius_max
            assert (
                abs(b.radius / cfg.balls.radius_step - round(b.radius / cfg.balls.radius_step))
                < 1e-6
            )
            assert b.center_world[2] - b.radius >= ws.TABLE.top_z - 1e-9
            for o in s.balls:
                if o is not b:
                    assert np.linalg.norm(b.center_world - o.center_world) > b.radius + o.radius
            assert not p.getClosestPoints(b.body, world.robot, 0.0, physicsClientId=world.client.id)
        s.clear(world.client)
    assert scenes[0] == scenes[1]
    assert p.getNumBodies(physicsClientId=world.client.id) == n_bodies


@pytest.mark.parametrize(("in_air", "lo", "hi"), [(0.35, 0.5, 0.8), (0.0, 1.0, 1.0)])
def test_balls_lie_on_the_table_as_often_as_in_air_fraction_says(world, in_air, lo, hi):
    """The placement probe had tested a table ball against the table it rests on, so it
    refused every table position: every ball floated (0 of 702 on the table), and
    ``in_air_fraction=0`` gave frames without a ball."""
    cfg = SynthConfig(balls={"in_air_fraction": in_air})
    on_table = n = 0
    for k in range(12):
        s = randomize_scene(world, np.random.default_rng([5, k]), cfg)
        n += len(s.balls)
        on_table += sum(abs(b.center_world[2] - b.radius - ws.TABLE.top_z) < 1e-3 for b in s.balls)
        for b in s.balls:  # resting on it, not in it
            assert b.center_world[2] - b.radius >= ws.TABLE.top_z
        s.clear(world.client)
    assert n >= 24 and lo <= on_table / n <= hi, (on_table, n)


def test_radii_rounded_to_the_step_stay_within_the_range(world):
    """A radius_max off the radius_step grid: rounding used to go up to 0.1 with max 0.095."""
    cfg = SynthConfig(balls={"radius_max": 0.095, "radius_step": 0.02, "count_min": 6})
    seen = []
    for k in range(8):
        s = randomize_scene(world, np.random.default_rng([3, k]), cfg)
        seen += [b.radius for b in s.balls]
        s.clear(world.client)
    assert seen and max(seen) <= 0.095 and min(seen) >= cfg.balls.radius_min


def test_camera_pose_jitters_round_the_mount():
    cfg = SynthConfig()
    for k in range(20):
        T = random_camera_pose(np.random.default_rng(k), cfg)
        assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
        assert np.linalg.norm(T[:3, 3] - ws.KINECT_EYE) <= cfg.camera_pose.eye_jitter_m + 1e-12
        # still looking at the table: its centre projects in front of the camera
        p_cam = T[:3, :3].T @ (ws.TABLE.center_top - T[:3, 3])
        assert p_cam[2] > 0.5
