"""Frame sources: the Frame's checks, the registry walked end to end, the simulated
Kinect's deferred noise kept to the windows it is asked for, and a dataset split replayed."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vlink.config import load_config
from vlink.errors import ConfigError
from vlink.runtime.protocol import BallMsg
from vlink.runtime.sources import (
    SOURCES,
    DefersNoise,
    Frame,
    FrameError,
    FrameSource,
    ShowsWorld,
    SourceUnavailable,
    frames,
    make_frame_source,
)

H, W = 24, 32
K = np.array([[30.0, 0.0, 15.5], [0.0, 30.0, 11.5], [0.0, 0.0, 1.0]])
Q0 = (0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0)
BALL = BallMsg("blue_ball", (0.6, -0.1, 0.45), 0.06)


def _ok() -> dict:
    return {
        "stamp_s": 0.5,
        "rgb": np.zeros((H, W, 3), np.uint8),
        "depth_m": np.ones((H, W), np.float32),
        "K": K,
        "T_world_cam": np.eye(4),
    }


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("rgb", np.zeros((H, W, 3), np.float32), r"Frame\.rgb must be uint8, got float32"),
        ("rgb", np.zeros((H, W), np.uint8), r"Frame\.rgb must have shape \(H, W, 3\)"),
        ("rgb", np.zeros((H, W, 4), np.uint8), r"Frame\.rgb must have shape \(H, W, 3\)"),
        ("depth_m", np.ones((H, W), np.float64), r"Frame\.depth_m must be float32"),
        ("depth_m", np.ones((H, W, 1), np.float32), r"Frame\.depth_m must have shape \(H, W\)"),
        ("depth_m", np.ones((H, W - 1), np.float32), r"Frame\.depth_m .* differ in size"),
        ("depth_m", [[1.0]], r"Frame\.depth_m must have shape \(H, W\), got list"),
        ("K", K.T, r"Frame\.K"),
        ("K", np.eye(2), r"Frame\.K must have shape \(3, 3\)"),
        ("T_world_cam", np.diag([2.0, 1, 1, 1]), r"Frame\.T_world_cam"),
        ("T_world_cam", np.eye(3), r"Frame\.T_world_cam must have shape \(4, 4\)"),
        ("stamp_s", float("nan"), r"Frame\.stamp_s must be finite"),
        ("stamp_s", "noon", r"Frame\.stamp_s must be a time in seconds"),
    ],
)
def test_a_frame_with_a_wrong_field_is_refused_naming_it(field, value, message):
    with pytest.raises(FrameError, match=message):
        Frame(**{**_ok(), field: value})


def test_a_frame_is_read_only_where_it_is_checked():
    f = Frame(**_ok())
    assert f.size == (W, H) and f.stamp_s == 0.5
    with pytest.raises(ValueError):
        f.K[0, 0] = 1.0
    with pytest.raises(AttributeError):
        f.stamp_s = 1.0  # type: ignore[misc]


def test_an_unknown_source_type_is_one_line_naming_the_registered_ones():
    from vlink.study.config import TeleopConfig

    with pytest.raises(ConfigError, match=r"unknown frame source type 'lidar'; registered: kin"):
        make_frame_source({"type": "lidar"})
    with pytest.raises(ConfigError, match=r"perception\.detector\.source.*'lidar'.*'kinect_sim'"):
        load_config(TeleopConfig, None, ["perception.detector.source.type=lidar"])
    with pytest.raises(ConfigError, match=r"split: Field required"):
        make_frame_source({"type": "replay_dataset"})


def _write_split(root, frames_in: list[Frame]) -> None:
    """A two-frame ``vlink synth``-style split (rgb/, depth/ mm PNGs, annotations.json)."""
    from vlink.data.dataset import write_depth_png, write_rgb_png

    images, anns = [], []
    for i, f in enumerate(frames_in):
        write_rgb_png(root / "rgb" / f"{i:06d}.png", f.rgb)
        write_depth_png(root / "depth" / f"{i:06d}.png", f.depth_m)
        images.append({"id": i, "file_name": f"rgb/{i:06d}.png", "depth_file":
                       f"depth/{i:06d}.png", "width": f.size[0], "height": f.size[1],
                       "K": f.K.tolist(), "T_world_cam": f.T_world_cam.tolist()})  # fmt: skip
        anns.append({"id": i, "image_id": i, "category_id": 0, "bbox": [10, 10, 20, 20],
                     "center_cam": [0, 0, 1], "center_world": list(BALL.center_world),
                     "radius": BALL.radius})  # fmt: skip
    coco = {"images": images, "annotations": anns, "categories": [{"id": 0, "name": "blue_ball"}]}
    (root / "annotations.json").write_text(json.dumps(coco))


@pytest.fixture(scope="module")
def rendered() -> list[Frame]:
    """Two frames of the simulated Kinect (clean depth), the ball moved between them."""
    src = make_frame_source({"type": "kinect_sim", "depth_noise": True}, np.random.default_rng(0))
    src.open()
    out = []
    for i in range(2):
        src.show(i / 30, Q0, [BallMsg("blue_ball", (0.6, -0.1 + 0.05 * i, 0.45), 0.06)])
        out.append(src.read())
    return out


@pytest.fixture(scope="module")
def recording(tmp_path_factory, rendered):
    """A two-frame recording written by the recorder, as a replay reads it."""
    from vlink.study.recorder import EpisodeRecorder, obstacle_rows, truth_rows

    root = tmp_path_factory.mktemp("rec") / "rec"
    H0, W0 = rendered[0].depth_m.shape
    with EpisodeRecorder(root, fps=30, image_hw=(H0, W0), max_obstacles=2) as rec:
        for f in rendered:
            rec.add(rgb=f.rgb, depth_m=f.depth_m, q=np.array(Q0), master_twist=np.zeros(6),
                    qdot_cmd=np.zeros(7), obstacles=obstacle_rows([], 2), force=np.zeros(3),
                    active=False, task="reach", stamp_s=f.stamp_s, K=f.K,
                    T_world_cam=f.T_world_cam,
                    truth=truth_rows([(np.array(BALL.center_world), BALL.radius)], 2))  # fmt: skip
    return root


def test_every_registered_source_builds_from_its_config_and_gives_frames(
    tmp_path, rendered, recording
):
    """Walks the registry: a source registered without an example here fails the test."""
    pytest.importorskip("pyrealsense2")
    from test_runtime_realsense import T_WORLD_CAM, write_bag

    _write_split(tmp_path, rendered)
    write_bag(tmp_path / "t.bag")
    examples = {
        "kinect_sim": {"type": "kinect_sim"},
        "replay_dataset": {"type": "replay_dataset", "split": str(tmp_path), "rate_hz": 15},
        "replay_lerobot": {"type": "replay_lerobot", "root": str(recording)},
        "realsense": {
            "type": "realsense",
            "bag": str(tmp_path / "t.bag"),
            "T_world_cam": T_WORLD_CAM.tolist(),
        },
    }
    assert sorted(examples) == sorted(SOURCES.names())
    counts = {}
    for name, cfg in examples.items():
        src = make_frame_source(cfg, np.random.default_rng(0))
        assert isinstance(src, FrameSource), name
        src.open()
        if isinstance(src, ShowsWorld):
            src.show(0.0, Q0, [BALL])
            got = [src.read()]
        else:
            got = list(frames(src))
        src.close()
        assert all(isinstance(f, Frame) for f in got), name
        counts[name] = len(got)
    assert counts == {"kinect_sim": 1, "replay_dataset": 2, "replay_lerobot": 2, "realsense": 12}


def test_a_split_replays_its_frames_depth_to_the_millimetre(tmp_path, rendered):
    _write_split(tmp_path, rendered)
    src = make_frame_source({"type": "replay_dataset", "split": str(tmp_path), "rate_hz": 15})
    got = list(frames(src))
    assert [f.stamp_s for f in got] == [0.0, 1 / 15]
    for f, want in zip(got, rendered, strict=True):
        np.testing.assert_array_equal(f.rgb, want.rgb)
        np.testing.assert_allclose(f.depth_m, want.depth_m, atol=0.0005 + 1e-6)
        np.testing.assert_array_equal(f.K, want.K)
        np.testing.assert_array_equal(f.T_world_cam, want.T_world_cam)
    assert src.labels[0].radius == BALL.radius
    with pytest.raises(SourceUnavailable, match=r"replay_dataset: .* is not a dataset split"):
        make_frame_source({"type": "replay_dataset", "split": str(tmp_path / "no")}).open()


def test_a_recording_replays_the_frames_exactly(recording, rendered):
    src = make_frame_source({"type": "replay_lerobot", "root": str(recording)})
    got = list(frames(src))
    for f, want in zip(got, rendered, strict=True):
        assert f.stamp_s == want.stamp_s  # float64, not LeRobot's float32 axis
        np.testing.assert_array_equal(f.rgb, want.rgb)
        np.testing.assert_array_equal(f.depth_m, want.depth_m)
        np.testing.assert_array_equal(f.K, want.K)
        np.testing.assert_array_equal(f.T_world_cam, want.T_world_cam)
    np.testing.assert_array_equal(src.truth, [[*BALL.center_world, BALL.radius]])
    assert src.episode == 0
    with pytest.raises(SourceUnavailable, match=r"has episodes 0\.\.0, not 3"):
        make_frame_source(
            {"type": "replay_lerobot", "root": str(recording), "episodes": [3]}
        ).open()
    with pytest.raises(SourceUnavailable, match="is not a recording"):
        make_frame_source({"type": "replay_lerobot", "root": str(recording / "meta")}).open()


def test_the_simulated_kinect_adds_its_noise_only_in_the_windows_asked_for():
    """The deferred noise changes depth inside each box + 8 px and nowhere else; with
    full-frame noise the frame already has it and finish() leaves it alone."""
    src = make_frame_source({"type": "kinect_sim"}, np.random.default_rng(1))
    assert isinstance(src, DefersNoise)
    src.show(0.0, Q0, [BALL])
    clean = src.read()
    box = np.array([200.0, 150.0, 260.0, 210.0])
    noisy = src.finish(clean, [box])
    changed = noisy.depth_m != clean.depth_m
    v, u = np.nonzero(changed)
    assert changed.sum() > 100
    assert u.min() >= 200 - 8 and u.max() < 260 + 8 and v.min() >= 150 - 8 and v.max() < 210 + 8
    src.full_noise = True
    src.show(0.0, Q0, [BALL])
    full = src.read()
    assert (full.depth_m != clean.depth_m).sum() > 10 * changed.sum()  # noise everywhere
    assert src.finish(full, [box]) is full
    with pytest.raises(Exception, match="read\\(\\) before show\\(\\)"):
        src.read()


def test_the_package_exports_what_it_lists_without_loading_the_vendors():
    import subprocess
    import sys

    import vlink.runtime.sources as sources

    assert all(getattr(sources, name) is not None for name in sources.__all__)
    code = (
        "import sys, vlink.runtime.sources\n"
        "print(sorted(m for m in ('pybullet', 'lerobot', 'pyrealsense2') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
