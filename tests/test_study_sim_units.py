"""Fast unit tests of vlink.study.sim: the pybullet world that measures link-to-ball distances.

One world per module with the default tool and one with an off-axis tool; no episodes.
Answers are analytic (the tool capsule's end cap against a ball) or Pinocchio's frames.
"""

from __future__ import annotations

import functools
import re
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from vlink.controller.kinematics import FLANGE_Z, Q_HOME, ArmModel, iiwa_urdf_path
from vlink.controller.perception import BallState
from vlink.data._bullet import p as pb
from vlink.study import sim
from vlink.study.sim import SimWorld, _rpy, robot_with_tool_urdf

#: the defaults of SimWorld and ArmModel
OFFSET, RADIUS = (0.0, 0.0, 0.145), 0.025
#: an off-axis tool with another radius
OFFSET_B, RADIUS_B = (0.04, -0.03, 0.13), 0.02
TOOL_LINK = 7
FACE = np.array([0.0, 0.0, FLANGE_Z])


@pytest.fixture(scope="module")
def decoy():
    """A client opened before the worlds, so that none of them is pybullet's default client
    (0): a call that loses its ``physicsClientId`` reaches this one, which holds a sphere."""
    c = pb.connect(pb.DIRECT)
    shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=0.5, physicsClientId=c)
    pb.createMultiBody(0.0, shape, basePosition=[0.0, 0.0, -3.0], physicsClientId=c)
    yield c
    pb.disconnect(c)


@pytest.fixture(scope="module")
def world(decoy):
    w = SimWorld()
    yield w
    w.close()


@pytest.fixture(scope="module")
def world_b(decoy):
    w = SimWorld(OFFSET_B, RADIUS_B)
    yield w
    w.close()


@functools.cache
def arm(offset: tuple[float, float, float]) -> ArmModel:
    return ArmModel(offset)


def ball(c, r: float) -> BallState:
    return BallState(center_world=np.asarray(c, dtype=np.float64), radius=r)


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def cap(offset, radius: float, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World (tool point, end-cap centre, capsule axis) of the tool at ``q`` (Pinocchio)."""
    p7, R7 = arm(tuple(offset)).flange_pose(q)
    tip = np.asarray(offset, dtype=np.float64)
    u = unit(tip - np.array([0.0, 0.0, FLANGE_Z]))
    return p7 + R7 @ tip, p7 + R7 @ (tip - radius * u), R7 @ u


def perp(u: np.ndarray) -> np.ndarray:
    return unit(np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0]))


# --- _rpy -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "rpy",
    [(0.3, -0.4, 1.1), (-2.5, 1.2, -3.0), (1.9, -1.3, 0.2), (0.0, 0.0, 0.0),
     (0.7, np.pi / 2 - 1e-6, -0.5), (-1.2, -np.pi / 2 + 1e-6, 2.9)],
)  # fmt: skip
def test_rpy_inverts_the_urdf_rotation_rz_ry_rx(rpy) -> None:
    R = Rotation.from_euler("xyz", rpy).as_matrix()  # extrinsic x, y, z: Rz Ry Rx
    got = _rpy(R)
    assert all(isinstance(a, float) for a in got)
    np.testing.assert_allclose(got, rpy, atol=1e-8)
    np.testing.assert_allclose(Rotation.from_euler("xyz", got).as_matrix(), R, atol=1e-9)
    np.testing.assert_allclose(pin.rpy.rpyToMatrix(*got), R, atol=1e-9)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_rpy_clips_a_rounded_sine_at_gimbal_lock(sign: float) -> None:
    """|R[2, 0]| a rounding above 1 is pitch -+pi/2, not NaN."""
    R = Rotation.from_euler("xyz", (0.0, -sign * np.pi / 2, 0.0)).as_matrix()
    R[2, 0] = np.nextafter(sign, 2 * sign)
    roll, pitch, yaw = _rpy(R)
    assert pitch == -sign * np.pi / 2
    assert np.isfinite(roll) and np.isfinite(yaw)


# --- robot_with_tool_urdf -----------------------------------------------------------------


def tool_xml(text: str) -> tuple[ET.Element, ET.Element]:
    root = ET.fromstring(text)
    links = [e for e in root.findall("link") if e.get("name") == "vlink_tool"]
    joints = [e for e in root.findall("joint") if e.get("name") == "vlink_tool_joint"]
    assert len(links) == 1 and len(joints) == 1
    return links[0], joints[0]


def floats(s: str) -> np.ndarray:
    return np.array([float(x) for x in s.split()])


def test_urdf_meshes_are_absolute_paths_into_pybullet_data() -> None:
    text = robot_with_tool_urdf(OFFSET, RADIUS)
    names = re.findall(r'filename="([^"]*)"', text)
    source = iiwa_urdf_path()
    assert len(names) == source.read_text(encoding="utf-8").count('filename="') > 0
    for name in names:
        assert name.startswith(f"{source.parent}/")
        assert Path(name).is_file()


@pytest.mark.parametrize(("offset", "radius"), [(OFFSET, RADIUS), (OFFSET_B, RADIUS_B)])
def test_urdf_tool_is_a_capsule_from_the_flange_face_to_the_tool_point(offset, radius) -> None:
    text = robot_with_tool_urdf(offset, radius)
    assert text.count("</robot>") == 1 and text.rstrip().endswith("</robot>")
    link, joint = tool_xml(text)
    col = link.find("collision")
    capsule = col.find("geometry/capsule")
    assert capsule.get("radius") == str(radius)
    face, tip = np.array([0.0, 0.0, FLANGE_Z]), np.asarray(offset)
    length = float(np.linalg.norm(tip - face))
    assert float(capsule.get("length")) == pytest.approx(length - 2 * radius, abs=1e-12)
    origin = col.find("origin")
    np.testing.assert_allclose(floats(origin.get("xyz")), (face + tip) / 2, atol=1e-9)
    R = Rotation.from_euler("xyz", floats(origin.get("rpy"))).as_matrix()
    np.testing.assert_allclose(R[:, 2], unit(tip - face), atol=1e-8)
    assert joint.get("type") == "fixed"
    assert joint.find("parent").get("link") == "lbr_iiwa_link_7"
    assert joint.find("child").get("link") == "vlink_tool"
    assert floats(joint.find("origin").get("xyz")).tolist() == [0.0, 0.0, 0.0]
    assert floats(joint.find("origin").get("rpy")).tolist() == [0.0, 0.0, 0.0]
    assert float(link.find("inertial/mass").get("value")) > 0.0


def test_urdf_tool_at_the_flange_face_is_a_short_unrotated_capsule() -> None:
    link, _ = tool_xml(robot_with_tool_urdf((0.0, 0.0, FLANGE_Z), 0.01))
    col = link.find("collision")
    assert float(col.find("geometry/capsule").get("length")) == 1e-4
    np.testing.assert_allclose(floats(col.find("origin").get("xyz")), [0, 0, FLANGE_Z], atol=0)
    assert floats(col.find("origin").get("rpy")).tolist() == [0.0, 0.0, 0.0]


def test_urdf_tool_of_at_most_1e_9_m_has_no_axis() -> None:
    """At the threshold itself the capsule sits at the face, unrotated."""
    link, _ = tool_xml(robot_with_tool_urdf((1e-9, 0.0, FLANGE_Z), 0.01))
    col = link.find("collision")
    assert floats(col.find("origin").get("xyz")).tolist() == [0.0, 0.0, FLANGE_Z]
    assert floats(col.find("origin").get("rpy")).tolist() == [0.0, 0.0, 0.0]


def test_urdf_short_tool_keeps_a_minimal_segment() -> None:
    """A tool shorter than its diameter: the capsule's segment is 1e-4 m, not negative."""
    link, _ = tool_xml(robot_with_tool_urdf((0.0, 0.0, FLANGE_Z + 0.03), 0.025))
    assert float(link.find("collision/geometry/capsule").get("length")) == 1e-4


# --- the world: robot, kinematics -------------------------------------------------------


def test_world_has_the_seven_revolute_joints_and_the_tool_link(world) -> None:
    assert world.joints == [0, 1, 2, 3, 4, 5, 6]
    assert pb.getNumJoints(world.robot, physicsClientId=world.client) == 8
    assert world.link_name(TOOL_LINK) == "vlink_tool"


def test_world_loads_the_default_tool_geometry(world, world_b) -> None:
    for w, (offset, radius) in ((world, (OFFSET, RADIUS)), (world_b, (OFFSET_B, RADIUS_B))):
        (shape,) = pb.getCollisionShapeData(w.robot, TOOL_LINK, physicsClientId=w.client)
        assert shape[2] == pb.GEOM_CAPSULE
        length = np.linalg.norm(np.asarray(offset) - [0, 0, FLANGE_Z])
        assert shape[3][0] == pytest.approx(length - 2 * radius, abs=1e-9)
        assert shape[3][1] == pytest.approx(radius, abs=1e-12)
        np.testing.assert_allclose(shape[5], (np.asarray(offset) + FACE) / 2,
                                   atol=1e-9)  # fmt: skip


def test_the_temporary_urdf_is_removed(monkeypatch) -> None:
    made: list[str] = []
    real = tempfile.mkstemp

    def mkstemp(*a, **k):
        fd, path = real(*a, **k)
        made.append(path)
        return fd, path

    monkeypatch.setattr(sim.tempfile, "mkstemp", mkstemp)
    with SimWorld() as w:
        assert pb.isConnected(w.client)
    assert len(made) == 1
    assert not Path(made[0]).exists()
    assert Path(made[0]).name.startswith("vlink-iiwa-") and made[0].endswith(".urdf")


def pin_frames(q) -> dict[str, np.ndarray]:
    a = arm(OFFSET)
    pin.forwardKinematics(a.model, a.data, np.asarray(q, dtype=np.float64))
    pin.updateFramePlacements(a.model, a.data)
    return {f.name: a.data.oMf[i].translation.copy() for i, f in enumerate(a.model.frames)}


def test_link_frames_are_pinocchios_at_random_q(world) -> None:
    rng = np.random.default_rng(11)
    for _ in range(4):
        q = rng.uniform(-2.0, 2.0, 7)
        world.set_q(q)
        frames = pin_frames(q)
        for link in range(7):
            np.testing.assert_allclose(
                world.link_position(link), frames[f"lbr_iiwa_link_{link + 1}"], atol=1e-6
            )
        p7, _ = arm(OFFSET).flange_pose(q)
        np.testing.assert_allclose(world.link_position(TOOL_LINK), p7, atol=1e-6)


def test_tool_link_frame_at_q0_is_the_flange_pose(world_b) -> None:
    q = np.zeros(7)
    world_b.set_q(q)
    p7, _ = arm(OFFSET_B).flange_pose(q)
    pos = world_b.link_position(TOOL_LINK)
    assert pos.dtype == np.float64 and pos.shape == (3,)
    np.testing.assert_allclose(pos, p7, atol=1e-6)


def test_set_q_needs_one_angle_per_joint(world) -> None:
    with pytest.raises(ValueError):
        world.set_q(np.zeros(6))
    with pytest.raises(ValueError):
        world.set_q(np.zeros(8))


# --- distances ----------------------------------------------------------------------------


def near_ball(offset, radius, q, gap: float, r_ball: float, tilt: float = 0.6):
    """A ball ``gap`` from the tool's end cap along a direction tilted off the axis."""
    _, e, u = cap(offset, radius, q)
    d = unit(u + tilt * perp(u))
    return e + (radius + gap + r_ball) * d, e + radius * d


@pytest.mark.parametrize("gap", [0.004, 0.05, 0.12])
def test_distance_to_a_ball_off_the_tool_cap(world, gap: float) -> None:
    q, rb = np.array(Q_HOME), 0.04
    world.set_q(q)
    c, surface = near_ball(OFFSET, RADIUS, q, gap, rb)
    world.set_obstacles((ball(c, rb),))
    d, link, point = world.closest()
    assert isinstance(d, float) and isinstance(link, int)
    assert d == pytest.approx(gap, abs=1e-6)
    assert link == TOOL_LINK and world.link_name(link) == "vlink_tool"
    assert point.dtype == np.float64
    np.testing.assert_allclose(point, surface, atol=1e-6)
    assert world.link_distance() == (d, link)


def test_distance_along_the_off_axis_tool_ends_at_the_tool_point(world_b) -> None:
    q, rb, gap = np.array(Q_HOME), 0.03, 0.02
    world_b.set_q(q)
    tip, _, u = cap(OFFSET_B, RADIUS_B, q)
    world_b.set_obstacles((ball(tip + (gap + rb) * u, rb),))
    d, link, point = world_b.closest()
    assert d == pytest.approx(gap, abs=1e-6) and link == TOOL_LINK
    np.testing.assert_allclose(point, tip, atol=1e-6)
    c, surface = near_ball(OFFSET_B, RADIUS_B, q, gap, rb, tilt=-0.8)
    world_b.set_obstacles((ball(c, rb),))
    d, link, point = world_b.closest()
    assert d == pytest.approx(gap, abs=1e-6) and link == TOOL_LINK
    np.testing.assert_allclose(point, surface, atol=1e-6)


def test_a_penetrating_ball_is_a_negative_distance(world) -> None:
    q, rb = np.array(Q_HOME), 0.04
    world.set_q(q)
    c, _ = near_ball(OFFSET, RADIUS, q, -0.01, rb)
    world.set_obstacles((ball(c, rb),))
    d, link = world.link_distance()
    assert d == pytest.approx(-0.01, abs=1e-4) and link == TOOL_LINK


def test_a_ball_beyond_the_query_radius_is_no_distance(world) -> None:
    q, rb = np.array(Q_HOME), 0.04
    world.set_q(q)
    c, _ = near_ball(OFFSET, RADIUS, q, 0.35, rb, tilt=0.0)
    world.set_obstacles((ball(c, rb),))
    d, link, point = world.closest()
    assert (d, link, point) == (0.3, -2, None) and isinstance(d, float)
    assert world.link_distance() == (0.3, -2)
    assert world.closest(0.5)[0] == pytest.approx(0.35, abs=1e-6)
    c, _ = near_ball(OFFSET, RADIUS, q, 0.15, rb, tilt=0.0)
    world.move_obstacles((ball(c, rb),))
    assert world.closest(0.1) == (0.1, -2, None)
    assert world.link_distance(0.1) == (0.1, -2)
    assert world.link_distance(0.2)[0] == pytest.approx(0.15, abs=1e-6)
    assert world.closest()[1] == TOOL_LINK


def test_no_balls_is_no_distance(world) -> None:
    world.set_obstacles(())
    assert world.closest() == (0.3, -2, None)
    assert world.link_distance(0.7) == (0.7, -2)


@pytest.mark.parametrize("order", [0, 1])
def test_the_nearer_of_two_balls_wins(world, order: int) -> None:
    q, rb = np.array(Q_HOME), 0.03
    world.set_q(q)
    near, s_near = near_ball(OFFSET, RADIUS, q, 0.02, rb, tilt=0.7)
    far, _ = near_ball(OFFSET, RADIUS, q, 0.06, rb, tilt=-0.7)
    balls = (ball(near, rb), ball(far, rb))
    world.set_obstacles(balls if order == 0 else balls[::-1])
    d, link, point = world.closest()
    assert d == pytest.approx(0.02, abs=1e-6) and link == TOOL_LINK
    np.testing.assert_allclose(point, s_near, atol=1e-6)


def test_set_obstacles_replaces_the_old_balls(world) -> None:
    q, rb = np.array(Q_HOME), 0.03
    world.set_q(q)
    near, _ = near_ball(OFFSET, RADIUS, q, 0.01, rb)
    far, _ = near_ball(OFFSET, RADIUS, q, 0.08, rb, tilt=-0.5)
    world.set_obstacles((ball(near, rb), ball(near, rb)))
    assert pb.getNumBodies(physicsClientId=world.client) == 3
    world.set_obstacles((ball(far, rb),))
    assert pb.getNumBodies(physicsClientId=world.client) == 2
    assert len(world.balls) == 1
    assert world.link_distance()[0] == pytest.approx(0.08, abs=1e-6)


def test_balls_are_static_spheres_of_their_radius(world) -> None:
    world.set_obstacles((ball([1.0, 2.0, 3.0], 0.07),))
    (body,) = world.balls
    assert pb.getDynamicsInfo(body, -1, physicsClientId=world.client)[0] == 0.0
    (shape,) = pb.getCollisionShapeData(body, -1, physicsClientId=world.client)
    assert shape[2] == pb.GEOM_SPHERE and shape[3][0] == pytest.approx(0.07)
    pos, _ = pb.getBasePositionAndOrientation(body, physicsClientId=world.client)
    np.testing.assert_allclose(pos, [1.0, 2.0, 3.0], atol=1e-12)


def test_moving_a_ball_changes_the_distance_by_the_move(world) -> None:
    q, rb = np.array(Q_HOME), 0.04
    world.set_q(q)
    c, surface = near_ball(OFFSET, RADIUS, q, 0.05, rb)
    world.set_obstacles((ball(c, rb),))
    _, e, _ = cap(OFFSET, RADIUS, q)
    d_dir = unit(c - e)
    world.move_obstacles((ball(c - 0.03 * d_dir, rb),))
    d, link, point = world.closest()
    assert d == pytest.approx(0.02, abs=1e-6) and link == TOOL_LINK
    np.testing.assert_allclose(point, surface, atol=1e-6)
    (body,) = world.balls
    pos, quat = pb.getBasePositionAndOrientation(body, physicsClientId=world.client)
    np.testing.assert_allclose(pos, c - 0.03 * d_dir, atol=1e-12)
    np.testing.assert_allclose(quat, [0, 0, 0, 1], atol=1e-12)


def test_move_obstacles_needs_one_ball_per_sphere(world) -> None:
    world.set_obstacles((ball([1.0, 1.0, 1.0], 0.05),))
    with pytest.raises(ValueError):
        world.move_obstacles((ball([1.0, 1.0, 1.0], 0.05), ball([2.0, 1.0, 1.0], 0.05)))
    with pytest.raises(ValueError):
        world.move_obstacles(())


def test_the_arm_moves_with_set_q_in_the_distance(world) -> None:
    """The same ball: near the tool at one q, out of range at another."""
    q, rb = np.array(Q_HOME), 0.04
    world.set_q(q)
    c, _ = near_ball(OFFSET, RADIUS, q, 0.03, rb)
    world.set_obstacles((ball(c, rb),))
    assert world.link_distance()[0] == pytest.approx(0.03, abs=1e-6)
    world.set_q(q + np.array([1.5, 0, 0, 0, 0, 0, 0]))
    assert world.link_distance() == (0.3, -2)


# --- names, closing -----------------------------------------------------------------------


def test_link_names(world) -> None:
    assert world.link_name(-2) is None
    assert world.link_name(-1) == "lbr_iiwa_link_0"
    assert world.link_name(0) == "lbr_iiwa_link_1"
    assert world.link_name(6) == "lbr_iiwa_link_7"
    assert world.link_name(TOOL_LINK) == "vlink_tool"


def test_close_disconnects_and_is_safe_twice() -> None:
    w = SimWorld()
    client = w.client
    assert pb.isConnected(client)
    assert w.balls == [] and w.closest() == (0.3, -2, None)
    w.close()
    assert not pb.isConnected(client)
    assert w.client is None
    w.close()
    assert w.client is None


def test_the_context_manager_closes_the_world() -> None:
    with SimWorld() as w:
        assert isinstance(w, SimWorld)
        client = w.client
        assert pb.isConnected(client)
    assert not pb.isConnected(client)
    assert w.client is None
