"""The human-operator model: its sub-movements, Fitts's law, its belief of the ball, the
detour without the algorithm and the straight heading with it, and one simulated trial."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate

from vlink.controller.perception import BallState
from vlink.controller.protocols import Operator
from vlink.userstudy.config import HumanModelConfig
from vlink.userstudy.human import GLOBAL_VIEW_AXIS, HumanOperator, fitts_time, min_jerk_speed

START = np.array([0.41, -0.41, 0.45])
GOAL = np.array([0.526, 0.245, 0.45])


def _ball(lateral=0.0):
    c = START + 0.5 * (GOAL - START) + np.array([lateral, 0.0, 0.0])
    return BallState(c, 0.06)


def _drive(op: HumanOperator, t_end: float, dt: float = 0.01, p0=START):
    """Integrate the operator's command as a perfect arm would (the tool follows it)."""
    p, path = p0.copy(), [p0.copy()]
    for k in range(int(t_end / dt)):
        op.observe(k * dt, p)
        p = p + op.read(k * dt).twist[:3] * dt
        path.append(p.copy())
    return np.array(path)


def test_min_jerk_profile_and_fitts():
    area, _ = integrate.quad(min_jerk_speed, 0.0, 1.0)
    assert area == pytest.approx(1.0)
    assert min_jerk_speed(0.5) == pytest.approx(1.875) and min_jerk_speed(1.2) == 0.0
    assert fitts_time(0.4, 1.0, 0.3, 0.02) == pytest.approx(0.4 + np.log2(16.0))
    assert fitts_time(0.4, 1.0, 0.6, 0.02) > fitts_time(0.4, 1.0, 0.3, 0.02)


def test_it_is_an_operator_and_reaches_the_goal_in_submovements():
    cfg = HumanModelConfig(heading_noise=0.0)
    op = HumanOperator(GOAL, (), "skilled", cfg, avoidance=False, rng=np.random.default_rng(0))
    assert isinstance(op, Operator)
    path = _drive(op, 80.0)
    assert np.linalg.norm(path[-1] - GOAL) < 0.01
    assert op.submovements >= 4  # a fraction of the way each time, then the last one
    # the path is straight with no ball, and the speed goes to zero between sub-movements
    d = GOAL - START
    off = np.cross(path - START, d / np.linalg.norm(d))
    assert np.abs(off).max() < 1e-6
    speed = np.linalg.norm(np.diff(path, axis=0), axis=1) / 0.01
    assert speed.max() <= cfg.max_speed * 1.0001 and (speed[200:] == 0).sum() > 100


def test_a_slower_group_and_a_larger_time_scale_take_longer():
    def t_reach(skill, scale):
        cfg = HumanModelConfig(heading_noise=0.0, time_scale=scale)
        op = HumanOperator(GOAL, (), skill, cfg, False, np.random.default_rng(1))
        path = _drive(op, 200.0, dt=0.02)
        return 0.02 * int(np.argmax(np.linalg.norm(path - GOAL, axis=1) < 0.02))

    assert t_reach("non-skilled", 1.0) > t_reach("skilled", 1.0)
    assert t_reach("skilled", 2.0) == pytest.approx(2 * t_reach("skilled", 1.0), rel=0.1)


def test_the_belief_errs_in_depth_and_sharpens_in_the_hand_eye_view():
    cfg = HumanModelConfig(
        lateral_sigma_m=0.0, depth_sigma_m={"skilled": 0.05, "non-skilled": 0.05}
    )
    errs = []
    for seed in range(200):
        op = HumanOperator(GOAL, (_ball(),), "skilled", cfg, False, np.random.default_rng(seed))
        ((c, _),) = op.beliefs()
        e = c - _ball().center_world
        assert np.allclose(np.cross(e, GLOBAL_VIEW_AXIS), 0.0)  # along the camera's depth
        errs.append(e @ GLOBAL_VIEW_AXIS)
        if seed == 0:
            op.observe(0.0, _ball().center_world + np.array([0.0, 0.1, 0.0]))
            ((c2, _),) = op.beliefs()
            assert np.allclose(c2 - _ball().center_world, e / 2)
    assert np.std(errs) == pytest.approx(0.05, rel=0.15)


def test_without_the_algorithm_it_detours_round_its_belief_and_with_it_heads_straight():
    cfg = HumanModelConfig(
        heading_noise=0.0, lateral_sigma_m=0.0, depth_sigma_m={"skilled": 0.0, "non-skilled": 0.0}
    )
    ball = _ball(lateral=0.02)
    off = HumanOperator(GOAL, (ball,), "skilled", cfg, False, np.random.default_rng(0))
    path = _drive(off, 120.0)
    gap = np.linalg.norm(path - ball.center_world, axis=1).min() - ball.radius
    assert gap > cfg.margin_m  # keeps its margin (plus the tool's radius) to what it believes
    assert np.linalg.norm(path[-1] - GOAL) < 0.01
    on = HumanOperator(GOAL, (ball,), "skilled", cfg, True, np.random.default_rng(0))
    straight = _drive(on, 120.0)
    # trusting the avoidance it heads through the ball (the controller is to keep it out)
    assert np.linalg.norm(straight - ball.center_world, axis=1).min() < ball.radius
    assert on.waypoint is None and off.submovements > on.submovements


def test_one_simulated_trial_through_the_episode_loop():
    from vlink.userstudy.config import UserStudyConfig
    from vlink.userstudy.protocol import TrialSpec
    from vlink.userstudy.simulated import teleop_config
    from vlink.userstudy.trials import SimTrialRunner, trial_scene

    cfg = UserStudyConfig(
        participants=[{"id": "P1", "skill": "skilled"}], human={"time_scale": 0.2}
    )
    teleop = teleop_config(cfg)
    spec = TrialSpec("without", 0, False, "white_ball", 5)
    scene = trial_scene(teleop, spec)
    assert np.allclose(scene.goal, teleop.scene.goals["white_ball"])
    again = trial_scene(teleop, spec)  # one plan entry is one scene
    assert np.allclose(scene.obstacles[0].center_world, again.obstacles[0].center_world)
    other = trial_scene(teleop, TrialSpec("without", 0, False, "white_ball", 6))
    assert not np.allclose(scene.obstacles[0].center_world, other.obstacles[0].center_world)
    runner = SimTrialRunner(teleop, cfg.human)
    try:
        rec, _ = runner(spec, "P1", "skilled", "human")
        again, _ = runner(spec, "P1", "skilled", "human")
    finally:
        runner.close()
    assert rec.success and rec.completion_time_s is not None and rec == again
    assert rec.path_length_m >= np.linalg.norm(scene.goal - scene.start) - 0.03
