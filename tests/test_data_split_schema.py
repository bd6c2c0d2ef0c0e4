"""A split that ``vlink synth`` did not write, or whose files disagree with its
annotations.json, is refused in one line where it is opened or read, never half-used."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from vlink.data.dataset import DatasetSplit
from vlink.errors import DataError
from vlink.training.toy_data import write_toy_split


@pytest.fixture
def split(tmp_path):
    return write_toy_split(tmp_path / "s", 3, np.random.default_rng(0), size=(96, 80))


def _edit(root, change) -> None:
    ann = root / "annotations.json"
    coco = json.loads(ann.read_text())
    ann.write_text(json.dumps(change(coco)))


def _drop(items: str, key: str):
    def change(coco):
        del coco[items][0][key]
        return coco

    return change


def test_the_toy_split_opens_and_reads(split):
    frame = DatasetSplit(split)[0]
    assert frame.rgb.shape == (80, 96, 3) and frame.depth_m.shape == (80, 96)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda coco: None, r"holds NoneType, not a COCO object"),
        (lambda coco: [coco], r"holds list, not a COCO object"),
        (lambda coco: {**coco, "images": {}}, r"'images' is not a list"),
        (_drop("images", "depth_file"), r"not a vlink synth split: images\[0\] lacks 'depth_file'"),
        (_drop("images", "K"), r"images\[0\] lacks 'K'"),
        (_drop("annotations", "bbox"), r"annotations\[0\] lacks 'bbox'"),
        (_drop("annotations", "center_cam"), r"annotations\[0\] lacks 'center_cam'"),
        (_drop("categories", "name"), r"categories\[0\] lacks 'name'"),
    ],
)
def test_a_split_not_written_by_synth_is_refused_when_opened(split, change, message):
    _edit(split, change)
    with pytest.raises(DataError, match=message):
        DatasetSplit(split)


def test_a_box_that_is_not_four_numbers_or_of_an_unknown_class_is_refused(split):
    def short_box(coco):
        coco["annotations"][0]["bbox"] = [1, 2, 3]
        return coco

    _edit(split, short_box)
    with pytest.raises(DataError, match=r"annotations\[0\]'s bbox is not \[x, y, w, h\]"):
        DatasetSplit(split)

    def unknown_class(coco):
        coco["annotations"][0]["bbox"] = [1, 2, 3, 4]
        coco["annotations"][0]["category_id"] = 9
        return coco

    _edit(split, unknown_class)
    with pytest.raises(DataError, match=r"category_id 9, which no category defines"):
        DatasetSplit(split)


def _set(items: str, key: str, value, n: int = 0):
    def change(coco):
        coco[items][n][key] = value
        return coco

    return change


def _twice(items: str):
    def change(coco):
        coco[items].append(dict(coco[items][0]))
        return coco

    return change


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (_set("annotations", "bbox", [None, 2, 3, 4]), r"bbox is not \[x, y, w, h\] of finite"),
        (_set("annotations", "bbox", ["a", 2, 3, 4]), r"bbox is not \[x, y, w, h\] of finite"),
        (_set("annotations", "bbox", [1, 2, float("nan"), 4]), "of finite numbers"),
        (_set("annotations", "bbox", [10, 10, -5, 4]), "not a box of positive size inside its"),
        (_set("annotations", "bbox", [90, 10, 50, 4]), r"inside its 96x80 image"),  # past x
        (_set("annotations", "bbox", [600, 100, 50, 50]), r"inside its 96x80 image"),  # outside
        (_set("annotations", "category_id", [1]), r"category_id is not a whole number"),
        (_set("annotations", "image_id", [0]), r"image_id names no image of the split"),
        (_set("annotations", "image_id", 999), r"image_id names no image of the split, got 999"),
        (_set("annotations", "radius", "big"), r"radius is not a positive number \[m\]"),
        (_set("annotations", "radius", 0), r"radius is not a positive number"),
        (_set("annotations", "iscrowd", "no"), r"iscrowd is not 0 or 1"),
        (_set("annotations", "center_cam", [1, 2]), r"center_cam is not 3 finite numbers"),
        (_set("annotations", "visible_fraction", None), r"visible_fraction is not a number"),
        (_set("images", "file_name", None), r"images\[0\]'s file_name is not a file name"),
        (_set("images", "width", "512"), r"width is not a positive whole number of pixels"),
        (_set("images", "K", [[1, 0, 0], [0, 1, 0]]), r"K is not 3x3 finite numbers"),
        (_set("images", "T_world_cam", None), r"T_world_cam is not 4x4"),
        (_set("images", "frame_index", -1), r"frame_index is not a whole number >= 0"),
        (_set("images", "id", True), r"images\[0\]'s id is not a whole number of its own"),
        (_twice("images"), r"images\[3\]'s id is not a whole number of its own"),
        (_twice("annotations"), r"'s id is not a whole number of its own"),
        (_twice("categories"), r"'s id is not a whole number of its own"),
        (_set("annotations", "category_id", "1"), r"category_id is not a whole number"),
        (_set("annotations", "bbox", [-1, 2, 3, 4]), "not a box of positive size inside"),
        (_set("images", "K", [[50, 0, 0], [0, 50, 0], [48, 40, 1]]), r"images\[0\]'s K must be"),
        (
            _set("images", "T_world_cam", [[2, 0, 0, 0], [0, 2, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1]]),
            r"images\[0\]'s T_world_cam's rotation part is not a rotation",
        ),
    ],
)
def test_a_value_of_the_wrong_type_shape_or_range_is_refused_when_opened(split, change, message):
    """A wrong value had surfaced as a TypeError or an IndexError in show, val or eval-loc,
    or been scored without a word (a box of negative width, a duplicated image)."""
    _edit(split, change)
    with pytest.raises(DataError, match=message) as err:
        DatasetSplit(split)
    assert "\n" not in str(err.value)


def test_whole_numbers_written_as_floats_and_boxes_at_the_border_are_taken(split):
    """Other JSON writers give 96.0 for 96; a box may reach the border by half a pixel."""

    def floats(coco):
        im = coco["images"][0]
        im["width"], im["height"], im["id"] = float(im["width"]), float(im["height"]), im["id"]
        for a in coco["annotations"]:
            a["image_id"] = float(a["image_id"])
        a = coco["annotations"][0]
        a["category_id"] = float(a["category_id"])
        a["bbox"] = [-0.4, -0.4, a["bbox"][2], a["bbox"][3]]
        return coco

    _edit(split, floats)
    frame = DatasetSplit(split)[0]
    assert frame.rgb.shape == (80, 96, 3) and frame.labels


@pytest.mark.parametrize("kind", ["rgb", "depth"])
def test_an_image_resized_after_labelling_is_refused_when_read(split, kind):
    """Its boxes (pixels of the annotated size) would land on the wrong pixels."""
    path = split / kind / "000000.png"
    small = cv2.resize(cv2.imread(str(path), cv2.IMREAD_UNCHANGED), (48, 40))
    assert cv2.imwrite(str(path), small)
    ds = DatasetSplit(split)
    read = ds.read_rgb if kind == "rgb" else ds.read_depth
    with pytest.raises(
        DataError, match=rf"{kind}/000000.png' is 48x40 px, but .* says image .* is 96x80"
    ):
        read(0)
    read(1)  # the others are unharmed


def test_a_mixed_up_path_is_named_with_what_to_give_instead(tmp_path, capsys):
    """A split given where its dataset is wanted (train adds train/ to --data), a dataset
    where a split is wanted, and a path that does not exist: each says which it is."""
    from vlink.cli import main

    root = tmp_path / "balls"
    for name in ("train", "val"):
        write_toy_split(root / name, 1, np.random.default_rng(0), size=(64, 48))
    cases = [
        (root / "train" / "train", f"but '{root / 'train'}' is: give that where a split is"),
        (root / "val" / "annotations.json", f"its dataset folder '{root}' where a dataset is"),
        (root, f"but a dataset: give one of its splits, {root / 'train'}, {root / 'val'}"),
        (tmp_path / "nope", "is not a dataset split: it does not exist"),
        (tmp_path, "is not a dataset split: no annotations.json"),
    ]
    for path, says in cases:
        with pytest.raises(DataError, match="is not a dataset split") as e:
            DatasetSplit(path)
        assert says in str(e.value), str(e.value)
    assert main(["train", "--data", str(root / "train"), "--out", str(tmp_path / "run")]) == 2
    assert f"its dataset folder '{root}' where a dataset is (train" in capsys.readouterr().err
