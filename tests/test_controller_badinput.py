"""Bad input, each with a defined behaviour and none crashing or colliding: NaN, infinite
and out-of-range master commands; an obstacle inside the threshold at the start; an
obstacle out of reach; a goal inside the obstacle's sphere; malformed API arguments and
config values; the detector perception before the runtime stage provides it."""

from __future__ import annotations

import numpy as np
import pytest

from vlink.config import load_config
from vlink.controller.kinematics import ArmModel
from vlink.controller.perception import ObstacleEstimate
from vlink.controller.protocols import MasterReading
from vlink.controller.shared import SharedController
from vlink.errors import ConfigError
from vlink.study.config import TeleopConfig
from vlink.study.episode import run_episode
from vlink.study.operators import SimulatedOperator
from vlink.study.perception import OraclePerception, make_perception
from vlink.study.scene import custom_scene
from vlink.study.sim import SimWorld

CFG = TeleopConfig(episode={"time_limit_s": 8.0})
START = np.array(CFG.scene.start)
GOAL = np.array(CFG.scene.goals["yellow_ball"])


@pytest.fixture(scope="module")
def world():
    w = SimWorld(CFG.arm.tool_offset, CFG.arm.tool_radius_m)
    yield w
    w.close()


@pytest.fixture(scope="module")
def arm() -> ArmModel:
    return ArmModel(CFG.arm.tool_offset)


def episode(world, arm, scene, master=None, cfg=CFG):
    rng = np.random.default_rng(0)
    perc = OraclePerception(0.0, 0.0, 30.0, np.random.default_rng(1))
    return run_episode(cfg, scene, "direct", True, perc, "oracle", rng, world, arm, master=master)


class CorruptingMaster(SimulatedOperator):
    """A direct operator whose device glitches once, at tick ``at``: NaN, inf or 73 m/s."""

    def __init__(self, *args, glitch: str, at: int = 300, **kw) -> None:
        super().__init__(*args, **kw)
        self.glitch, self.at = glitch, at

    def read(self, t: float) -> MasterReading:
        x = super().read(t).twist
        if round(t * 500) == self.at:
            x[:3] = {"nan": [np.nan, 0, 0], "inf": [0, np.inf, 0], "fast": [50.0, -50.0, 20.0]}[
                self.glitch
            ]
        return MasterReading(x)


@pytest.mark.parametrize(("glitch", "why"), [("nan", "non-finite"), ("inf", "non-finite"),
                                             ("fast", "|v| = 73.5 m/s")])  # fmt: skip
def test_a_nan_inf_or_absurd_master_sample_stops_the_arm(world, arm, glitch, why) -> None:
    """A device that sends garbage ends the episode with the arm stopped at that tick."""
    mid = 0.5 * (START + GOAL)
    scene = custom_scene(START, GOAL, [(mid, 0.06)])
    master = CorruptingMaster("direct", GOAL, CFG.operator, np.random.default_rng(0),
                              scene.obstacles, glitch=glitch)  # fmt: skip
    r = episode(world, arm, scene, master)
    assert r.outcome == "stopped" and not r.collided and r.min_link_obstacle_m > 0.02
    assert r.notes[-1].startswith("the arm was stopped: bad twist: ") and why in r.notes[-1]
    assert r.max_speed_ratio <= 1.0 + 1e-12


def test_bad_commands_at_the_api() -> None:
    arm = ArmModel()
    ctl = SharedController(arm)
    q = arm.q_home
    ctl.reset(q)
    assert ctl.step(q, [np.nan] * 6, 0.0, [], 0.002).command_status == "rejected"
    res = ctl.step(q, [np.inf, 0, 0, 0, 0, 0], 0.0, [], 0.002)
    assert res.command_status == "rejected"
    np.testing.assert_allclose(res.qdot, 0.0, atol=1e-9)
    res = ctl.step(q, [9.0, 0, 0, 0, 0, 0], 0.0, [], 0.002)
    assert res.command_status == "clipped"
    assert np.linalg.norm(res.twist[:3]) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="shape"):
        ctl.step(q, [1.0, 2.0], 0.0, [], 0.002)
    with pytest.raises(ValueError, match="finite joint angles"):
        ctl.step(q[:6], [0.0] * 6, 0.0, [], 0.002)
    with pytest.raises(ValueError, match="finite joint angles"):
        ctl.step(np.full(7, np.nan), [0.0] * 6, 0.0, [], 0.002)
    bad = ObstacleEstimate(np.array([np.nan, 0.0, 0.0]), 0.05, 0.0)
    assert ctl.step(q, [0.01, 0, 0], 0.0, [bad], 0.002).mode == "free"  # ignored


def test_obstacle_inside_the_threshold_at_start(world, arm) -> None:
    c = START + 0.12 * (GOAL - START) / np.linalg.norm(GOAL - START)  # 12 cm ahead, r 4 cm
    scene = custom_scene(START, GOAL, [(c, 0.04)])
    r = episode(world, arm, scene)
    assert any("start inside" in n for n in r.notes)
    assert not r.collided and r.min_link_obstacle_m > 0.0
    assert r.success


def test_a_far_second_ball_does_not_count_in_the_distance_kept_while_active(world, arm) -> None:
    mid = 0.5 * (START + GOAL)
    one = episode(world, arm, custom_scene(START, GOAL, [(mid, 0.06)]))
    far = np.array([0.2, 0.5, 0.45])  # out of the tool's way, 0.6 m from it
    two = episode(world, arm, custom_scene(START, GOAL, [(mid, 0.06), (far, 0.05)]))
    assert one.active_time_s > 0 and two.active_time_s > 0
    # the tool held at d from the ball it slides round; the far ball, 0.6 m off, used to
    # count as a deviation of about 1.1 m
    assert one.active_distance_dev_mm < 1.0 and two.active_distance_dev_mm < 1.0


def test_obstacle_out_of_reach(world, arm) -> None:
    scene = custom_scene(START, GOAL, [(np.array([2.5, 0.0, 0.45]), 0.08)])
    r = episode(world, arm, scene)
    assert r.success and not r.collided and r.active_time_s == 0.0


def test_goal_inside_the_obstacle_sphere(world, arm) -> None:
    c = GOAL + np.array([0.0, 0.0, -0.12])  # goal 12 cm above a 6 cm ball: inside d
    cfg = TeleopConfig(episode={"time_limit_s": 6.0})
    r = episode(world, arm, custom_scene(START, GOAL, [(c, 0.06)]), cfg=cfg)
    assert any("unreachable" in n for n in r.notes)
    assert r.outcome == "timeout" and not r.success and not r.collided
    assert r.min_tool_obstacle_m > cfg.controller.threshold_m - 0.003


def test_config_errors_name_the_key() -> None:
    with pytest.raises(ConfigError, match=r"controller\.threshold_m"):
        load_config(TeleopConfig, None, ["controller.threshold_m=-1"])
    with pytest.raises(ConfigError, match=r"controller\.stale_policy"):
        load_config(TeleopConfig, None, ["controller.stale_policy=maybe"])
    with pytest.raises(ConfigError, match=r"scene\.obstacle_radius_m"):
        load_config(TeleopConfig, None, ["scene.obstacle_radius_m=[0.08, 0.04]"])
    with pytest.raises(ConfigError, match="unknown key"):
        load_config(TeleopConfig, None, ["controller.treshold_m=0.2"])
    with pytest.raises(ValueError, match="oracle needs"):
        OraclePerception(-1.0, 0.0, 30.0, np.random.default_rng(0))


@pytest.mark.parametrize(
    ("override", "says"),
    [
        ("arm.tool_offset=[.nan, 0, 0]", r"arm\.tool_offset\.0: Input should be a finite number"),
        ("controller.bias_direction=[.nan, 1, 0]", r"controller\.bias_direction\.0: .* finite"),
        ("scene.goals={g: [.inf, 0, 0.45]}", r"scene\.goals\.g\.0: .* finite"),
        ("scene.obstacle_radius_m=[0, 0]", r"scene\.obstacle_radius_m: .* must be > 0 m"),
        ("operators=[]", r"operators: .* at least 1 item"),
        ("avoidance=[]", r"avoidance: .* at least 1 item"),
        # a condition given twice had run twice, counted as one of twice the episodes
        ("avoidance=[true, true]", r"avoidance: names a condition twice \(got \[True, True\]"),
        ("operators=[direct, careful, direct]", r"operators: names a condition twice"),
        # d under the ball's radius plus the tool's: every episode had hit the ball; and
        # the whole-arm margin on top, where the chain would fight the protection
        (
            "controller.threshold_m=0.1",
            r"threshold_m=0\.1 m must exceed .* \(0\.08 \+ 0\.025 \+ 0\.02 m\)",
        ),
        ("controller.threshold_m=0.12", r"threshold_m=0\.12 m must exceed .*whole_arm\.margin_m"),
    ],
)
def test_values_that_would_fail_mid_run_are_refused_with_the_key(override, says) -> None:
    with pytest.raises(ConfigError, match=says):
        load_config(TeleopConfig, None, [override])


@pytest.mark.parametrize(
    ("override", "says"),
    [
        (
            "scene.start=[2.0, 0, 0.45]",
            r"scene\.start=\[2\.0, 0\.0, 0\.45\] is out of the arm's reach",
        ),
        ("arm.tool_offset=[0, 0, 1e6]", r"arm\.tool_offset=\[0\.0, 0\.0, 1000000\.0\]"),
        (  # its episodes had run to the time limit, reported as failures
            "scene.goals={red_ball: [0.5, 0.2, 0.45], far: [1.5, 0.2, 0.45]}",
            r"scene\.goals\.far=\[1\.5, 0\.2, 0\.45\] is out of the arm's reach",
        ),
        # such episodes had started in the ball, counted as collisions of the controller
        ("scene.obstacle_along=[0.05, 0.6]", r"obstacle_along=\[0\.05, 0\.6\].* at the start"),
        ("scene.obstacle_along=[0.4, 0.95]", r"can touch the tool at goal red_ball"),
    ],
)
def test_an_unreachable_start_or_goal_is_refused_before_any_work(tmp_path, override, says):
    from vlink.study.study import run_study

    cfg = load_config(TeleopConfig, None, [override, "episodes=1", "workers=1"])
    with pytest.raises(ConfigError, match=says):
        run_study(cfg, [], tmp_path / "out", "test", show_progress=False)
    assert not (tmp_path / "out").exists()  # nothing written


def test_an_unknown_perception_is_one_line() -> None:
    with pytest.raises(ConfigError, match="unknown perception"):
        make_perception("lidar", CFG.perception, np.random.default_rng(0))
