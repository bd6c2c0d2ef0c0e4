"""Export and the onnxruntime detector: agreement with torch, metadata, bad model files."""

from __future__ import annotations

import json

import numpy as np
import onnx
import pytest
import torch

from vlink.detector import ModelConfig, OnnxDetector, PostConfig, TorchDetector, build_model
from vlink.detector.export import OPSET, export_model
from vlink.detector.preprocess import PREPROCESS_SPEC
from vlink.errors import InputError, ModelError, VlinkError
from vlink.jobs import default_path

torch.set_num_threads(1)
NAMES = ["blue_ball", "red_ball"]
ANCHORS = [[12.0, 12.0], [20.0, 20.0], [28.0, 28.0], [36.0, 36.0], [48.0, 48.0]]
SIZE = (160, 128)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    with torch.random.fork_rng(), torch.no_grad():
        torch.manual_seed(0)  # the same network whatever the worker ran before
        model = build_model(ModelConfig(width=0.125, input_size=SIZE), 2, ANCHORS).eval()
        # give BN non-trivial statistics so the check is not of an identity
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 1.5)
        # An untrained head (weights of std 0.01) scores every box 0.005 +- 1e-4, with
        # class margins of 1e-7: the backends' 1e-5 relative difference then reorders
        # boxes and flips argmaxes, and NMS keeps another set. Spread logits make every
        # decision well-posed (scores 0.13-0.35, class margins >= 0.01).
        model.head.conv.weight.normal_(0.0, 1.0)
        model.head.conv.bias.zero_()
    path = tmp_path_factory.mktemp("onnx") / "m.onnx"
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (424, 512, 3), dtype=np.uint8)]
    check = export_model(model, NAMES, SIZE, PostConfig(conf_threshold=0.3), path, frames)
    return model, path, check


def test_export_is_clean_opset17_with_metadata_and_dynamic_batch(exported):
    model, path, check = exported
    assert check.ok and check.max_abs_raw <= 1e-4 and check.n_inputs == 3
    proto = onnx.load(str(path))
    onnx.checker.check_model(proto, full_check=True)
    assert proto.opset_import[0].version >= OPSET
    meta = {p.key: p.value for p in proto.metadata_props}
    assert json.loads(meta["class_names"]) == NAMES
    assert json.loads(meta["input_size"]) == list(SIZE)
    assert np.allclose(json.loads(meta["anchors"]), ANCHORS)
    assert json.loads(meta["preprocess"])["resize"] == "letterbox"
    assert float(meta["conf_threshold"]) == 0.3
    assert meta["vlink_format"].startswith("vlink-yolov2-onnx/")
    batch = proto.graph.input[0].type.tensor_type.shape.dim[0]
    assert batch.dim_param  # symbolic: dynamic batch
    det = OnnxDetector(path, threads=1)
    x = np.random.default_rng(1).random((3, 3, SIZE[1], SIZE[0]), dtype=np.float32)
    raw_o = det.raw(x)[0]
    with torch.no_grad():
        raw_t = model(torch.from_numpy(x)).numpy()
    assert np.abs(raw_o - raw_t).max() <= 1e-4


def test_stride16_model_exports_its_grid_and_shape_in_the_metadata(tmp_path):
    chans = (8, 8, 16, 16, 24, 24, 32)
    cfg = ModelConfig(input_size=SIZE, stride=16, channels=chans)
    model = build_model(cfg, 2, ANCHORS).eval()
    path = tmp_path / "s16.onnx"
    check = export_model(model, NAMES, SIZE, PostConfig(), path, channels=chans)
    assert check.ok
    det = OnnxDetector(path, threads=1)
    assert det.meta.stride == 16 and det.meta.channels == chans
    x = np.random.default_rng(3).random((1, 3, SIZE[1], SIZE[0]), dtype=np.float32)
    raw, boxes, _ = det.raw(x)
    assert raw.shape[2:] == (SIZE[1] // 16, SIZE[0] // 16)
    with torch.no_grad():
        b_t = model.decode(model(torch.from_numpy(x)))[0].numpy()
    assert np.abs(boxes - b_t).max() <= 1e-3


def test_onnx_and_torch_detectors_agree_on_any_image_size(exported, assert_same_detections):
    model, path, _ = exported
    det_o = OnnxDetector(path, threads=1, conf_threshold=0.0005)
    det_t = TorchDetector(model, NAMES, SIZE, PostConfig(conf_threshold=0.0005))
    assert det_o.class_names == NAMES
    rng = np.random.default_rng(2)
    for shape in [(424, 512, 3), (100, 333, 3), (50, 40)]:
        img = rng.integers(0, 256, shape, dtype=np.uint8)
        a, b = det_o(img), det_t(img)
        assert len(a) > 0
        assert_same_detections(a, b, score_tol=1e-5, box_tol=1e-2)
        h, w = shape[:2]
        for x in a:
            assert 0 <= x.box_xyxy[0] < x.box_xyxy[2] <= w
            assert 0 <= x.box_xyxy[1] < x.box_xyxy[3] <= h


def test_bad_images_are_refused(exported):
    det = OnnxDetector(exported[1], threads=1)
    for bad in [
        np.zeros((50, 60, 3), np.float32),
        np.zeros((50, 60, 4), np.uint8),
        np.zeros((0, 60, 3), np.uint8),
        np.zeros((5,), np.uint8),
        [[0, 0, 0]],
    ]:
        with pytest.raises(InputError) as err:  # a VlinkError and a ValueError
            det(bad)
        assert isinstance(err.value, VlinkError) and isinstance(err.value, ValueError)
    assert isinstance(det(np.zeros((50, 60), np.uint8)), list)  # grey: replicated
    for kwargs, says in [
        ({"threads": 0}, r"threads must be in 1\.\.256"),
        ({"threads": 100000}, r"threads must be in 1\.\.256"),  # had started 32,000 threads
        ({"conf_threshold": 2}, r"conf_threshold must be in \[0, 1\]"),
        ({"providers": ["FooExecutionProvider"]}, "'FooExecutionProvider'.* not available"),
    ]:  # onnxruntime itself would fall back to the CPU for the unknown provider
        with pytest.raises(InputError, match=says):
            OnnxDetector(exported[1], **kwargs)
    # onnxruntime's (name, options) form of a provider is a provider too
    OnnxDetector(exported[1], providers=[("CPUExecutionProvider", {})])


def test_missing_corrupt_and_metadata_less_models_raise_model_error(exported, tmp_path):
    with pytest.raises(ModelError, match="not found"):
        OnnxDetector(tmp_path / "nope.onnx")
    with pytest.raises(ModelError, match="is a folder, not a file"):
        OnnxDetector(tmp_path)
    torch.save({"weights": torch.zeros(2)}, tmp_path / "best.pt")
    with pytest.raises(ModelError, match=r"is a torch checkpoint, not an ONNX model: export it"):
        OnnxDetector(tmp_path / "best.pt")
    bad = tmp_path / "corrupt.onnx"
    bad.write_bytes(b"\x08\x07garbage" * 10)
    with pytest.raises(ModelError, match="is not an ONNX model that onnxruntime can load"):
        OnnxDetector(bad)
    proto = onnx.load(str(exported[1]))
    del proto.metadata_props[:]
    bare = tmp_path / "bare.onnx"
    onnx.save(proto, str(bare))
    with pytest.raises(ModelError, match="metadata lacks"):
        OnnxDetector(bare)
    proto = onnx.load(str(exported[1]))
    for p in proto.metadata_props:
        if p.key == "preprocess":
            p.value = json.dumps({"resize": "stretch"})
    other = tmp_path / "other.onnx"
    onnx.save(proto, str(other))
    with pytest.raises(ModelError, match="another preprocessing"):
        OnnxDetector(other)


def _with_metadata(src, dst, **props):
    """A copy of ``src`` with the metadata ``props`` set (replaced, or added where absent)."""
    proto = onnx.load(str(src))
    for p in proto.metadata_props:
        if p.key in props:
            p.value = props.pop(p.key)
    for k, v in props.items():
        proto.metadata_props.add(key=k, value=v)
    onnx.save(proto, str(dst))
    return dst


@pytest.mark.parametrize(
    ("key", "value", "says"),
    [
        ("preprocess", "{not json", "'preprocess': Expecting property name"),
        (
            "preprocess",
            json.dumps({**PREPROCESS_SPEC, "color_order": "BGR"}),
            "another preprocessing: 'color_order' 'BGR' (this vlink: 'RGB')",
        ),
        ("class_names", '"blue_ball"', "'class_names': expected a JSON list of class names"),
        ("class_names", "[]", "'class_names': expected a JSON list"),
        ("input_size", '{"w": 160, "h": 128}', "'input_size': expected 2 positive integers"),
        ("input_size", "[0, 0]", "'input_size': expected 2 positive integers"),
        ("input_size", "[160.5, 128]", "'input_size': expected 2 positive integers"),
        ("anchors", "[[12, 12, 3]]", "'anchors': expected 2 positive numbers"),
        ("conf_threshold", "2.0", "'conf_threshold': expected a score in [0, 1]"),
        ("conf_threshold", "nan", "'conf_threshold': expected a score in [0, 1]"),
        ("nms_iou", "nan", "'nms_iou': expected an IoU in (0, 1]"),
        ("max_det", "0", "'max_det': expected a positive integer"),
        ("channels", "[8, 16]", "'channels': expected 7 positive integers"),
        ("train_scenes", "[[0, 3200]]", "'train_scenes': expected an object of seed"),
        ("train_scenes", '{"-1": [[0, 10]]}', "'train_scenes': seed '-1' is not a whole"),
        ("train_scenes", '{"0": [[10, 10]]}', "'train_scenes': seed 0: [10, 10] is not a range"),
        ("train_scenes", '{"0": [[0, 1.5]]}', "'train_scenes': seed 0: [0, 1.5] is not a range"),
        # well-formed, but not this graph's
        ("input_size", "[128, 160]", "input is ['batch', 3, 128, 160], the metadata's input_size"),
        (
            "class_names",
            '["blue_ball"]',
            "raw has 35 channels, but the metadata's 5 anchors x (5 + 1",
        ),
        ("class_names", '["a", "b", "c"]', "raw has 35 channels"),
    ],
)
def test_malformed_or_mismatched_metadata_fails_at_load_in_one_line(
    exported, tmp_path, key, value, says
):
    path = _with_metadata(exported[1], tmp_path / "m.onnx", **{key: value})
    with pytest.raises(ModelError) as err:
        OnnxDetector(path, threads=1)
    assert says in str(err.value) and "\n" not in str(err.value)


def test_out_of_range_threshold_override_is_refused(exported):
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="conf_threshold must be in"):
            OnnxDetector(exported[1], threads=1, conf_threshold=bad)


def test_export_of_a_diverged_model_fails_and_leaves_the_model_as_it_was(exported, tmp_path):
    model = exported[0]
    broken = build_model(ModelConfig(width=0.125, input_size=SIZE), 2, ANCHORS)
    broken.load_state_dict(model.state_dict())
    broken.train()
    with torch.no_grad():
        broken.head.conv.weight[0, 0, 0, 0] = float("nan")
    out = tmp_path / "nan.onnx"
    with pytest.raises(ModelError, match="NaN or inf in torch raw, onnxruntime raw"):
        export_model(broken, NAMES, SIZE, PostConfig(), out)
    assert not out.exists()  # nothing written
    assert broken.training  # the caller's model keeps its mode


def test_missing_and_corrupt_checkpoints_raise_model_error(tmp_path):
    from vlink.detector import load_checkpoint

    with pytest.raises(ModelError, match="not found"):
        load_checkpoint(tmp_path / "nope.pt")
    with pytest.raises(ModelError, match="is a folder, not a file"):
        load_checkpoint(tmp_path)
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ModelError, match="cannot be read"):
        load_checkpoint(tmp_path / "bad.pt")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "other.pt")
    with pytest.raises(ModelError, match="not a vlink checkpoint"):
        load_checkpoint(tmp_path / "other.pt")


def test_checkpoint_with_wrongly_typed_fields_raises_model_error(exported):
    from vlink.detector.checkpoint import model_from_checkpoint

    model = exported[0]
    good = {
        "model_config": ModelConfig(width=0.125, input_size=SIZE).model_dump(mode="json"),
        "class_names": NAMES,
        "anchors": torch.tensor(ANCHORS),
        "model": model.state_dict(),
    }
    assert model_from_checkpoint(good)[3] == NAMES
    for key, value, says in [
        ("anchors", None, "inconsistent"),
        ("anchors", "abc", "inconsistent"),
        ("model", [1, 2], "inconsistent"),
        ("class_names", "ab", "class_names must be a list of strings"),
    ]:
        with pytest.raises(ModelError, match=says):
            model_from_checkpoint({**good, key: value})
    from vlink.detector.checkpoint import checkpoint_scenes

    assert checkpoint_scenes(good) is None  # written before the record: not known
    assert checkpoint_scenes({**good, "train_scenes": {"3": [[0, 8]]}}) == {"3": [[0, 8]]}
    with pytest.raises(ModelError, match=r"train_scenes: seed 3: \[0\] is not a range"):
        checkpoint_scenes({**good, "train_scenes": {"3": [[0]]}})


def test_int8_quantised_model_keeps_metadata_and_runs(exported, tmp_path):
    from vlink.detector.quantize import quantize_int8

    rng = np.random.default_rng(4)
    frames = [rng.integers(0, 256, (424, 512, 3), dtype=np.uint8) for _ in range(3)]
    q = quantize_int8(exported[1], tmp_path / "q.onnx", frames)
    det_q = OnnxDetector(q, threads=1, conf_threshold=0.0005)
    det_f = OnnxDetector(exported[1], threads=1, conf_threshold=0.0005)
    assert det_q.class_names == NAMES and det_q.input_size == SIZE
    proto = onnx.load(str(q))
    assert any(n.op_type == "QuantizeLinear" for n in proto.graph.node)
    x = preprocess_frame(frames[0])
    raw_q, raw_f = det_q.raw(x)[0], det_f.raw(x)[0]
    # INT8 is an approximation: close to float, not equal (its detections against float's
    # on rendered frames of the shipped model: test_int8_detections_match_float_on_kinect_frames)
    assert np.abs(raw_q - raw_f).max() < 0.25 * np.abs(raw_f).max() + 0.05
    # the weights use 7 bits by default (no saturation on CPUs without VNNI), 8 on request
    assert _int8_weight_peak(proto) <= 64
    full = quantize_int8(exported[1], tmp_path / "q8.onnx", frames, reduce_range=False)
    assert _int8_weight_peak(onnx.load(str(full))) > 100


def _int8_weight_peak(proto) -> int:
    """Largest |q| over the model's int8 initialisers (the quantised conv weights)."""
    from onnx import TensorProto, numpy_helper

    peaks = [
        int(np.abs(numpy_helper.to_array(t).astype(np.int32)).max())
        for t in proto.graph.initializer
        if t.data_type == TensorProto.INT8 and np.prod(t.dims) > 1
    ]
    assert peaks, "no int8 weights in the model"
    return max(peaks)


def preprocess_frame(rgb):
    from vlink.detector import preprocess

    return preprocess(rgb, SIZE)[0]


SHIPPED = default_path("models/yolov2_balls.onnx")
#: matching INT8 to float detections: same class, box IoU and score difference bounds, and
#: the band round the operating threshold in which a detection may be on one side only
INT8_MIN_IOU, INT8_MAX_DSCORE, INT8_BAND = 0.85, 0.08, 0.1


def _kinect_frames(n: int, seed: int) -> list[np.ndarray]:
    """``n`` colour frames of the simulated Kinect on its mount: the workspace, the arm at
    home, three balls of three of the four classes each, at random spots over the table."""
    from vlink.controller.kinematics import ArmModel
    from vlink.data.workspace import BALL_COLORS
    from vlink.runtime.protocol import BallMsg
    from vlink.runtime.scene_view import SceneView

    rng = np.random.default_rng(seed)
    q = ArmModel().q_home
    view = SceneView(depth_noise=False, shadows=False)
    frames = []
    try:
        for _ in range(n):
            balls: list[BallMsg] = []
            for name in rng.choice(list(BALL_COLORS), 3, replace=False):
                while True:
                    r = float(rng.uniform(0.035, 0.08))
                    c = (rng.uniform(0.35, 0.85), rng.uniform(-0.45, 0.45), rng.uniform(r, 0.5))
                    if all(np.linalg.norm(np.subtract(c, b.center_world)) > r + b.radius + 0.05
                           for b in balls):  # fmt: skip
                        break
                balls.append(BallMsg(str(name), tuple(float(x) for x in c), r))
            view.set_state(q, balls)
            frames.append(view.render(None)[0])
    finally:
        view.close()
    return frames


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    w = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    h = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = w * h
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


def _match(a: list, b: list, must_from: float) -> tuple[list, list]:
    """Pairs (IoU, score difference) of each detection of ``a`` with its best-overlapping
    one of ``b`` of the same class, and the detections of ``a`` scoring >= ``must_from``
    that have none."""
    pairs, unmatched = [], []
    for x in a:
        same = [y for y in b if y.class_id == x.class_id]
        best = max(same, key=lambda y: _iou(x.box_xyxy, y.box_xyxy), default=None)
        if best is not None and _iou(x.box_xyxy, best.box_xyxy) > 0.5:
            pairs.append((_iou(x.box_xyxy, best.box_xyxy), abs(x.score - best.score)))
        elif x.score >= must_from:
            unmatched.append(x)
    return pairs, unmatched


@pytest.mark.skipif(not SHIPPED.is_file(), reason="models/yolov2_balls.onnx is not built yet")
def test_int8_detections_match_float_on_kinect_frames(tmp_path):
    """The shipped model quantised as ``quantize_int8`` does (calibrated on 8 rendered
    frames), run on 8 other ones: every float detection clear of the operating threshold
    has an INT8 one of its class on the same ball, and the other way round, with box IoU
    >= INT8_MIN_IOU and scores within INT8_MAX_DSCORE. The model card's INT8 figures
    (models/README.md: AP50 unchanged, mAP50-95 0.04 lower) allow boxes a few pixels off,
    not a lost ball; measured here: IoU >= 0.91, score differences <= 0.04."""
    from vlink.detector.quantize import quantize_int8

    frames = _kinect_frames(16, seed=11)
    q = quantize_int8(SHIPPED, tmp_path / "q.onnx", frames[:8])
    det_f, det_q = OnnxDetector(SHIPPED, threads=1), OnnxDetector(q, threads=1)
    assert det_q.conf_threshold == det_f.conf_threshold
    must = det_f.conf_threshold + INT8_BAND
    pairs, n_float = [], 0
    for rgb in frames[8:]:
        a, b = det_f(rgb), det_q(rgb)
        n_float += len(a)
        fwd, missed = _match(a, b, must)
        back, extra = _match(b, a, must)
        assert not missed, ("INT8 lost", missed)
        assert not extra, ("INT8 added", extra)
        pairs += fwd + back
    assert n_float >= 16  # two or three balls a frame were found by float
    ious, dscores = np.array(pairs).T
    print(f"\n[int8] {len(pairs)} pairs: IoU min {ious.min():.3f} mean {ious.mean():.3f}, "
          f"|d score| max {dscores.max():.3f}")  # fmt: skip
    assert ious.min() >= INT8_MIN_IOU and dscores.max() <= INT8_MAX_DSCORE
