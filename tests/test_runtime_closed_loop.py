"""The deployed perception in the controller's loop: nominal run and injected faults.

Each test runs a real episode (pybullet rendering, detector, sphere-fit localisation,
tracking, the shared controller) on one scene where the ``direct`` operator collides
without the avoidance. The detector is the shipped ONNX model when models/yolov2_balls.onnx
exists (or the file named by $VLINK_TEST_MODEL), else the learning-free colour detector
(the same interface), so the runtime's plumbing is tested either way; ``DETECTOR`` says
which ran.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from vlink.controller.kinematics import ArmModel
from vlink.jobs import default_path
from vlink.runtime.color_detector import ColorDetector
from vlink.runtime.perception import DetectorPerception, RuntimePerceptionConfig
from vlink.study.config import TeleopConfig
from vlink.study.episode import run_episode
from vlink.study.perception import make_perception
from vlink.study.scene import sample_scene
from vlink.study.sim import SimWorld

pytestmark = pytest.mark.slow

MODEL = Path(os.environ.get("VLINK_TEST_MODEL") or default_path("models/yolov2_balls.onnx"))
DETECTOR = "onnx" if MODEL.is_file() else "color"
SCENE_SEED = 1  # white goal, 7.8 cm ball in the way: collides without avoidance


@pytest.fixture(scope="module")
def sim():
    cfg = TeleopConfig.model_validate({"episode": {"time_limit_s": 12.0}})
    world = SimWorld(cfg.arm.tool_offset, cfg.arm.tool_radius_m)
    yield cfg, ArmModel(), world
    world.close()


@pytest.fixture(scope="module")
def detector():
    if DETECTOR == "onnx":
        from vlink.detector import OnnxDetector

        return OnnxDetector(MODEL, threads=1)
    return ColorDetector()


@pytest.fixture(scope="module")
def perception(detector):
    p = DetectorPerception(RuntimePerceptionConfig(), np.random.default_rng(0), detector)
    yield p
    p.close()


def _episode(sim, perception, avoidance=True, cfg=None, seed=SCENE_SEED):
    base, arm, world = sim
    cfg = cfg or base
    scene = sample_scene(cfg.scene, np.random.default_rng(seed), seed)
    return run_episode(
        cfg, scene, "direct", avoidance, perception, "detector",
        np.random.default_rng(100 + seed), world, arm, seed=seed,
    )  # fmt: skip


def _with_faults(perception, **faults):
    cfg = RuntimePerceptionConfig.model_validate({"faults": faults})
    perception.cfg = cfg
    perception.pipeline.cfg = cfg
    perception.ticks.latency_s = cfg.latency_s + cfg.faults.extra_latency_s
    return perception


def test_factory_builds_the_detector_perception():
    cfg = TeleopConfig.model_validate(
        {"perception": {"rate_hz": 15.0, "detector": {"detector_kind": "color"}}}
    )
    p = make_perception("detector", cfg.perception, np.random.default_rng(0))
    try:
        assert isinstance(p, DetectorPerception)
        assert p.cfg.rate_hz == 15.0 and p.cfg.latency_s == 0.05
    finally:
        p.close()


def test_nominal_avoids_and_baseline_collides(sim, perception):
    _with_faults(perception)
    on = _episode(sim, perception, avoidance=True)
    assert on.outcome == "success", on
    assert on.min_link_obstacle_m > 0.0
    assert perception.stats.frames > 0.8 * 30 * on.completion_time_s
    # the episode's perception figures: every frame counted, the ball placed to centimetres
    assert abs(on.perception_frames - 30 * on.completion_time_s) <= 2
    assert on.perception_dropouts == 0
    assert on.perception_error_mm is not None and 0 < on.perception_error_mm < 20
    assert on.perception_missed <= 3  # the first frame: a track is confirmed on its 2nd hit
    # without the avoidance the same operator hits the ball within 1.5 s (the estimates are
    # not consulted then, so the baseline episode is cut short to save time)
    short = sim[0].model_copy(
        update={"episode": sim[0].episode.model_copy(update={"time_limit_s": 1.5})}
    )
    off = _episode(sim, perception, avoidance=False, cfg=short)
    assert off.collided


@pytest.mark.parametrize(
    "faults",
    [
        {"drop_frac": 0.3},
        {"extra_latency_s": 0.05},  # 0.05 s pipeline latency + 0.05 s: 100 ms in all
        {"false_per_frame": 1.0, "misclass_frac": 0.3},
    ],
    ids=["drop30", "latency100ms", "false_detections"],
)
def test_faults_no_collision(sim, perception, faults):
    _with_faults(perception, **faults)
    frames0, dropped0 = perception.stats.frames, perception.stats.dropped
    res = _episode(sim, perception)
    assert not res.collided, res
    assert res.outcome == "success", res
    if "drop_frac" in faults:
        n = perception.stats.frames - frames0
        d = perception.stats.dropped - dropped0
        assert 0.2 < d / (n + d) < 0.4
        assert (res.perception_frames, res.perception_dropouts) == (n, d)
    if "false_per_frame" in faults:  # every injected box was seen by the gates
        assert sum(perception.pipeline.tracker.rejected.values()) > 0


def test_two_obstacles_give_two_estimates_and_a_red_ball_none(perception):
    """Two blue balls and a red one: two tracked obstacles (two chains), each where it is."""
    from vlink.controller.perception import BallState, WorldState

    _with_faults(perception)
    perception.reset()
    blues = (
        BallState(np.array([0.55, -0.15, 0.30]), 0.06),
        BallState(np.array([0.60, 0.20, 0.30]), 0.05),
    )
    red = (BallState(np.array([0.70, 0.0, 0.40]), 0.04, class_name="red_ball"),)
    q = ArmModel().q_home
    est = []
    for k in range(12):  # 12 frames at 30 Hz, estimates released 50 ms later
        t = k / 30 + 0.06
        est = perception.estimates(t, WorldState(t, q, blues, red))
    assert len(est) == 2 and len({e.track_id for e in est}) == 2
    for b in blues:
        err = min(np.linalg.norm(e.center_world - b.center_world) for e in est)
        assert err < 0.01
        assert any(abs(e.radius - b.radius) < 0.01 for e in est)


def test_pipelined_perception_gives_the_same_episode(sim, detector):
    """Detecting frame k in a worker thread while frame k+1 renders changes nothing: the
    estimates are collected when due, so both runs are the same episode, value for value
    (with frame drops, so the drop stream is checked too)."""
    faults = {"drop_frac": 0.2}
    results = []
    for pipelined in (True, False):
        cfg = RuntimePerceptionConfig.model_validate({"pipelined": pipelined, "faults": faults})
        p = DetectorPerception(cfg, np.random.default_rng(7), detector)
        try:
            results.append(_episode(sim, p).to_dict())
        finally:
            p.close()
    assert results[0]["perception_frames"] > 0
    assert results[0] == results[1]


def test_a_detector_study_after_the_parent_rendered_does_not_depend_on_workers(perception):
    """The study's worker processes do not inherit this process's EGL renderer (which the
    ``perception`` fixture has set up and rendered through): with 2 workers the episodes are
    the 1-worker ones, value for value. Forked workers rendered their parent's last frame."""
    from vlink.study.experiment import Condition, run_conditions

    perception.estimates(0.0, _world_for_a_frame())  # a frame rendered in this process
    cfg = TeleopConfig.model_validate(
        {"episode": {"time_limit_s": 0.6}, "perception": {"detector": {"detector_kind": "color"}}}
    )
    runs = [
        run_conditions(cfg, [Condition("direct", True)], 2, 0, "detector", w, record_first=0)
        for w in (1, 2)
    ]
    one, two = ([r.to_dict() for r in rs] for rs in runs)
    assert one[0]["perception_frames"] > 10 and one[0]["perception_error_mm"] < 5
    assert one == two


def _world_for_a_frame():
    from vlink.controller.perception import BallState, WorldState

    ball = (BallState(np.array([0.55, -0.15, 0.30]), 0.06),)
    return WorldState(0.0, ArmModel().q_home, ball, ())


def test_a_forked_process_gets_its_own_perception_worker():
    """A forked child must not reuse its parent's worker, whose thread it does not have (a
    submit would never run)."""
    import multiprocessing as mp

    from vlink.runtime.perception import shared_worker

    parent = shared_worker()
    assert parent.submit(lambda: 1).result(timeout=10) == 1
    ctx = mp.get_context("fork")
    with ctx.Pool(1) as pool:
        assert pool.apply_async(_submit_in_child).get(timeout=30) == 2


def _submit_in_child() -> int:
    from vlink.runtime.perception import shared_worker

    return shared_worker().submit(lambda: 2).result(timeout=10)


def test_a_ball_coming_at_the_arm_is_tracked_with_its_velocity(sim, detector):
    """The scene's ball moves at 0.1 m/s along the path towards the start, at the tool. The
    constant-velocity tracker follows it (measured: 1.4 mm mean error) and the avoidance
    holds the tool on the threshold sphere round the true ball (0.173 m of d = 0.175 m); the
    static tracker trails it (15 mm: a running mean of a moving ball's positions), so the
    tool is held round where the ball was and gets within 0.149 m of it."""
    from dataclasses import replace

    base, arm, world = sim
    scene = sample_scene(base.scene, np.random.default_rng(SCENE_SEED), SCENE_SEED)
    towards_start = (scene.start - scene.goal) / np.linalg.norm(scene.start - scene.goal)
    ball = replace(scene.obstacles[0], velocity=0.1 * towards_start)
    scene = replace(scene, obstacles=(ball,))
    res = {}
    for motion in ("static", "constant_velocity"):
        cfg = RuntimePerceptionConfig.model_validate({"tracking": {"motion": motion}})
        p = DetectorPerception(cfg, np.random.default_rng(0), detector)
        try:
            res[motion] = run_episode(
                base, scene, "direct", True, p, "detector", np.random.default_rng(101), world,
                arm, seed=SCENE_SEED,
            )  # fmt: skip
        finally:
            p.close()
    cv, static = res["constant_velocity"], res["static"]
    assert not cv.collided and cv.outcome == "success", cv
    assert cv.perception_error_mm < 5.0, cv
    d = base.controller.threshold_m
    assert cv.min_tool_obstacle_m > d - 0.005, cv
    assert static.perception_error_mm > 3 * cv.perception_error_mm, (static, cv)
    assert static.min_tool_obstacle_m < d - 0.01, static
    assert cv.perception_out_of_view == 0 and static.perception_out_of_view == 0


def test_in_image_is_the_pixel_grid_seen_from_the_camera() -> None:
    """Points back-projected from pixels just inside and just outside the edge-coordinate
    image [-0.5, W - 0.5) x [-0.5, H - 0.5), at 1.5 m, and one behind the camera."""
    from vlink.data.render import KinectCamera
    from vlink.data.workspace import kinect_T_world_cam
    from vlink.runtime.perception import in_image

    cam = KinectCamera.kinect_v2()
    W, H = cam.width, cam.height
    T_world_cam = kinect_T_world_cam()

    def world(u: float, v: float, z: float = 1.5) -> np.ndarray:
        p_cam = z * np.linalg.solve(cam.K, [u, v, 1.0])
        return T_world_cam[:3, :3] @ p_cam + T_world_cam[:3, 3]

    e = 1e-3
    pixels = [(-0.5 + e, 10), (-0.5 - e, 10), (W - 0.5 - e, 10), (W - 0.5 + e, 10),
              (10, -0.5 + e), (10, -0.5 - e), (10, H - 0.5 - e), (10, H - 0.5 + e)]  # fmt: skip
    pts = [world(u, v) for u, v in pixels] + [world(W / 2, H / 2, -1.0)]
    seen = in_image(pts, cam.K, (W, H), np.linalg.inv(T_world_cam))
    assert seen == [True, False, True, False, True, False, True, False, False]


def test_a_ball_that_leaves_the_view_is_not_scored_as_an_error(sim, detector) -> None:
    """A ball drifting away at 0.5 m/s leaves the Kinect's image within the episode. Its
    out-of-view frames are counted apart; the error (frames in view) stays that of a
    tracked ball, where scoring the held estimate against the departed ball would grow
    with the distance it travelled."""
    from dataclasses import replace

    base, arm, world = sim
    scene = sample_scene(base.scene, np.random.default_rng(SCENE_SEED), SCENE_SEED)
    ball = replace(scene.obstacles[0], velocity=np.array([0.0, 0.5, 0.0]))
    scene = replace(scene, obstacles=(ball,))
    cfg = RuntimePerceptionConfig.model_validate({"tracking": {"motion": "constant_velocity"}})
    p = DetectorPerception(cfg, np.random.default_rng(0), detector)
    try:
        r = run_episode(base, scene, "direct", True, p, "detector", np.random.default_rng(5),
                        world, arm, seed=SCENE_SEED)  # fmt: skip
    finally:
        p.close()
    assert r.perception_out_of_view > 10, r
    assert r.perception_out_of_view + r.perception_missed <= r.perception_frames
    assert r.perception_error_mm is not None and r.perception_error_mm < 15.0, r
