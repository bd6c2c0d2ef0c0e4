"""Every registered part of every kind, built from its config and exercised.

One parametrised test per kind; each walks its registry (the one list the kind's factory
reads), so a part that is registered but broken, or whose options lack a rule, fails here.
"""

from __future__ import annotations

from typing import get_args

import numpy as np
import pytest

from vlink.errors import InputError
from vlink.geometry import intrinsics
from vlink.localizer import localize_ex, make_options
from vlink.localizer.analytic import render_depth, sphere_box
from vlink.localizer.method import LocalisationMethod, problems
from vlink.localizer.options import MethodOptions, Positive
from vlink.localizer.registry import METHODS, REGISTERED, MethodName

# -- localisation methods ------------------------------------------------------------------
K_SMALL = intrinsics(120.0, 120.0, 63.5, 47.5)
SHAPE_SMALL = (96, 128)
BALL_C, BALL_R = np.array([0.03, -0.02, 0.9]), 0.06  # camera frame [m]

#: (3-D error bound [m], signed along-ray offset expected [m]) of each built-in method on
#: the noise-free ball: the naive methods sit in front of the centre (the paper's
#: section 3.2: the K-means centroid about 2r/3, the box centre's depth r), their bias
#: corrections and the sphere fit on it.
EXPECTED = {
    "sphere": (1e-4, 0.0),
    "kmeans": (0.2 * BALL_R, -2 / 3 * BALL_R),
    "kmeans+bc": (0.1 * BALL_R, 0.0),
    "bbox_center": (0.1 * BALL_R, -BALL_R),
    "bbox_center+bc": (0.1 * BALL_R, 0.0),
}
#: options that suit the noise-free render (the sphere fit models Kinect noise by default)
CONFIG = {"sphere": {"lateral_sigma_px": 0.0}}


@pytest.fixture(scope="module")
def ball():
    plane = (np.array([0.0, 0.0, 1.0]), 1.4)  # a wall 0.5 m behind the ball
    depth = render_depth(K_SMALL, SHAPE_SMALL, [(BALL_C, BALL_R)], plane)
    return depth, sphere_box(K_SMALL, SHAPE_SMALL, BALL_C, BALL_R)


@pytest.mark.parametrize("method", REGISTERED, ids=lambda m: m.name)
def test_localisation_method(method: LocalisationMethod, ball):
    """Registered completely, built from its config, and it finds the analytic ball."""
    assert problems(method) == [], problems(method)
    assert method.name in METHODS and method.name in get_args(MethodName)
    cfg = CONFIG.get(method.name, {})
    opts = make_options(method.name, cfg)
    assert isinstance(opts, method.options) and opts.model_config["frozen"]
    for name, value in method.preset.items():
        assert getattr(opts, name) == value
        with pytest.raises(InputError, match="unknown option"):
            make_options(method.name, {name: value})
    # every default, given back as config, is the default options again
    assert make_options(method.name, {n: getattr(opts, n) for n in method.option_names}) == opts
    depth, box = ball
    res = localize_ex(depth, box, K_SMALL, method.name, options=opts)
    assert res.ok, res.reason
    assert res.estimate.method == method.name
    err = res.estimate.center - BALL_C
    bound, along = EXPECTED[method.name]
    ray = BALL_C / np.linalg.norm(BALL_C)
    assert np.linalg.norm(err - along * ray) < bound, (err, along)
    # the same from keyword options
    kw = localize_ex(depth, box, K_SMALL, method.name, **cfg).estimate
    assert np.array_equal(kw.center, res.estimate.center)


def test_every_registered_method_has_an_expected_result():
    assert set(EXPECTED) == set(METHODS) and len(METHODS) == len(set(METHODS))


def test_a_method_without_rules_is_refused_by_the_registry_check():
    class Bare(MethodOptions):
        radius: float = 0.05  # no rule
        share: Positive = 0.0  # a default its rule refuses

    def run(depth, box, K):
        raise AssertionError

    found = problems(LocalisationMethod("bare one", Bare, run, preset={"nope": 1}))
    assert any("name 'bare one'" in p for p in found)
    assert any("option radius has no rule" in p for p in found)
    assert any("option share's default fails its rule" in p for p in found)
    assert any("preset nope is no option" in p for p in found)
    assert any("run must take (depth, box, K, options), takes 3" in p for p in found)


def test_the_perception_config_chooses_among_the_registered_methods():
    from vlink.runtime.config import Method

    assert get_args(Method) == METHODS


# -- robots, operators, perceptions (study/registry.py) -------------------------------------
def _study_parts():
    from vlink.controller.kinematics import ArmModel
    from vlink.study.config import TeleopConfig
    from vlink.study.scene import R_TOOL_DOWN

    cfg = TeleopConfig(plot=False)
    arm = ArmModel(cfg.arm.tool_offset, tool_radius=cfg.arm.tool_radius_m)
    return cfg, arm, arm.solve_ik(np.array([0.55, -0.25, 0.45]), R_TOOL_DOWN)


def _study_registry(kind: str):
    from vlink.study import registry

    return getattr(registry, kind)


@pytest.mark.parametrize("name", _study_registry("ROBOTS").names())
def test_robot(name):
    from vlink.controller.protocols import Robot
    from vlink.study.registry import ROBOTS

    _, arm, q0 = _study_parts()
    robot = ROBOTS.make(ROBOTS.parse({"type": name}), arm, q0)
    assert isinstance(robot, Robot)
    robot.connect()
    assert robot.connected
    np.testing.assert_array_equal(robot.read().q, q0)
    qdot = np.full(7, 0.1)
    for _ in range(10):
        robot.command_velocity(qdot, 0.002)
    moved = robot.read().q - q0
    assert np.all(moved > 0) and np.all(moved <= 10 * 0.1 * 0.002 + 1e-12)
    robot.stop()
    assert not np.any(robot.read().qdot)
    robot.close()


@pytest.mark.parametrize("name", _study_registry("OPERATORS").names())
def test_operator(name):
    from vlink.controller.protocols import MasterReading, Operator
    from vlink.study.registry import OPERATORS
    from vlink.study.scene import sample_scene

    cfg, _, _ = _study_parts()
    scene = sample_scene(cfg.scene, np.random.default_rng(0))
    op = OPERATORS.make(OPERATORS.parse(name), cfg.operator, scene.goal, np.random.default_rng(1),
                        scene.obstacles, cfg.arm.tool_radius_m)  # fmt: skip
    assert isinstance(op, Operator)
    op.connect()
    p = scene.start.copy()
    for k in range(200):  # 0.4 s of a tool that follows the operator exactly
        op.observe(k * 0.002, p)
        reading = op.read(k * 0.002)
        assert isinstance(reading, MasterReading) and reading.twist.shape == (6,)
        p = p + reading.twist[:3] * 0.002
    # the operator heads for the goal
    assert np.linalg.norm(scene.goal - p) < np.linalg.norm(scene.goal - scene.start) - 0.01


@pytest.mark.parametrize("name", _study_registry("PERCEPTIONS").names())
def test_perception(name):
    from vlink.controller.perception import ObstaclePerception, WorldState
    from vlink.study.registry import PERCEPTIONS
    from vlink.study.scene import sample_scene

    cfg, _, q0 = _study_parts()
    perc = PERCEPTIONS.make(PERCEPTIONS.parse(name), cfg.perception, np.random.default_rng(0))
    assert isinstance(perc, ObstaclePerception)
    scene = sample_scene(cfg.scene, np.random.default_rng(4))
    perc.reset()
    ests = []
    for k in range(60):  # 0.12 s: past the oracle's first tick and the detector's latency
        ests = perc.estimates(k * 0.002, WorldState(k * 0.002, q0, scene.obstacles))
    assert ests, f"{name} gave no estimate of the ball in view"
    err = min(np.linalg.norm(e.center_world - scene.obstacles[0].center_world) for e in ests)
    assert err < (1e-12 if name == "oracle" else 0.05)
    if hasattr(perc, "close"):
        perc.close()


# -- master devices (teleop/devices) --------------------------------------------------------
def _device_names():
    from vlink.teleop.devices import DEVICES

    return DEVICES.names()


@pytest.mark.parametrize("name", _device_names())
def test_master_device_is_built_from_its_config_and_refuses_when_absent(name):
    """Every device builds from its default config and satisfies MasterDevice; a device
    whose hardware or vendor library is absent says so in one DeviceError line on connect
    (the browser devices connect once a tab drives them: tests/test_teleop_*.py)."""
    from vlink.controller.protocols import DeviceError, MasterDevice
    from vlink.teleop.devices import DEVICES, make_master_device

    dev = make_master_device(DEVICES.config_class(name)())
    assert isinstance(dev, MasterDevice)
    if name in ("spacemouse", "forcedimension"):
        with pytest.raises(DeviceError) as e:
            dev.connect()
        assert "\n" not in str(e.value) and name.replace("forcedimension", "force") in str(
            e.value
        ).lower().replace(" ", "")
