"""Gating and track association: false detections rejected, several obstacles kept apart."""

from __future__ import annotations

import numpy as np
import pytest

from vlink.config import validate_config
from vlink.errors import ConfigError
from vlink.runtime.tracking import (
    BallTracker,
    Candidate,
    Track,
    TrackingConfig,
    depth_gap,
    gate,
    sees_through,
)

CFG = TrackingConfig()
BLUE = np.array([0.6, 0.1, 0.05])
BLUE2 = np.array([0.7, -0.2, 0.05])
RED = np.array([0.8, 0.3, 0.04])


def _c(p, cls="blue_ball", score=0.9, r=0.05, sigma=0.005, gap=0.0):
    return Candidate(np.asarray(p, dtype=float), r, sigma, cls, score, gap)


def test_gate_reasons():
    assert gate(_c(BLUE), CFG) == ""
    assert gate(_c(BLUE, score=0.1), CFG) == "score"
    assert gate(_c(BLUE, r=0.5), CFG) == "radius"
    assert gate(_c(BLUE, r=None), CFG) == "radius"
    assert gate(_c([5.0, 0, 0]), CFG) == "workspace"
    assert gate(_c([np.nan, 0, 0]), CFG) == "workspace"
    assert gate(_c(BLUE, gap=0.2), CFG) == "depth"


def test_depth_gap_of_an_analytic_sphere():
    # front surface of a ball of radius r at depth z_c: z_c - r at the box centre
    depth = np.full((40, 40), 2.0, np.float32)
    depth[15:25, 15:25] = 1.45
    assert depth_gap(depth, np.array([15.0, 15, 25, 25]), np.array([0, 0, 1.5]), 0.05) == (
        pytest.approx(0.0, abs=1e-6)
    )
    # a "ball" fitted on the background: centre 0.3 m off the surface
    assert depth_gap(depth, np.array([0.0, 0, 8, 8]), np.array([0, 0, 1.75]), 0.05) > 0.2
    assert depth_gap(np.zeros((10, 10)), np.array([0.0, 0, 5, 5]), np.zeros(3), 0.05) is None


def test_confirmation_and_single_frame_false_detections():
    rng = np.random.default_rng(0)
    tr = BallTracker(CFG, ("blue_ball",))
    tr.update(0.0, [_c(BLUE)])
    assert tr.obstacles(0.0) == []  # tentative after one hit
    for k in range(1, 30):
        false = _c(rng.uniform([0.3, -0.5, 0.0], [1.0, 0.5, 0.3]))  # a new spot every frame
        tr.update(k / 30, [_c(BLUE + rng.normal(0, 0.003, 3)), false])
    obs = tr.obstacles(1.0)
    assert len(obs) == 1
    t, sigma = obs[0]
    assert np.linalg.norm(t.center - BLUE) < 0.003
    assert 0 < sigma < 0.005


def test_the_track_is_the_kalman_filter_of_its_hits():
    """Without process noise a static track is the mean of its hits and P = R / n; with it,
    P follows the scalar recursion P <- P + q dt, P <- P R / (P + R). The radius is the
    running mean of the hits' radii."""
    rng = np.random.default_rng(3)
    sigma, n = 0.004, 12
    hits = BLUE + rng.normal(0, sigma, (n, 3))
    radii = np.where(np.arange(n) % 2 == 0, 0.04, 0.06)
    tr = BallTracker(CFG.model_copy(update={"process_noise_m2ps": 0.0}), ("blue_ball",))
    for k in range(n):
        tr.update(k / 30, [_c(hits[k], r=radii[k], sigma=sigma)])
    (t,) = tr.tracks
    np.testing.assert_allclose(t.center, hits.mean(axis=0), atol=1e-12)
    assert t.P == pytest.approx(sigma**2 / n, rel=1e-12)
    assert t.radius == pytest.approx(0.05, rel=1e-12)
    (obs,) = tr.obstacles((n - 1) / 30)
    assert obs[1] == pytest.approx(sigma / np.sqrt(n), rel=1e-12)  # fresh: no growth yet

    q, dt, R = 2e-4, 1 / 30, sigma**2
    tr = BallTracker(CFG.model_copy(update={"process_noise_m2ps": q}), ("blue_ball",))
    P = R
    for k in range(n):
        tr.update(k * dt, [_c(hits[k], sigma=sigma)])
        if k:
            P += q * dt
            P = P * R / (P + R)
    assert tr.tracks[0].P == pytest.approx(P, rel=1e-12)
    # held without hits, its sigma grows by sigma_growth_mps per second of age
    (obs,) = tr.obstacles((n - 1) * dt + 0.5)
    assert obs[1] == pytest.approx(np.sqrt(P) + 0.5 * CFG.sigma_growth_mps, rel=1e-12)


def test_misclassified_red_ball_is_voted_red():
    tr = BallTracker(CFG, ("blue_ball",))
    for k in range(20):
        cls = "blue_ball" if k % 4 == 0 else "red_ball"  # misread in a quarter of the frames
        tr.update(k / 30, [_c(RED, cls=cls, r=0.04)])
    assert tr.obstacles(1.0) == []
    assert [t.class_name for t in tr.tracks] == ["red_ball"]


def test_two_obstacles_two_tracks_and_forgetting():
    tr = BallTracker(CFG, ("blue_ball",))
    for k in range(5):
        tr.update(k / 30, [_c(BLUE), _c(BLUE2)])
    ids = {t.track_id for t, _ in tr.obstacles(0.2)}
    assert len(ids) == 2
    # misses while the arm hides both: confirmed tracks survive, their sigma grows with age
    occluded = lambda c, r: False  # noqa: E731
    for k in range(5, 35):
        tr.update(k / 30, [], free_space=occluded)
    obs = tr.obstacles(35 / 30)
    assert {t.track_id for t, _ in obs} == ids
    assert all(s > 0.015 for _, s in obs)
    # forgotten only after forget_misses frames that see through where the balls were
    for k in range(35, 35 + 2 * CFG.forget_misses):
        tr.update(k / 30, [], free_space=occluded)
    assert len(tr.obstacles(3.0)) == 2
    for k in range(CFG.forget_misses):
        tr.update(3 + k / 30, [], free_space=lambda c, r: True)
    assert tr.obstacles(4.0) == []


def test_bad_config_is_named():
    with pytest.raises(ConfigError, match="radius_range"):
        validate_config(TrackingConfig, {"radius_range": [0.1, 0.05]})


def test_sees_through_an_analytic_scene():
    K = np.array([[100.0, 0, 20], [0, 100.0, 20], [0, 0, 1]])
    T_cam_world = np.eye(4)
    ball = np.array([0.0, 0.0, 1.0])  # projects to pixel (20, 20)
    depth = np.full((40, 40), 0.95, np.float32)  # the ball's front surface: still there
    assert not sees_through(depth, K, T_cam_world, ball)
    depth[:] = 0.5  # an occluder in front
    assert not sees_through(depth, K, T_cam_world, ball)
    depth[:] = 2.0  # the table behind: the ball is gone
    assert sees_through(depth, K, T_cam_world, ball)
    assert not sees_through(depth, K, T_cam_world, np.array([5.0, 0, 1]))  # outside the image
    assert not sees_through(depth, K, T_cam_world, np.array([0.0, 0, -1]))  # behind the camera


def test_two_boxes_on_one_ball_make_one_track():
    tr = BallTracker(CFG, ("blue_ball",))
    for k in range(5):  # NMS left a second, smaller box on the same ball
        tr.update(k / 30, [_c(BLUE), _c(BLUE + 0.004, score=0.4)])
    assert len(tr.tracks) == 1 and len(tr.obstacles(0.2)) == 1
    # balls that touch (centres r1 + r2 apart) stay two
    touching = BLUE + np.array([0.1, 0, 0])
    tr2 = BallTracker(CFG, ("blue_ball",))
    for k in range(3):
        tr2.update(k / 30, [_c(BLUE), _c(touching)])
    assert len(tr2.obstacles(0.1)) == 2
    # a duplicate track created before the dedupe could see it is merged into the older one
    tr3 = BallTracker(CFG, ("blue_ball",))
    tr3.update(0.0, [_c(BLUE)])
    tr3.tracks.append(Track(99, BLUE + 0.003, 1e-4, 0.05, 0.01, 0.01))
    tr3.update(1 / 30, [_c(BLUE)])
    assert [t.track_id for t in tr3.tracks] == [0]
