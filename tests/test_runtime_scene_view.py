"""The runtime's Kinect view: the same frame as the data stage's renderer, and sane geometry."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from vlink.geometry import transform_points
from vlink.localizer.api import localize
from vlink.runtime.color_detector import ColorDetector
from vlink.runtime.protocol import BallMsg
from vlink.runtime.scene_view import SceneView

BALL = BallMsg("blue_ball", (0.6, 0.1, 0.05), 0.05)
Q = (0.0, 0.6, 0.0, -1.3, 0.0, 1.25, 0.0)


@pytest.fixture(scope="module")
def view():
    v = SceneView(depth_noise=True)
    v.set_state(Q, [BALL, BallMsg("red_ball", (0.8, -0.2, 0.04), 0.04)])
    yield v
    v.close()


def test_render_equals_the_data_stage_renderer(view):
    view.render()  # the first frame of a client differs (its shadow map is not built yet)
    rgb, depth = view.render()
    rgb0, depth0, _ = view.camera.render(view.client, view.T_world_cam, view.light)
    np.testing.assert_array_equal(rgb, rgb0)
    np.testing.assert_array_equal(depth, depth0)


def test_detect_and_localise_a_rendered_ball_in_the_world_frame(view):
    rgb, depth = view.render()  # clean depth
    dets = [d for d in ColorDetector()(rgb) if d.class_name == "blue_ball"]
    assert len(dets) == 1
    est = localize(depth, dets[0].box_xyxy, view.K, method="sphere")
    c_world = transform_points(view.T_world_cam, est.center)
    assert np.linalg.norm(c_world - BALL.center_world) < 1e-3
    assert abs(est.radius - BALL.radius) < 3e-3
    noisy = view.add_noise_in_boxes(depth, [dets[0].box_xyxy], np.random.default_rng(0))
    changed = noisy != depth
    b = dets[0].box_xyxy.astype(int)
    assert changed[b[1] : b[3], b[0] : b[2]].any()  # noise inside the box
    changed[max(b[1] - 8, 0) : b[3] + 8, max(b[0] - 8, 0) : b[2] + 8] = False
    assert not changed.any()  # and only there
    est_n = localize(noisy, dets[0].box_xyxy, view.K, method="sphere")
    assert (
        np.linalg.norm(transform_points(view.T_world_cam, est_n.center) - BALL.center_world) < 5e-3
    )


def test_bad_state_is_a_value_error(view):
    with pytest.raises(ValueError, match="7 joint angles"):
        view.set_state((0.0,) * 6, [BALL])


def test_estimates_are_released_after_the_latency(view):
    """Frames at k/30 s, each estimate visible from its stamp + latency, stamped with its frame."""
    from vlink.controller.perception import BallState, WorldState
    from vlink.runtime.perception import DetectorPerception, RuntimePerceptionConfig

    cfg = RuntimePerceptionConfig.model_validate(
        {"latency_s": 0.1, "tracking": {"confirm_hits": 1}, "detector_kind": "color"}
    )
    p = DetectorPerception(cfg, np.random.default_rng(0), ColorDetector(), view)
    world = WorldState(0.0, np.array(Q), (BallState(np.array(BALL.center_world), BALL.radius),))
    for t in (0.0, 0.05, 0.0999):
        assert p.estimates(t, world) == []
    est = p.estimates(0.1, world)
    assert len(est) == 1 and est[0].stamp_s == 0.0  # the frame taken at t = 0
    est = p.estimates(1 / 30 + 0.1, world)
    assert est[0].stamp_s == pytest.approx(1 / 30)
    assert p.stats.frames == 5  # ticks 0, 1/30, 2/30, 3/30 (at 0.1 s), 4/30
    p.reset()
    assert p.estimates(0.05, world) == []  # a new episode forgets everything


_INHERITED: list[SceneView] = []  # the parent's view, reached by a forked child


def _render_in_child(make_new: bool) -> str:
    from vlink.errors import DataError

    try:
        if make_new:
            SceneView()
        else:
            _INHERITED[0].set_state(Q, [BallMsg("blue_ball", (0.5, -0.3, 0.45), 0.08)])
            _INHERITED[0].render()
    except DataError as e:
        return str(e)
    return "rendered"


@pytest.mark.parametrize("make_new", [False, True], ids=["inherited_view", "new_view"])
def test_a_forked_child_is_refused_egl_instead_of_rendering_wrong_frames(view, make_new):
    """A process forked after EGL was set up gets, through the inherited client, its parent's
    last frame whatever it draws (measured: the whole ball moved, not a pixel changed), and
    hangs making a new context: both are a one-line DataError instead."""
    import multiprocessing as mp

    if view.client.renderer != "egl":
        pytest.skip("TinyRenderer survives a fork; the refusal is EGL's")
    _INHERITED[:] = [view]
    with mp.get_context("fork").Pool(1) as pool:
        said = pool.apply_async(_render_in_child, (make_new,)).get(timeout=60)
    assert "forked from one that had set up the EGL renderer" in said, said
    assert "'forkserver' or 'spawn'" in said


def test_closing_one_egl_client_leaves_the_others_rendering() -> None:
    """A closing EGL client leaves no GL context current, and the other clients then
    rendered their last frame whatever the scene (a still ball tracked nowhere after
    another test closed its view). Each client makes its own context current
    (vlink.data.egl_context): after B closes, A draws the moved ball as a fresh view C does."""
    a = SceneView(depth_noise=False, shadows=False)
    if a.client.renderer != "egl":
        a.close()
        pytest.skip("the teardown is EGL's")
    b = SceneView(depth_noise=False, shadows=False)
    try:
        a.set_state(Q, [BALL])
        before = a.render(None)[0]
        b.set_state(Q, [BALL])
        b.render(None)
        b.close()
        moved = [BallMsg("blue_ball", (0.45, -0.05, 0.05), 0.05)]
        a.set_state(Q, moved)
        after = a.render(None)[0]
        assert (after != before).any(), "A rendered its last frame after B closed"
        c = SceneView(depth_noise=False, shadows=False)
        c.set_state(Q, moved)
        fresh = c.render(None)[0]
        c.close()
        np.testing.assert_array_equal(after, fresh)
    finally:
        a.close()


def test_a_process_with_a_shared_view_says_nothing_of_pybullet() -> None:
    """pybullet's C code prints its build banner on import and the EGL plugin a line when
    a client closes; vlink imports it quietly and closes the shared views at exit, so a
    job's output holds only vlink's own lines."""
    code = (
        "from vlink.runtime.perception import shared_view\n"
        "from vlink.study.sim import SimWorld\n"
        "shared_view('auto', False).render()\n"
        "SimWorld().close()\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert (out.stdout, out.stderr) == ("", "")
