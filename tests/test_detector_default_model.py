"""The shipped model (models/yolov2_balls.onnx) on frames synthesised now, never seen before.

Fresh frames come from ``vlink synth`` with the default config (65 % of the balls on the
table: the model before this one, trained on scenes in which every ball floated, found 14 of
these frames' 21 blue balls) and a seed no shipped dataset used (777);
recall and precision on blue_ball (the paper's obstacle) are counted at the model's
operating threshold with IoU >= 0.5, balls marked iscrowd (too few visible pixels) neither
counted as missed nor as false positives."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from vlink.jobs import default_path

MODEL = default_path("models/yolov2_balls.onnx")


@pytest.fixture(scope="module")
def fresh_split(tmp_path_factory):
    from vlink.data.config import SynthConfig
    from vlink.data.synth_job import run

    out = tmp_path_factory.mktemp("fresh") / "balls"
    run(SynthConfig(), out, frames=40, seed=777, workers=1)
    from vlink.data.dataset import DatasetSplit

    return DatasetSplit(out / "train")  # 32 frames: the split name does not matter here


@pytest.mark.skipif(not MODEL.is_file(), reason="models/yolov2_balls.onnx is not built yet")
def test_shipped_model_finds_blue_balls_in_fresh_frames(fresh_split):
    from vlink.detector import OnnxDetector
    from vlink.training.evaluate import evaluate

    det = OnnxDetector(MODEL, threads=1)
    assert det.class_names[0] == "blue_ball" and len(det.class_names) == 4
    r = evaluate(det, fresh_split, det.conf_threshold)
    blue = r.for_class("blue_ball")
    assert blue.n_true >= 10
    # floors, not targets: the shipped model measures R 0.98, P 0.92 on blue_ball of its
    # 400-frame test split (models/README.md); the floors leave room for this ~20-ball
    # sample (one miss is 5 %) and for the TinyRenderer fallback's pixels
    assert blue.recall >= 0.8, r.table()
    assert blue.precision >= 0.8, r.table()


@pytest.mark.skipif(not MODEL.is_file(), reason="models/yolov2_balls.onnx is not built yet")
def test_shipped_model_is_small_and_described():
    import onnx

    assert MODEL.stat().st_size <= 10_000_000
    meta = {p.key: p.value for p in onnx.load(str(MODEL)).metadata_props}
    for key in ("class_names", "input_size", "anchors", "preprocess", "conf_threshold"):
        assert key in meta
    assert default_path("models/README.md").is_file()
    from vlink.data.scenes import check_record, count_in

    # the scenes it was trained on, as the model card says: seed 0's frames 0-3199 (the
    # training split of `vlink synth --frames 4000`); its test split, 3600-3999, is not among
    # them, while a `--frames 2500` dataset's test split, 2250-2499, is
    scenes = check_record(json.loads(meta["train_scenes"]))
    assert scenes == {"0": [[0, 3200]]}
    assert count_in(scenes, 0, range(3600, 4000)) == 0
    assert count_in(scenes, 0, range(2250, 2500)) == 250


@pytest.mark.skipif(not MODEL.is_file(), reason="models/yolov2_balls.onnx is not built yet")
def test_the_deployed_detector_and_runtime_need_no_torch() -> None:
    """The shipped file runs with numpy, OpenCV and onnxruntime: importing the runtime's
    perception and detecting a frame loads neither torch nor the K-means localiser's
    scikit-learn and open3d (vlink.detector names its parts on first use)."""
    code = (
        "import sys, numpy as np\n"
        "import vlink.runtime.perception\n"
        "from vlink.detector import OnnxDetector\n"
        f"det = OnnxDetector({str(MODEL)!r}, threads=1)\n"
        "det(np.zeros((424, 512, 3), np.uint8))\n"
        "print(sorted(m for m in ('torch', 'sklearn', 'open3d') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_every_public_name_of_the_detector_package_resolves() -> None:
    import vlink.detector as d

    assert set(d._TORCH_SIDE) < set(d.__all__)
    for name in d.__all__:
        assert getattr(d, name).__name__ == name
    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        _ = d.Nope
