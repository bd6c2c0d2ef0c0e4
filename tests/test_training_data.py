"""Training splits joined end to end (``extra_train``), and the scene-overlap guard."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vlink.data.dataset import DatasetSplit
from vlink.errors import DataError
from vlink.training.augment import AugmentConfig
from vlink.training.data import BallDataset, check_disjoint, held_out_splits
from vlink.training.toy_data import write_toy_split


def _split(root, n, seed, frame0=None, dataset_seed=None):
    """A toy split; with ``frame0`` its images carry frame indices frame0.. like synth's."""
    write_toy_split(root, n, np.random.default_rng(seed), size=(96, 80), empty_every=3)
    if frame0 is not None:
        ann = root / "annotations.json"
        coco = json.loads(ann.read_text())
        for k, im in enumerate(coco["images"]):
            im["frame_index"] = frame0 + k
        ann.write_text(json.dumps(coco))
    if dataset_seed is not None:
        (root.parent / "dataset.yaml").write_text(f"seed: {dataset_seed}\n")
    return DatasetSplit(root)


def _same(a, b):
    (ia, ta), (ib, tb) = a, b
    return np.array_equal(ia, ib) and np.array_equal(ta, tb)


def test_a_join_serves_each_split_in_turn_and_one_split_is_unchanged(tmp_path):
    a = _split(tmp_path / "a" / "train", 5, 1)
    b = _split(tmp_path / "b" / "train", 4, 2)
    aug = AugmentConfig()
    joined = BallDataset([a, b], aug, seed=7)
    only_a, only_b = BallDataset(a, aug, seed=7), BallDataset([b], None)
    plain = BallDataset([a, b], None)
    assert len(joined) == 9 and len(BallDataset([a, b], limit=7)) == 7
    for i in range(5):  # a's samples, augmentation seeds included, as without the join
        assert _same(joined[i], only_a[i])
    for j in range(4):  # b's samples follow, unaugmented equal to b's own
        assert _same(plain[5 + j], only_b[j])
        assert joined.locate(5 + j) == (b, j)
    sizes = np.concatenate([BallDataset(s).box_sizes((96, 96)) for s in (a, b)])
    assert np.array_equal(plain.box_sizes((96, 96)), sizes)
    with pytest.raises(IndexError):
        joined.locate(9)


def test_a_shared_scene_between_training_and_held_out_splits_is_refused(tmp_path):
    train = _split(tmp_path / "s0" / "train", 4, 1, frame0=0, dataset_seed=0)
    val = _split(tmp_path / "s0" / "val", 2, 2, frame0=4, dataset_seed=0)
    other_seed = _split(tmp_path / "s1" / "train", 6, 3, frame0=0, dataset_seed=1)
    check_disjoint([train, other_seed], [val])  # same frame indices, another seed: fine
    # the same seed's frames 3-5, made by another run into another folder: frame 3 is in
    # train, frames 4 and 5 are val's
    again = _split(tmp_path / "s0b" / "train", 3, 4, frame0=3, dataset_seed=0)
    with pytest.raises(DataError, match=r"held-out split .*val.* shares 2 frame.*frame 4"):
        check_disjoint([other_seed, again], [val])
    with pytest.raises(DataError, match=r"training split .*s0b.* shares 1 frame.*frame 3"):
        check_disjoint([train, again], [])
    with pytest.raises(DataError, match="twice a training split"):
        check_disjoint([other_seed, DatasetSplit(tmp_path / "s1" / "train")], [])
    assert [s.root.name for s in held_out_splits(tmp_path / "s0")] == ["val"]


def test_a_root_of_symlinked_splits_keeps_each_splits_own_seed(tmp_path):
    _split(tmp_path / "s0" / "val", 2, 2, frame0=4, dataset_seed=0)
    _split(tmp_path / "s1" / "train", 6, 3, frame0=0, dataset_seed=1)
    _split(tmp_path / "s0b" / "train", 3, 4, frame0=3, dataset_seed=0)
    mix = tmp_path / "mix"  # no dataset.yaml of its own: one run's train, another's val
    mix.mkdir()
    (mix / "val").symlink_to(tmp_path / "s0" / "val")
    (mix / "train").symlink_to(tmp_path / "s1" / "train")
    check_disjoint([DatasetSplit(mix / "train")], held_out_splits(mix))  # seeds 1 and 0
    (mix / "train").unlink()
    (mix / "train").symlink_to(tmp_path / "s0b" / "train")  # seed 0, frames 3-5
    with pytest.raises(DataError, match=r"held-out split .*mix/val.* shares 2 frame"):
        check_disjoint([DatasetSplit(mix / "train")], held_out_splits(mix))


def test_the_seed_comes_from_config_yaml_of_an_unfinished_run_and_is_never_guessed(tmp_path):
    val = _split(tmp_path / "s0" / "val", 2, 2, frame0=4, dataset_seed=0)
    # an unfinished vlink synth run: config.yaml (written first), no dataset.yaml yet
    part = _split(tmp_path / "part" / "train", 3, 4, frame0=3)
    (tmp_path / "part" / "config.yaml").write_text("seed: 0\nframes: 6\n")
    with pytest.raises(DataError, match="shares 2 frame"):
        check_disjoint([part], [val])
    (tmp_path / "part" / "config.yaml").unlink()  # frame indices of an unknown seed
    with pytest.raises(DataError, match=r"frame indices but no dataset.yaml or config.yaml"):
        check_disjoint([part], [val])
    (tmp_path / "part" / "dataset.yaml").write_bytes(b"seed: \xff\xfe\n")
    with pytest.raises(DataError, match=r"cannot read the dataset seed from .*dataset.yaml"):
        check_disjoint([part], [val])


def test_held_out_splits_skip_a_damaged_test_split_but_not_a_damaged_val(tmp_path):
    _split(tmp_path / "d" / "val", 2, 1)
    (tmp_path / "d" / "test").mkdir(parents=True)
    (tmp_path / "d" / "test" / "annotations.json").write_text("{not json")
    assert [s.root.name for s in held_out_splits(tmp_path / "d")] == ["val"]
    (tmp_path / "d" / "val" / "annotations.json").write_text("{not json")
    with pytest.raises(DataError, match="not valid JSON"):
        held_out_splits(tmp_path / "d")


def test_only_splits_that_hold_samples_of_the_join_count_as_used(tmp_path):
    a = _split(tmp_path / "a" / "train", 5, 1)
    b = _split(tmp_path / "b" / "train", 4, 2)
    assert BallDataset([a, b]).n_splits_used == 2
    assert BallDataset([a, b], limit=5).n_splits_used == 1  # limit_train cut b off
    assert BallDataset([a], limit=3).n_splits_used == 1


def test_the_scenes_a_run_trains_on_are_recorded_and_recognised_in_another_folder(tmp_path):
    """The record a checkpoint keeps (vlink.data.scenes) holds the (seed, frame index) of
    exactly the images trained on, ``limit_train`` cutting the join as BallDataset does, and
    a split of another folder holding some of those scenes is counted."""
    from vlink.data.scenes import scenes_seen, trained_scenes

    a = _split(tmp_path / "s0" / "train", 5, 1, frame0=0, dataset_seed=0)
    b = _split(tmp_path / "s2" / "train", 4, 2, frame0=10, dataset_seed=2)
    plain = _split(tmp_path / "plain" / "train", 3, 3)  # not synth's: names no scene
    assert trained_scenes([a, b, plain]) == {"0": [[0, 5]], "2": [[10, 14]]}
    record = trained_scenes([a, b, plain], limit=7)  # a's 5, then b's first 2
    assert record == {"0": [[0, 5]], "2": [[10, 12]]}
    assert trained_scenes([a, b], limit=3) == {"0": [[0, 3]]}
    # a smaller dataset of seed 2 made elsewhere: its frames 11-13, two of them trained on
    again = _split(tmp_path / "s2b" / "test", 3, 4, frame0=11, dataset_seed=2)
    assert scenes_seen(again, record) == 1
    assert scenes_seen(again, trained_scenes([a, b])) == 3
    other_seed = _split(tmp_path / "s5" / "test", 3, 4, frame0=0, dataset_seed=5)
    assert scenes_seen(other_seed, record) == 0
    assert scenes_seen(plain, record) is None and scenes_seen(a, None) is None
