"""Recordings follow LeRobot's conventions: lerobot's own ``dataset_to_policy_features``
finds the camera under ``observation.images.*``, the state under ``observation.state``
and one action under ``action`` (offline: nothing reaches the network)."""

from __future__ import annotations

import numpy as np

from vlink.study.recorder import EpisodeRecorder, features, load_dataset, obstacle_rows

H, W = 24, 32


def _policy_features(spec: dict) -> dict:
    from lerobot.configs.types import FeatureType
    from lerobot.datasets.utils import dataset_to_policy_features

    by_type: dict = {}
    for key, ft in dataset_to_policy_features(spec).items():
        by_type.setdefault(ft.type, {})[key] = tuple(ft.shape)
    return {
        "visual": by_type.get(FeatureType.VISUAL, {}),
        "action": by_type.get(FeatureType.ACTION, {}),
        "state": by_type.get(FeatureType.STATE, {}),
    }


def test_the_feature_spec_has_one_action_the_state_and_the_camera():
    pf = _policy_features(features((H, W), n_joints=7))
    assert pf["action"] == {"action": (7,)}  # one action: the policy's output
    assert pf["visual"] == {"observation.images.kinect": (3, H, W)}
    assert pf["state"]["observation.state"] == (7,)


def test_a_recorded_dataset_reads_back_with_lerobots_mapping_and_an_action(tmp_path):
    rng = np.random.default_rng(0)
    with EpisodeRecorder(tmp_path / "rec", fps=30, image_hw=(H, W), max_obstacles=2) as rec:
        for i in range(3):
            rec.add(
                rgb=rng.integers(0, 256, (H, W, 3), dtype=np.uint8),
                depth_m=np.full((H, W), 1.5, np.float32),
                q=np.zeros(7),
                master_twist=np.array([0.1, 0, 0, 0, 0, 0]),
                qdot_cmd=np.full(7, 0.01 * i),
                obstacles=obstacle_rows([], 2),
                force=np.zeros(3),
                active=False,
                task="reach the red ball",
                stamp_s=i / 30,
            )
    ds = load_dataset(tmp_path / "rec")
    pf = _policy_features(ds.meta.features)
    assert pf["action"] == {"action": (7,)}
    assert "observation.images.kinect" in pf["visual"] and "observation.state" in pf["state"]
    item = ds[2]
    np.testing.assert_allclose(item["action"].numpy(), np.full(7, 0.02), atol=1e-7)
    np.testing.assert_allclose(item["master.twist"].numpy(), [0.1, 0, 0, 0, 0, 0], atol=1e-7)
