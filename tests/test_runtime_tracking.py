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
    # held without hits, its variance is predicted over the age and its sigma grows by
    # sigma_growth_mps per second of it
    (obs,) = tr.obstacles((n - 1) * dt + 0.5)
    assert obs[1] == pytest.approx(np.sqrt(P + q * 0.5) + 0.5 * CFG.sigma_growth_mps, rel=1e-12)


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


def test_a_merged_track_takes_the_state_of_its_newest_measurement():
    """The older track keeps its id and votes, and takes the centre measured last with its
    time: it is never reported fresh at a centre that was not measured then."""
    tr = BallTracker(CFG, ("blue_ball",))
    tr.update(0.0, [_c(BLUE)])
    tr.update(1 / 30, [_c(BLUE)])
    newer = Track(99, BLUE + 0.02, 2e-5, 0.05, 0.01, 0.05, hits=2)  # measured later, 2 cm on
    newer.class_votes["blue_ball"] += 1.8
    tr.tracks.append(newer)
    tr.update(2 / 30, [], free_space=lambda c, r: False)  # a miss for both: only the merge
    (t,) = tr.tracks
    assert t.track_id == 0 and t.hits == 4
    np.testing.assert_array_equal(t.center, BLUE + 0.02)
    assert (t.last_s, t.P) == (0.05, 2e-5)
    assert t.class_votes["blue_ball"] == pytest.approx(4 * 0.9)


CV = CFG.model_copy(update={"motion": "constant_velocity"})


def test_the_constant_velocity_track_is_the_bayesian_line_fit_of_its_hits():
    """Without process noise the constant-velocity Kalman filter is exact Bayesian linear
    regression: hits z_k = c_N + v (t_k - t_N) + noise (variance R), a flat prior on the
    centre and v ~ N(0, s0^2); its centre, velocity and covariance at the last hit are the
    posterior's."""
    rng = np.random.default_rng(7)
    sigma, n, s0 = 0.003, 15, CV.init_speed_sigma_mps
    v_true = np.array([0.15, -0.1, 0.0])
    t = np.sort(rng.uniform(0, 0.8, n))
    t[0] = 0.0
    hits = BLUE + np.outer(t, v_true) + rng.normal(0, sigma, (n, 3))
    cfg = CV.model_copy(
        update={"process_noise_m2ps": 0.0, "accel_noise_m2ps3": 0.0, "max_coast_s": 10.0}
    )
    tr = BallTracker(cfg, ("blue_ball",))
    for k in range(n):
        tr.update(t[k], [_c(hits[k], sigma=sigma)])
    (trk,) = tr.tracks
    R = sigma**2
    A = np.stack([np.ones(n), t - t[-1]], axis=1)  # unknowns (c_N, v), per axis
    prec = A.T @ A / R + np.diag([0.0, 1.0 / s0**2])
    cov = np.linalg.inv(prec)
    mean = cov @ A.T @ hits / R  # (2, 3)
    np.testing.assert_allclose(trk.center, mean[0], atol=1e-10)
    np.testing.assert_allclose(trk.velocity, mean[1], atol=1e-8)
    np.testing.assert_allclose([trk.P, trk.P_cv, trk.P_vv], [cov[0, 0], cov[0, 1], cov[1, 1]],
                               rtol=1e-8)  # fmt: skip
    assert trk.last_s == t[-1]
    np.testing.assert_allclose(
        trk.center_at(t[-1] + 0.1, 10.0), mean[0] + 0.1 * mean[1], atol=1e-10
    )


@pytest.mark.parametrize("speed", [0.1, 0.4])
def test_a_moving_ball_is_followed_by_the_constant_velocity_tracker(speed):
    """A ball drifting at 0.1 / 0.4 m/s, hits at 30 Hz with the sphere fit's 2.5 mm noise,
    used by the controller 50 ms after each frame (extrapolated over the estimate's age):
    the constant-velocity tracker keeps one track within a few mm of the ball and its
    velocity within 2 cm/s; the static one trails it by more than the ball moves in 0.12 s."""
    rng = np.random.default_rng(11)
    v_true = speed * np.array([0.6, 0.8, 0.0])
    errors = {}
    for cfg in (CFG, CV):
        tr = BallTracker(cfg, ("blue_ball",))
        err, ids = [], set()
        for k in range(90):  # 3 s
            stamp = k / 30
            z = BLUE + v_true * stamp + rng.normal(0, 0.0025, 3)
            tr.update(stamp, [_c(z, sigma=0.0025)])
            (trk, _) = tr.obstacles(stamp)[0] if k else (tr.tracks[0], 0.0)
            ids.add(trk.track_id)
            if stamp >= 1.0:
                used = stamp + 0.05
                seen = trk.center + trk.velocity * (used - trk.last_s)
                err.append(float(np.linalg.norm(seen - (BLUE + v_true * used))))
        errors[cfg.motion] = float(np.mean(err))
        if cfg.motion == "constant_velocity":
            assert ids == {0}
            np.testing.assert_allclose(trk.velocity, v_true, atol=0.02)
    assert errors["constant_velocity"] < 0.006, errors
    assert errors["static"] > 0.12 * speed, errors


def test_a_hidden_still_ball_is_held_not_coasted_away_nor_a_trap_for_other_balls():
    """A still ball seen for 2 s, then hidden for 3 s behind an occluder that covers 3 cm
    round it. Its velocity noise (a few cm/s) coasts the prediction for 0.25 s at most, so
    its free-space check stays on the occluder and it is kept, and its gate stays small, so
    a red ball appearing 40 cm away gets a track of its own."""
    for seed in range(40):
        rng = np.random.default_rng(seed)
        tr = BallTracker(CV, ("blue_ball",))
        for k in range(60):
            tr.update(k / 30, [_c(BLUE + rng.normal(0, 0.0025, 3), sigma=0.0025)])
        behind_occluder = lambda c, r: float(np.linalg.norm(c - BLUE)) > 0.03  # noqa: E731
        for k in range(60, 150):
            tr.update(k / 30, [], free_space=behind_occluder)
        (blue,) = tr.tracks
        assert np.linalg.norm(blue.center_at(5.0, CV.max_coast_s) - BLUE) < 0.03
        far = BLUE + np.array([0.0, 0.4, 0.0])
        tr.update(5.0, [_c(far, cls="red_ball", r=0.04, sigma=0.0025)], free_space=behind_occluder)
        assert np.linalg.norm(tr.tracks[0].center - BLUE) < 0.03, seed  # not captured
        assert {t.class_name for t in tr.tracks} == {"blue_ball", "red_ball"}


K = np.array([[100.0, 0, 20], [0, 100.0, 20], [0, 0, 1]])


def test_sees_through_at_row_v_column_u():
    ball = np.array([0.1, -0.1, 1.0])  # projects to u = 30, v = 10
    depth = np.full((40, 40), 0.95, np.float32)  # the ball's front surface everywhere
    depth[8:13, 28:33] = 2.0  # free space only at (v 8..12, u 28..32)
    assert sees_through(depth, K, np.eye(4), ball)
    depth = np.full((40, 40), 2.0, np.float32)
    depth[8:13, 28:33] = 0.95  # the ball there, free elsewhere
    assert not sees_through(depth, K, np.eye(4), ball)


def test_sees_through_applies_the_camera_pose():
    # camera rotated 90 deg about z and moved: T_cam_world maps the world ball to (0.1, -0.1, 1)
    R = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    p_cam = np.array([0.1, -0.1, 1.0])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [0.3, 0.2, 0.5]
    ball_world = R.T @ (p_cam - T[:3, 3])
    depth = np.full((40, 40), 0.95, np.float32)
    depth[8:13, 28:33] = 2.0
    assert sees_through(depth, K, T, ball_world)


def test_an_inverted_gate_box_is_refused():
    """It had refused every estimate: a study with it ran blind and said so only in
    summary.json's perception_missed."""
    import pytest
    from pydantic import ValidationError

    from vlink.runtime.tracking import TrackingConfig

    with pytest.raises(ValidationError, match=r"workspace_min \[2.0, 2.0, 2.0\] must be below"):
        TrackingConfig(workspace_min=(2, 2, 2))
    with pytest.raises(ValidationError, match="on every axis"):
        TrackingConfig(workspace_min=(0, 0, 1.2))  # z equal to the default max
    TrackingConfig(workspace_min=(0, 0, 0), workspace_max=(1, 1, 1))
