"""The paper's workspace in pybullet (Fig. 7), and the randomised ball scenes drawn in it.

Static geometry (:func:`build_workspace`: floor, pedestal, table, the iiwa) is separate from
randomisation (:func:`randomize_appearance`, :func:`randomize_scene`), so the controller's
simulation builds the same workspace and adds its own balls with :func:`add_ball`.
Constants come from :mod:`vlink.data.workspace`; world frame = robot base, z up, metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pybullet_data

from vlink.data import workspace as ws
from vlink.data._bullet import p
from vlink.data.config import SynthConfig
from vlink.data.mesh import ball_mesh_file
from vlink.data.render import BulletClient, Light
from vlink.data.textures import texture_files

#: Nominal colours of the static bodies (RGBA).
FLOOR_RGBA = (0.55, 0.55, 0.55, 1.0)
TABLE_RGBA = (0.62, 0.45, 0.30, 1.0)
PEDESTAL_RGBA = (0.25, 0.25, 0.27, 1.0)
_PARKED = (0.0, 0.0, -50.0)  # where the placement probe waits, far out of every view


@dataclass
class Workspace:
    """Body unique ids of the static workspace, and the arm's movable joints."""

    client: BulletClient
    floor: int
    pedestal: int
    table: int
    table_legs: list[int]
    robot: int
    arm_joints: list[int]
    joint_limits: np.ndarray  # (7, 2) [rad]
    textures: list[int] = field(default_factory=list)
    probe: int = -1  # collision-only point body for placement tests (parked far below)

    @property
    def static_ids(self) -> list[int]:
        return [self.floor, self.pedestal, self.table, *self.table_legs, self.robot]


def _box(client: int, half: tuple[float, ...], pos: tuple[float, ...], rgba, quat=(0, 0, 0, 1)):
    vs = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=client)
    cs = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client)
    return p.createMultiBody(
        0, cs, vs, basePosition=pos, baseOrientation=quat, physicsClientId=client
    )


def build_workspace(
    client: BulletClient, rng: np.random.Generator | None = None, cfg: SynthConfig | None = None
) -> Workspace:
    """Floor, pedestal, table (with legs) and the iiwa at the world origin.

    With ``rng`` (and ``cfg``), colours, textures and the arm's pose are randomised once
    (:func:`randomize_appearance`); without, the nominal look and the arm at home (q = 0).
    """
    client.make_current()
    c = client.id
    t = ws.TABLE
    # 6 m x 6 m: all the floor within the Kinect's 4.5 m range (a larger floor costs the EGL
    # renderer ~10 ms a frame in its shadow pass, whatever the image size)
    floor = _box(c, (3.0, 3.0, 0.01), (0.0, 0.0, ws.FLOOR_Z - 0.01), FLOOR_RGBA)
    ph = ws.PEDESTAL_HALF_EXTENTS
    pedestal = _box(c, ph, (0.0, 0.0, -ph[2]), PEDESTAL_RGBA)
    half = ((t.x_range[1] - t.x_range[0]) / 2, (t.y_range[1] - t.y_range[0]) / 2, t.thickness / 2)
    ctr = t.center_top
    table = _box(c, half, (ctr[0], ctr[1], t.top_z - t.thickness / 2), TABLE_RGBA)
    leg_h = (t.top_z - t.thickness - ws.FLOOR_Z) / 2
    legs = [
        _box(c, (0.025, 0.025, leg_h), (x, y, ws.FLOOR_Z + leg_h), TABLE_RGBA)
        for x in (t.x_range[0] + 0.05, t.x_range[1] - 0.05)
        for y in (t.y_range[0] + 0.05, t.y_range[1] - 0.05)
    ]
    p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=c)
    robot = p.loadURDF(
        "kuka_iiwa/model.urdf", ws.ROBOT_BASE_XYZ, useFixedBase=True, physicsClientId=c
    )
    joints = [
        j
        for j in range(p.getNumJoints(robot, physicsClientId=c))
        if p.getJointInfo(robot, j, physicsClientId=c)[2] == p.JOINT_REVOLUTE
    ]
    limits = np.array([p.getJointInfo(robot, j, physicsClientId=c)[8:10] for j in joints])
    out = Workspace(client, floor, pedestal, table, legs, robot, joints, limits)
    out.textures = [p.loadTexture(str(f), physicsClientId=c) for f in texture_files()]
    probe_shape = p.createCollisionShape(p.GEOM_SPHERE, radius=1e-4, physicsClientId=c)
    out.probe = p.createMultiBody(0, probe_shape, -1, basePosition=_PARKED, physicsClientId=c)
    if rng is not None:
        randomize_appearance(out, rng, cfg or SynthConfig())
    return out


def set_arm(wsp: Workspace, q: np.ndarray) -> None:
    """Put the arm at joint angles ``q`` (7,) [rad] (kinematic reset, no dynamics)."""
    for j, qj in zip(wsp.arm_joints, q, strict=True):
        p.resetJointState(wsp.robot, j, float(qj), physicsClientId=wsp.client.id)


def randomize_appearance(wsp: Workspace, rng: np.random.Generator, cfg: SynthConfig) -> None:
    """Random colours and textures of floor, table and pedestal; random arm configuration."""
    wsp.client.make_current()
    c = wsp.client.id
    a = cfg.appearance
    for body in (wsp.floor, wsp.table):
        rgba = [*np.clip(rng.uniform(0.15, 1.0, 3), 0, 1), 1.0]
        tex = 0
        if rng.random() < a.texture_prob and len(wsp.textures) > 1:
            tex = int(rng.integers(1, len(wsp.textures)))
        p.changeVisualShape(body, -1, rgbaColor=rgba, physicsClientId=c)
        if wsp.textures:
            p.changeVisualShape(body, -1, textureUniqueId=wsp.textures[tex], physicsClientId=c)
        if body == wsp.table:
            for leg in wsp.table_legs:
                p.changeVisualShape(leg, -1, rgbaColor=rgba, physicsClientId=c)
    grey = float(rng.uniform(0.1, 0.5))
    p.changeVisualShape(wsp.pedestal, -1, rgbaColor=[grey, grey, grey, 1.0], physicsClientId=c)
    # the arm: light grey to white links (an iiwa), sometimes the URDF's blue; orange accents
    shell = rng.uniform(0.55, 0.95) * rng.uniform(0.92, 1.0, 3)
    if rng.random() < 0.25:
        shell = np.array([0.5, 0.7, 1.0]) * rng.uniform(0.8, 1.0)
    accent = np.array([1.0, 0.42, 0.04]) * rng.uniform(0.8, 1.0)
    for link in range(-1, len(wsp.arm_joints)):
        rgb = accent if link in (1, 3, 5) and rng.random() < 0.5 else shell
        p.changeVisualShape(wsp.robot, link, rgbaColor=[*rgb, 1.0], physicsClientId=c)
    q = np.zeros(len(wsp.arm_joints))
    if cfg.arm.randomize:
        for _ in range(20):
            q = rng.uniform(wsp.joint_limits[:, 0], wsp.joint_limits[:, 1]) * cfg.arm.range_fraction
            set_arm(wsp, q)
            if not _arm_hits_table(wsp):
                break
        else:
            q = np.zeros(len(wsp.arm_joints))
    set_arm(wsp, q)


def _arm_hits_table(wsp: Workspace) -> bool:
    c = wsp.client.id
    p.performCollisionDetection(physicsClientId=c)
    for other in (wsp.table, wsp.floor):
        if p.getClosestPoints(wsp.robot, other, 0.01, physicsClientId=c):
            return True
    return any(
        pt[3] > 1  # links above the base may not touch the pedestal
        for pt in p.getClosestPoints(wsp.robot, wsp.pedestal, 0.0, physicsClientId=c)
    )


def add_ball(
    client: BulletClient,
    center_world: np.ndarray,
    radius: float,
    rgba: tuple[float, float, float, float] | list[float],
    subdivisions: int = 4,
) -> int:
    """A static ball: fine icosphere visual (:mod:`vlink.data.mesh`), exact sphere collision.

    Args:
        center_world: (3,) centre [m]; radius: [m]; rgba: colour, components in [0, 1].
        subdivisions: icosphere level (``20 * 4**s`` faces). The EGL renderer keeps one mesh
            per distinct (radius, level) for the life of the client, so draw radii from a
            small set (synthesis rounds them to ``balls.radius_step``).

    Returns:
        the ball's body unique id.
    """
    client.make_current()
    c = client.id
    vs = p.createVisualShape(
        p.GEOM_MESH,
        fileName=str(ball_mesh_file(radius, subdivisions)),
        meshScale=[radius] * 3,
        rgbaColor=list(rgba),
        specularColor=[0.3, 0.3, 0.3],
        physicsClientId=c,
    )
    cs = p.createCollisionShape(p.GEOM_SPHERE, radius=radius, physicsClientId=c)
    pos = [float(x) for x in np.asarray(center_world, dtype=np.float64)]
    return p.createMultiBody(0, cs, vs, basePosition=pos, physicsClientId=c)


@dataclass
class BallSpec:
    """One ball of a scene: its class (0-based), centre [m], radius [m] and body id."""

    class_id: int
    center_world: np.ndarray
    radius: float
    body: int


@dataclass
class Scene:
    """A randomised frame: balls, distractor bodies, camera pose and light."""

    balls: list[BallSpec]
    distractors: list[int]
    T_world_cam: np.ndarray
    light: Light

    def clear(self, client: BulletClient) -> None:
        """Remove this frame's balls and distractors from the world."""
        client.make_current()
        for b in [*(b.body for b in self.balls), *self.distractors]:
            p.removeBody(b, physicsClientId=client.id)


def random_camera_pose(rng: np.random.Generator, cfg: SynthConfig) -> np.ndarray:
    """``T_world_cam`` (4, 4) jittered round the nominal Kinect mount (uniform in balls)."""
    j = cfg.camera_pose
    eye = np.asarray(ws.KINECT_EYE) + _in_ball(rng) * j.eye_jitter_m
    target = np.asarray(ws.KINECT_TARGET) + _in_ball(rng) * j.target_jitter_m
    T = ws.look_at(eye, target)
    roll = np.deg2rad(rng.uniform(-1, 1) * j.roll_jitter_deg)
    cr, sr = np.cos(roll), np.sin(roll)
    Rz = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1.0]])
    T[:3, :3] = T[:3, :3] @ Rz
    return T


def _in_ball(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v) * rng.random() ** (1 / 3)


def random_light(rng: np.random.Generator, cfg: SynthConfig) -> Light:
    a = cfg.appearance
    d = rng.normal(size=3)
    d[2] = abs(d[2]) + 0.5
    s = rng.uniform(a.light_strength_min, a.light_strength_max)
    tint = rng.uniform(0.85, 1.0, 3)
    return Light(
        direction=tuple(float(x) for x in d / np.linalg.norm(d)),
        color=tuple(float(x) for x in np.clip(s * tint, 0, 2)),
        distance=float(rng.uniform(2.0, 6.0)),
        ambient=float(rng.uniform(a.ambient_min, a.ambient_max)),
        diffuse=float(rng.uniform(0.3, 0.7)),
        specular=float(rng.uniform(0.0, 0.4)),
        shadow=bool(rng.random() < a.shadow_prob),
    )


def randomize_scene(wsp: Workspace, rng: np.random.Generator, cfg: SynthConfig) -> Scene:
    """Draw one frame's scene: appearance, arm pose, balls, distractors, camera and light.

    Balls: count uniform in ``[count_min, count_max]``, class uniform, radius uniform in
    ``[radius_min, radius_max]`` rounded to ``radius_step``; on the table top or (with
    probability ``in_air_fraction``) in the air within ``reach_m`` of the shoulder, never
    intersecting the arm, the table, each other or a distractor.
    """
    wsp.client.make_current()
    randomize_appearance(wsp, rng, cfg)
    distractors = _add_distractors(wsp, rng, cfg)
    balls: list[BallSpec] = []
    b = cfg.balls
    for _ in range(int(rng.integers(b.count_min, b.count_max + 1))):
        cls = int(rng.integers(len(cfg.classes)))
        r = float(rng.uniform(b.radius_min, b.radius_max))
        r = min(b.radius_max, max(b.radius_min, round(r / b.radius_step) * b.radius_step))
        rgb = np.clip(np.asarray(cfg.classes[cls].rgb) + rng.normal(0, b.color_jitter, 3), 0, 1)
        for _try in range(30):
            ctr, on_table = _ball_position(rng, r, cfg)
            if any(np.linalg.norm(ctr - o.center_world) < r + o.radius + 0.005 for o in balls):
                continue
            # a table ball rests 0.1 mm above the table, inside the probe's 2 mm margin: it is
            # not tested against the table (that test had refused every table position)
            near = [wsp.robot, wsp.pedestal, *distractors, *([] if on_table else [wsp.table])]
            if _probe_touches(wsp, ctr, r, near):
                continue
            body = add_ball(wsp.client, ctr, r, [*rgb, 1.0], b.mesh_subdivisions)
            balls.append(BallSpec(cls, ctr, r, body))
            break
    return Scene(balls, distractors, random_camera_pose(rng, cfg), random_light(rng, cfg))


def _ball_position(rng: np.random.Generator, r: float, cfg: SynthConfig) -> tuple[np.ndarray, bool]:
    """A candidate centre of a ball of radius ``r``, and whether it rests on the table."""
    t = ws.TABLE
    if rng.random() < cfg.balls.in_air_fraction:
        shoulder = np.array([0.0, 0.0, 0.36])
        for _ in range(100):
            ctr = shoulder + _in_ball(rng) * cfg.balls.reach_m
            if ctr[2] > t.top_z + r + 0.02 and ctr[0] > -0.1:
                return ctr, False
    x = rng.uniform(t.x_range[0] + r, t.x_range[1] - r)
    y = rng.uniform(t.y_range[0] + r, t.y_range[1] - r)
    return np.array([x, y, t.top_z + r + 1e-4]), True


def _probe_touches(wsp: Workspace, center: np.ndarray, radius: float, others: list[int]) -> bool:
    """Whether a ball at ``center`` would come within 2 mm of a body (tested with a point probe,
    so no ball body is made for rejected positions)."""
    c = wsp.client.id
    p.resetBasePositionAndOrientation(wsp.probe, [float(x) for x in center], [0, 0, 0, 1],
                                      physicsClientId=c)  # fmt: skip
    try:
        return any(
            p.getClosestPoints(wsp.probe, o, radius + 0.002, physicsClientId=c) for o in others
        )
    finally:
        p.resetBasePositionAndOrientation(wsp.probe, _PARKED, [0, 0, 0, 1], physicsClientId=c)


def _touches(wsp: Workspace, body: int, others: list[int]) -> bool:
    c = wsp.client.id
    return any(p.getClosestPoints(body, o, 0.002, physicsClientId=c) for o in others)


def _add_distractors(wsp: Workspace, rng: np.random.Generator, cfg: SynthConfig) -> list[int]:
    """Boxes and cylinders on the table; some in ball colours (hard negatives)."""
    d = cfg.distractors
    c = wsp.client.id
    t = ws.TABLE
    out: list[int] = []
    for _ in range(int(rng.integers(d.count_min, d.count_max + 1))):
        if rng.random() < d.ball_colored_fraction:
            rgb = np.asarray(cfg.classes[int(rng.integers(len(cfg.classes)))].rgb)
        else:
            rgb = rng.uniform(0, 1, 3)
        rgba = [*np.clip(rgb, 0, 1), 1.0]
        size = rng.uniform(d.size_min, d.size_max, 3)
        x = rng.uniform(t.x_range[0] + 0.1, t.x_range[1] - 0.1)
        y = rng.uniform(t.y_range[0] + 0.1, t.y_range[1] - 0.1)
        yaw = rng.uniform(0, np.pi)
        quat = p.getQuaternionFromEuler([0, 0, yaw])
        if rng.random() < 0.5:
            half = tuple(float(s) / 2 for s in size)
            pos = (x, y, t.top_z + half[2] + 5e-4)
            body = _box(c, half, pos, rgba, quat)
        else:
            rad, h = float(size[0]) / 2, float(size[2])
            vs = p.createVisualShape(
                p.GEOM_CYLINDER, radius=rad, length=h, rgbaColor=rgba, physicsClientId=c
            )
            cs = p.createCollisionShape(p.GEOM_CYLINDER, radius=rad, height=h, physicsClientId=c)
            pos = (x, y, t.top_z + h / 2 + 5e-4)
            body = p.createMultiBody(0, cs, vs, basePosition=pos, baseOrientation=quat,
                                     physicsClientId=c)  # fmt: skip
        if _touches(wsp, body, [wsp.robot, *out]):
            p.removeBody(body, physicsClientId=c)
            continue
        out.append(body)
    return out
