"""Bad input: None with a reason for bad data, ValueError for malformed arguments, never a crash."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vlink.errors import InputError, VlinkError
from vlink.geometry import intrinsics
from vlink.localizer import METHODS, localize, localize_ex, to_world
from vlink.localizer.analytic import add_noise, render_depth, sphere_box

K = intrinsics(365.0, 365.0, 255.5, 211.5)
SHAPE = (424, 512)
C = np.array([0.0, 0.05, 1.3])
R = 0.05


@pytest.fixture(scope="module")
def ball():
    depth = render_depth(K, SHAPE, [(C, R)], (np.array([0.0, 0.0, 1.0]), 2.0))
    return add_noise(depth, np.random.default_rng(0), 0.0015), sphere_box(K, SHAPE, C, R)


@pytest.mark.parametrize("method", METHODS)
def test_all_zero_depth(method):
    res = localize_ex(np.zeros(SHAPE, np.float32), [240, 200, 270, 230], K, method)
    assert res.estimate is None
    assert "valid depth" in res.reason or "points" in res.reason


@pytest.mark.parametrize("method", METHODS)
def test_all_nan_depth(method):
    res = localize_ex(np.full(SHAPE, np.nan, np.float32), [240, 200, 270, 230], K, method)
    assert res.estimate is None and res.reason


@pytest.mark.parametrize("method", METHODS)
def test_nan_holes_are_ignored(method, ball):
    """A NaN pixel is missing data: a third of them gone moves no method's estimate by more
    than 5 mm (a NaN read as 0 m, or as a far wall, would move it by the ball's size)."""
    depth, box = ball
    holes = depth.copy()
    holes[::3, ::2] = np.nan
    est = localize(holes, box, K, method)
    whole = localize(depth, box, K, method)
    assert est is not None and np.all(np.isfinite(est.center))
    assert np.linalg.norm(est.center - whole.center) < 0.005


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize(
    "box, word",
    [
        ([600, 100, 640, 140], "outside"),
        ([-50, -50, -10, -10], "outside"),
        ([100, 100, 100, 140], "no pixel"),
        ([255.2, 210.1, 255.4, 210.3], "no pixel"),
    ],
)
def test_boxes_outside_or_empty(method, box, word, ball):
    res = localize_ex(ball[0], box, K, method)
    assert res.estimate is None and word in res.reason


@pytest.mark.parametrize("method", METHODS)
def test_box_partly_outside_is_clipped(method):
    """A ball cut by the top image edge; its box reaches above the image."""
    c = np.array([0.1, -0.75, 1.3])
    depth = render_depth(K, SHAPE, [(c, R)], (np.array([0.0, 0.0, 1.0]), 2.0))
    box = sphere_box(K, SHAPE, c, R)
    assert box[1] == 0
    box[1] = -8.0
    opts = {"lateral_sigma_px": 0.0} if method == "sphere" else {}  # noise-free scene
    est = localize(depth, box, K, method, **opts)
    assert est is not None
    if method == "sphere":
        assert np.linalg.norm(est.center - c) < 0.001


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"K": np.eye(4)}, "K must have shape"),
        ({"K": np.zeros((3, 3))}, "positive fx"),
        ({"K": K.T}, r"K must be \[\[fx, s, cx\], \[0, fy, cy\], \[0, 0, 1\]\].*transposed"),
        ({"K": K * [[1], [1], [0]]}, "bottom row|K must be"),  # [0, 0, 0] there
        ({"depth_m": np.zeros((4, 4, 3), np.float32)}, "depth must have shape"),
        ({"depth_m": np.zeros(SHAPE, np.uint16)}, "floating-point metres"),
        ({"box_xyxy": [1, 2, 3]}, "shape"),
        ({"box_xyxy": [1, 2, np.nan, 4]}, "non-finite"),
        ({"box_xyxy": [10, 10, 5, 20]}, "x1 <= x2"),
        ({"box_xyxy": "abcd"}, "box"),
        ({"method": "centroid"}, "unknown localisation method"),
        ({"window": 3}, "unknown option"),
    ],
)
def test_malformed_arguments_raise_value_error(kwargs, match, ball):
    """InputError: a ValueError, and a VlinkError, so that `except VlinkError` and the CLI's
    one-line report catch it."""
    args = {"depth_m": ball[0], "box_xyxy": ball[1], "K": K, "method": "sphere"}
    args.update(kwargs)
    with pytest.raises(InputError, match=match) as err:
        localize_ex(**args)
    assert isinstance(err.value, ValueError) and isinstance(err.value, VlinkError)
    assert "\n" not in str(err.value)


def test_to_world_refuses_no_estimate_and_a_pose_that_is_not_rigid(ball):
    est = localize(ball[0], ball[1], K, "sphere")
    assert est is not None
    T = np.eye(4)
    T[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    T[:3, 3] = [0.1, 0.2, 0.3]
    assert np.allclose(to_world(est, T).center, T[:3, :3] @ est.center + T[:3, 3])
    with pytest.raises(InputError, match="localize found none"):
        to_world(None, T)
    scaled, nan, bottom, mirror = T.copy(), T.copy(), T.copy(), T.copy()
    scaled[:3, :3] *= 2
    nan[0, 3] = np.nan
    bottom[3] = [0, 0, 1, 1]
    mirror[:3, 2] *= -1  # a reflection: orthonormal, determinant -1
    for bad, says in [
        (scaled, "not a rotation"),
        (nan, "non-finite"),
        (bottom, "bottom row"),
        (mirror, "det -1"),
        (np.eye(3), "shape"),
    ]:
        with pytest.raises(InputError, match=says):
            to_world(est, bad)
    world = to_world(est, T)
    with pytest.raises(InputError, match="not the camera frame"):
        to_world(world, T)
    # a pose printed to 4 decimals, or read as float32, is a pose: it passes
    c, s = np.cos(0.3), np.sin(0.3)
    printed = np.eye(4)
    printed[:3, :3] = np.round([[c, -s, 0], [s, c, 0], [0, 0, 1]], 4)
    to_world(est, printed)
    to_world(est, printed.astype(np.float32))


def test_a_k_with_rounding_noise_is_accepted(ball):
    """A K from a decomposition has K[2, 2] = 1 + 2e-16; only the exact check refused it."""
    noisy = K.copy()
    noisy[2, 2] = 1.0000000000000002
    noisy[1, 0] = 1e-12
    assert localize(ball[0], ball[1], noisy, "sphere") is not None


def test_even_window_is_malformed(ball):
    with pytest.raises(ValueError, match="odd"):
        localize_ex(ball[0], ball[1], K, "bbox_center", window=4)


@pytest.mark.parametrize(
    "method, option, value",
    [
        ("sphere", "radius", 0.0),  # was None with a reason that blamed the data
        ("sphere", "radius", float("nan")),
        ("sphere", "radius", "0.05"),
        ("sphere", "radius_range", (0.15, 0.02)),
        ("sphere", "max_points", 0),
        ("sphere", "seed", 1.5),
        ("sphere", "min_disc_support", 1.5),
        ("sphere", "loss", "l2"),
        ("kmeans", "nb_neighbors", 0),  # was a multi-line Open3D RuntimeError
        ("kmeans", "std_ratio", 0.0),
        ("bbox_center", "window", 2.5),
    ],
)
def test_option_values_out_of_range_are_named(ball, method, option, value):
    with pytest.raises(ValueError, match=f"{method} option {option}=") as err:
        localize_ex(ball[0], ball[1], K, method, **{option: value})
    assert "expected" in str(err.value) and "\n" not in str(err.value)


def test_every_option_has_a_rule_its_default_passes():
    from vlink.localizer.options import field_rule
    from vlink.localizer.registry import get_method, method_options

    for method in METHODS:
        model = get_method(method).options
        for name in method_options(method):
            rule = field_rule(model, name)
            assert rule is not None, (method, name)
            assert rule.check(model.model_fields[name].default) is None, (method, name)


@pytest.mark.parametrize(
    "method, options",
    [
        ("sphere", {"seed": np.int64(3)}),
        ("sphere", {"seed": [3, 1]}),  # what numpy's default_rng takes
        ("sphere", {"radius": np.float32(0.05), "lateral_sigma_px": np.float32(1.6)}),
        ("sphere", {"radius_range": np.array([0.02, 0.15]), "box_ratio_range": (0.0, 3.0)}),
        ("sphere", {"min_inliers": 3}),
        ("kmeans", {"random_state": None, "n_init": "auto"}),
    ],
)
def test_option_values_the_methods_take_are_accepted(ball, method, options):
    assert localize_ex(ball[0], ball[1], K, method, **options).estimate is not None


def test_a_one_pixel_window_on_a_half_pixel_box_centre_reads_the_box(ball):
    depth = np.full(SHAPE, 2.0, np.float32)
    res = localize_ex(depth, [11.5, 100.5, 12.5, 101.5], K, "bbox_center", window=1)
    assert "no valid depth" not in res.reason  # round() would step out of the 1-px box


def test_eval_loc_refuses_a_bad_option_value_before_any_work():
    from vlink.config import load_config
    from vlink.errors import ConfigError
    from vlink.localizer.eval_job import EvalLocConfig

    with pytest.raises(ConfigError, match=r"method_options\.kmeans: kmeans option nb_neighbors=0"):
        load_config(EvalLocConfig, None, ["method_options={kmeans: {nb_neighbors: 0}}"])
    with pytest.raises(ConfigError, match=r"classes: List should have at least 1 item"):
        load_config(EvalLocConfig, None, ["classes=[]"])  # had scored 0 balls and exited 0
    with pytest.raises(ConfigError, match=r"detector.threads: .* less than or equal to 256"):
        load_config(EvalLocConfig, None, ["detector.threads=5000"])


def test_bbox_center_reads_its_window_inside_a_box_smaller_than_it():
    """A 2 cm ball 4.5 m away: a box of 3x4 px, a wall 0.4 m behind. The 5x5 window used
    to take its median over the wall (0.4 m off, reported as valid)."""
    c, r = np.array([0.0, 0.0, 4.5]), 0.02
    depth = render_depth(K, SHAPE, [(c, r)], (np.array([0.0, 0.0, 1.0]), 4.9))
    box = sphere_box(K, SHAPE, c, r)
    assert (box[2] - box[0]) * (box[3] - box[1]) <= 16  # smaller than the 5x5 window
    est = localize(depth, box, K, "bbox_center", radius_range=(0.005, 0.15))
    assert est is not None and abs(est.center[2] - (c[2] - r)) < 0.025  # on the ball, not the wall


# -- property-based: random scenes and boxes on a small camera ---------------------------------
KS = intrinsics(120.0, 120.0, 63.5, 47.5)
SS = (96, 128)


@st.composite
def scenes(draw):
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    has_ball = draw(st.booleans())
    r = draw(st.floats(0.025, 0.08))
    c = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(0.6, 2.5)])
    tilt = rng.uniform(-0.7, 0.7)
    n = np.array([0.0, np.sin(tilt), -np.cos(tilt)])
    plane = (n, float(n @ np.array([0.0, 0.0, c[2] + rng.uniform(0.05, 1.0)])))
    depth = render_depth(KS, SS, [(c, r)] if has_ball else [], plane)
    depth = add_noise(depth, rng, draw(st.floats(0.0, 0.004)), draw(st.floats(0.0, 0.2)))
    if draw(st.booleans()):
        depth[rng.random(SS) < 0.2] = np.nan
    x1, y1 = draw(st.floats(-40, 160)), draw(st.floats(-40, 120))
    box = [x1, y1, x1 + draw(st.floats(0, 80)), y1 + draw(st.floats(0, 80))]
    return depth, box, (c, r) if has_ball else None


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes(), st.sampled_from(METHODS))
def test_random_scenes_never_crash(scene, method):
    depth, box, _ = scene
    res = localize_ex(depth, box, KS, method)
    if res.estimate is None:
        assert res.reason
    else:
        e = res.estimate
        assert e.center.shape == (3,) and np.all(np.isfinite(e.center)) and e.center[2] > 0
        assert e.n_points > 0 and np.isfinite(e.residual_m)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes())
def test_sphere_is_never_confidently_wrong(scene):
    """With no ball in the scene there is no estimate; with one, an estimate is on it."""
    depth, box, truth = scene
    est = localize(depth, box, KS, "sphere")
    if est is None:
        return
    assert truth is not None, "a sphere was fitted to a plane"
    c, r = truth
    err = np.linalg.norm(est.center - c)
    assert err < max(0.25 * r, 4 * float(np.max(est.sigma))), (err, est)
