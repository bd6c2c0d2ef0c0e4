"""Recording to LeRobot: two short episodes written, loaded back offline, values checked."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest

from vlink.errors import DataError
from vlink.study.recorder import EpisodeRecorder, load_dataset, obstacle_rows

H, W = 24, 32  # tiny frames keep the test fast; the shapes are parameters of the recorder


def _frame(ep: int, i: int) -> dict:
    rng = np.random.default_rng(100 * ep + i)
    return {
        "rgb": rng.integers(0, 256, (H, W, 3), dtype=np.uint8),
        "depth_m": rng.uniform(0.5, 4.5, (H, W)).astype(np.float32),
        "q": np.linspace(-1, 1, 7) + i,
        "master_twist": np.array([0.1, 0, 0, 0, 0, 0]) * i,
        "qdot_cmd": np.full(7, 0.01 * i),
        "obstacles": obstacle_rows([(np.array([0.6, 0.1, 0.05 + i]), 0.05, 0.004)], 2),
        "force": np.array([-1.0 * i, 0, 0]),
        "active": i % 2 == 1,
        "task": f"reach goal {ep}",
        "stamp_s": i / 30,
    }


def test_record_two_episodes_and_load_offline(tmp_path):
    root = tmp_path / "rec"
    lengths = (3, 4)
    with EpisodeRecorder(root, fps=30, image_hw=(H, W), max_obstacles=2) as rec:
        for ep, n in enumerate(lengths):
            for i in range(n):
                rec.add(**_frame(ep, i))
            rec.end_episode()
    assert rec.n_episodes == 2 and rec.n_frames == 7
    assert os.environ["HF_HUB_OFFLINE"] == "1"

    ds = load_dataset(root)
    assert ds.num_episodes == 2 and len(ds) == sum(lengths)
    k = 0
    for ep, n in enumerate(lengths):
        for i in range(n):
            item, want = ds[k], _frame(ep, i)
            k += 1
            assert int(item["episode_index"]) == ep and int(item["frame_index"]) == i
            assert item["task"] == want["task"]
            img = item["observation.images.kinect"].numpy()  # (3, H, W) float in [0, 1]
            assert img.shape == (3, H, W)
            np.testing.assert_allclose(img.transpose(1, 2, 0) * 255, want["rgb"], atol=0.5)
            np.testing.assert_array_equal(item["observation.depth"].numpy(), want["depth_m"])
            np.testing.assert_allclose(item["observation.state"].numpy(), want["q"], atol=1e-6)
            np.testing.assert_allclose(item["master.twist"].numpy(), want["master_twist"])
            np.testing.assert_allclose(item["action"].numpy(), want["qdot_cmd"], atol=1e-7)
            np.testing.assert_allclose(item["feedback.force"].numpy(), want["force"])
            obs = item["observation.obstacles"].numpy()
            assert obs.shape == (2, 6)
            np.testing.assert_allclose(obs, want["obstacles"])
            assert bool(item["shared.active"]) == want["active"]
            assert abs(float(item["timestamp"]) - i / 30) < 1e-6
            assert float(item["observation.stamp"]) == np.float32(i / 30)


def test_the_same_episodes_give_the_same_bytes(tmp_path):
    """Two recordings of the same frames into the same folder are byte-identical, every file.
    (The data parquet's schema metadata holds the fingerprint that datasets hashes from the
    table it writes, image paths included: a recording into another folder differs there.)"""
    root = tmp_path / "rec"

    def record():
        with EpisodeRecorder(root, fps=30, image_hw=(H, W), max_obstacles=2) as rec:
            for ep, n in enumerate((2, 3)):
                for i in range(n):
                    rec.add(**_frame(ep, i))
                rec.end_episode()
        files = {
            p.relative_to(root): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
        }
        shutil.rmtree(root)
        return files

    a, b = record(), record()
    assert any(p.suffix == ".parquet" for p in a) and a.keys() == b.keys()
    assert [p for p in a if a[p] != b[p]] == []


def test_obstacle_rows_hold_centre_radius_sigma_and_valid_in_that_order():
    """The row layout the recorder's features document, against numbers written out (the
    round-trip test builds its input and its expectation with this same function)."""
    rows = obstacle_rows([(np.array([0.6, 0.1, 0.05]), 0.07, 0.004)] * 3, 2)
    want = np.array([[0.6, 0.1, 0.05, 0.07, 0.004, 1.0]] * 2, dtype=np.float32)
    np.testing.assert_array_equal(rows, want)  # two rows kept of three
    np.testing.assert_array_equal(obstacle_rows([], 2), np.zeros((2, 6), np.float32))


def test_record_folder_must_be_new(tmp_path):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    with pytest.raises(DataError, match="not empty"):
        EpisodeRecorder(tmp_path / "full")
    (tmp_path / "file").write_text("")  # an empty file had been called "not empty"
    with pytest.raises(DataError, match=r"'.*file' is a file, not a folder"):
        EpisodeRecorder(tmp_path / "file")
    with pytest.raises(DataError, match="not a recorded"):
        load_dataset(tmp_path / "nothing")


def test_shape_mismatch_and_a_stamp_that_is_no_time_are_value_errors(tmp_path):
    rec = EpisodeRecorder(tmp_path / "r", image_hw=(H, W), max_obstacles=2)
    f = _frame(0, 0)
    f["rgb"] = f["rgb"][:-1]
    with pytest.raises(ValueError, match="do not match"):
        rec.add(**f)
    with pytest.raises(ValueError, match="frame stamp nan is not a finite time"):
        rec.add(**{**_frame(0, 0), "stamp_s": float("nan")})
    rec.close()


def test_record_real_episodes_with_the_detector_perception(tmp_path):
    """Two short real episodes (colour detector) recorded through the controller's hook."""
    from vlink.study.config import TeleopConfig
    from vlink.study.recorder import record_episodes

    cfg = TeleopConfig.model_validate(
        {"episode": {"time_limit_s": 0.5}, "perception": {"detector": {"detector_kind": "color"}}}
    )
    rec = record_episodes(cfg, tmp_path / "rec", 2)
    ds = load_dataset(tmp_path / "rec")
    assert ds.num_episodes == 2 and len(ds) == rec.n_frames
    assert 2 * 14 <= len(ds) <= 2 * 16  # 0.5 s at 30 Hz per episode
    item = ds[len(ds) - 1]
    assert item["observation.images.kinect"].shape == (3, 424, 512)
    assert item["observation.depth"].shape == (424, 512)
    assert float(item["observation.depth"].max()) > 0.5  # real metric depth
    obs = item["observation.obstacles"].numpy()
    if not (obs[0, 5] == 1.0 and 0.03 < obs[0, 3] < 0.1):  # the blue ball, tracked
        from vlink.runtime.perception import _VIEWS

        valid = [float(ds[k]["observation.obstacles"][0, 5]) for k in range(len(ds))]
        renderers = [v.client.renderer for v in _VIEWS.values()]
        pytest.fail(f"last frame {obs[0]}; renderers {renderers}; valid flags {valid}")
    assert item["task"].startswith("reach the ")
    for k in range(len(ds)):  # no frame lost: the frames' stamps are LeRobot's time axis
        assert abs(float(ds[k]["observation.stamp"]) - float(ds[k]["timestamp"])) < 1e-5


def test_frames_lost_keep_their_time_in_the_stamp(tmp_path):
    """With 30 % of the Kinect frames lost, ``observation.stamp`` keeps the time each frame
    was taken, on the 30 Hz grid with gaps, while LeRobot's ``timestamp`` closes them up."""
    from vlink.study.config import TeleopConfig
    from vlink.study.recorder import record_episodes

    cfg = TeleopConfig.model_validate(
        {
            "episode": {"time_limit_s": 0.5},
            "perception": {"detector": {"detector_kind": "color", "faults": {"drop_frac": 0.3}}},
        }
    )
    rec = record_episodes(cfg, tmp_path / "rec", 1)
    ds = load_dataset(tmp_path / "rec")
    stamps = np.array([float(ds[k]["observation.stamp"]) for k in range(len(ds))])
    lerobot_t = np.array([float(ds[k]["timestamp"]) for k in range(len(ds))])
    ticks = stamps * 30
    np.testing.assert_allclose(ticks, np.round(ticks), atol=1e-3)  # on the camera's grid
    gaps = np.diff(np.round(ticks).astype(int))
    assert (gaps >= 1).all() and (gaps > 1).any(), gaps  # increasing, with the losses' gaps
    assert len(ds) == rec.n_frames < 16  # lost frames wrote no row
    np.testing.assert_allclose(lerobot_t, np.arange(len(ds)) / 30, atol=1e-5)
    assert stamps[-1] > lerobot_t[-1] + 1.5 / 30  # the time LeRobot's axis lost


def test_vlink_run_record_writes_a_loadable_dataset(tmp_path, capsys):
    """``vlink run --record`` end to end: the CLI, the episode hook and an offline load."""
    from vlink.cli import main

    argv = [
        "run", "--perception", "detector", "--episodes", "1", "--workers", "1",
        "--record", str(tmp_path / "rec"), "--out", str(tmp_path / "out"),
        "episode.time_limit_s=0.4", "perception.detector.detector_kind=color",
    ]  # fmt: skip
    assert main(argv) == 0
    ds = load_dataset(tmp_path / "rec")
    assert ds.num_episodes == 1 and 10 <= len(ds) <= 14  # 0.4 s at 30 Hz
    assert (tmp_path / "out" / "summary.json").is_file()
    assert main(["run", "--record", str(tmp_path / "r2"), "--out", str(tmp_path / "o2")]) == 2
    assert "--record needs --perception detector" in capsys.readouterr().err


def test_an_episode_that_fails_part_way_is_not_saved_and_those_before_it_are(tmp_path, monkeypatch):
    import vlink.study.episode as episode_mod
    from vlink.study.config import TeleopConfig
    from vlink.study.recorder import record_episodes

    real = episode_mod.run_episode
    calls = []

    def dies_in_episode_2(*args, on_step=None, **kw):
        calls.append(1)

        def step(t, *a):
            on_step(t, *a)
            if len(calls) == 2 and t > 0.2:
                raise RuntimeError("the simulation died")

        return real(*args, on_step=step, **kw)

    monkeypatch.setattr(episode_mod, "run_episode", dies_in_episode_2)
    cfg = TeleopConfig.model_validate(
        {"episode": {"time_limit_s": 0.4}, "perception": {"detector": {"detector_kind": "color"}}}
    )
    with pytest.raises(RuntimeError, match="simulation died"):
        record_episodes(cfg, tmp_path / "rec", 3)
    ds = load_dataset(tmp_path / "rec")
    assert ds.num_episodes == 1 and 10 <= len(ds) <= 14  # episode 1 whole, nothing of 2


def test_a_recording_needs_a_whole_frame_rate(tmp_path):
    from vlink.errors import ConfigError
    from vlink.study.config import TeleopConfig
    from vlink.study.recorder import record_episodes

    cfg = TeleopConfig.model_validate(
        {"perception": {"detector": {"detector_kind": "color", "rate_hz": 0.4}}}
    )
    with pytest.raises(ConfigError, match=r"rate_hz=0\.4: a recording needs a whole number"):
        record_episodes(cfg, tmp_path / "rec", 1)
    assert not (tmp_path / "rec").exists()


def test_a_used_record_folder_is_refused_before_the_study_runs(tmp_path, capsys):
    from vlink.cli import main

    (tmp_path / "rec").mkdir()
    (tmp_path / "rec" / "x").write_text("x")
    argv = ["run", "--perception", "detector", "--episodes", "1", "--record",
            str(tmp_path / "rec"), "--out", str(tmp_path / "out")]  # fmt: skip
    assert main(argv) == 2
    assert "not empty" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # no episode was run
    argv[argv.index(str(tmp_path / "rec"))] = str(tmp_path / "new")
    assert main([*argv, "perception.detector={rate_hz: 12.5}"]) == 2
    assert "a recording needs a whole number" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_record_folder_that_cannot_be_made_or_is_the_study_s_is_refused_first(tmp_path, capsys):
    """Before the study: a folder under a file, and the study's own --out (its config.yaml
    and report would fill it before the recording starts)."""
    from vlink.cli import main

    (tmp_path / "v1.json").write_text("{}")
    out = tmp_path / "study" / "out"
    base = ["run", "--perception", "detector", "--episodes", "1", "--out", str(out)]
    assert main([*base, "--record", str(tmp_path / "v1.json" / "rec")]) == 2
    assert "cannot create output folder" in capsys.readouterr().err
    for record in (out, out.parent):
        assert main([*base, "--record", str(record)]) == 2
        assert "holds the study's --out" in capsys.readouterr().err
    assert not out.exists()  # no episode was run
