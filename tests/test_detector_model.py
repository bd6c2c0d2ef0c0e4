"""YOLOv2 parts: shapes, reorg, box coder round trips, letterbox round trips, NMS, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torchvision.ops import batched_nms

from vlink.detector import ModelConfig, build_model, preprocess
from vlink.detector.backbone import Reorg
from vlink.detector.box_coder import STRIDE, BoxCoder
from vlink.detector.postprocess import CLASS_OFFSET, nms_np, postprocess
from vlink.detector.preprocess import PAD_VALUE, check_image, letterbox, letterbox_info

torch.set_num_threads(1)
ANCHORS = [[12.0, 12.0], [20.0, 20.0], [28.0, 30.0], [36.0, 36.0], [48.0, 46.0]]


def test_public_api_imports():
    import vlink.detector as d
    import vlink.training as t

    for mod in (d, t):
        for name in mod.__all__:
            assert getattr(mod, name) is not None


@pytest.mark.parametrize("arch", ["tiny", "darknet19"])
def test_forward_returns_raw_grid_in_every_mode(arch):
    cfg = ModelConfig(arch=arch, width=0.125, input_size=(128, 96))
    m = build_model(cfg, 4, ANCHORS)
    x = torch.rand(2, 3, 96, 128)
    for mode in (True, False):
        m.train(mode)
        raw = m(x)
        assert raw.shape == (2, 5 * (5 + 4), 96 // 32, 128 // 32)
    boxes, scores = m.decode(raw)
    assert boxes.shape == (2, 3 * 4 * 5, 4) and scores.shape == (2, 60, 4)
    assert torch.all((scores >= 0) & (scores <= 1))


@pytest.mark.parametrize("stride", [8, 16, 32])
def test_tiny_output_stride_sets_the_grid_and_the_decode(stride):
    cfg = ModelConfig(width=0.125, input_size=(128, 96), stride=stride)
    m = build_model(cfg, 2, ANCHORS).eval()
    raw = m(torch.rand(1, 3, 96, 128))
    h, w = 96 // stride, 128 // stride
    assert raw.shape == (1, 5 * 7, h, w)
    # zero logits put every box centre mid-cell: (j + 0.5) * stride
    boxes, _ = m.decode(torch.zeros_like(raw))
    cx = (boxes[0, :, 0] + boxes[0, :, 2]) / 2
    assert torch.allclose(cx.view(h, w, 5)[0, :, 0], (torch.arange(w) + 0.5) * stride)


def test_tiny_explicit_channels_and_darknet19_refuses_them():
    from vlink.config import validate_config
    from vlink.errors import ConfigError

    cfg = ModelConfig(input_size=(64, 64), stride=16, channels=(8, 8, 16, 16, 32, 32, 48))
    m = build_model(cfg, 2, ANCHORS)
    assert m.head.conv.in_channels == 48
    with pytest.raises(ConfigError, match="darknet19"):
        validate_config(ModelConfig, {"arch": "darknet19", "stride": 16})
    with pytest.raises(ConfigError, match="stride"):
        validate_config(ModelConfig, {"stride": 4})
    with pytest.raises(ConfigError, match="channels"):
        validate_config(ModelConfig, {"channels": [8, 8, 16, 16, 32, 32, 0]})


def test_model_rejects_bad_input_shape():
    m = build_model(ModelConfig(width=0.125, input_size=(64, 64)), 2, ANCHORS)
    with pytest.raises(ValueError, match="multiples of 32"):
        m(torch.rand(1, 3, 50, 64))


def test_reorg_is_darknet_space_to_depth():
    x = torch.arange(2 * 4 * 4, dtype=torch.float32).view(1, 2, 4, 4)
    y = Reorg(2)(x)
    assert y.shape == (1, 8, 2, 2)
    # every input value appears once, and each output cell holds one 2x2 input block
    assert torch.equal(y.flatten().sort().values, x.flatten())
    assert set(y[0, :4, 0, 0].tolist()) == {0.0, 1.0, 4.0, 5.0}


def test_stride_one_pool_keeps_the_grid_and_zero_pads_its_last_column_and_row():
    """Darknet's 2x2 stride-1 pool leaves the cell past the edge out of the max; vlink's
    pads it with a zero (backbone docstring): inside, the two agree; on the last column
    and row vlink's is max(x, 0)."""
    from vlink.detector.backbone import TinyDarknet

    feats = TinyDarknet(width=0.25, stride=16).features
    i = next(i for i, m in enumerate(feats) if isinstance(m, torch.nn.MaxPool2d) and m.stride == 1)
    pad, pool = feats[i - 1], feats[i]
    x = -torch.rand(1, 2, 5, 6) - 0.1  # all negative, as leaky ReLU outputs can be
    y = pool(pad(x))
    darknet = torch.nn.functional.max_pool2d(
        torch.nn.functional.pad(x, (0, 1, 0, 1), value=float("-inf")), 2, 1
    )
    assert y.shape == x.shape
    torch.testing.assert_close(y[..., :-1, :-1], darknet[..., :-1, :-1], rtol=0, atol=0)
    assert (y[..., -1, :] == 0).all() and (y[..., :, -1] == 0).all()
    assert (darknet[..., -1, :] < 0).all() and (darknet[..., :, -1] < 0).all()


def test_input_size_must_be_multiple_of_32():
    from vlink.config import validate_config
    from vlink.errors import ConfigError

    with pytest.raises(ConfigError, match="input_size"):
        validate_config(ModelConfig, {"input_size": [400, 352]})


@settings(max_examples=50, deadline=None)
@given(
    st.floats(1, 6.99),
    st.floats(1, 4.99),
    st.floats(5, 120),
    st.floats(5, 120),
    st.integers(0, 4),
    st.sampled_from([8, 16, STRIDE]),
)
def test_box_coder_encode_decode_round_trip(cx_cells, cy_cells, w, h, a, stride):
    coder = BoxCoder(ANCHORS, 3, stride)
    box = torch.tensor([[cx_cells * stride, cy_cells * stride, w, h]], dtype=torch.float64)
    ij = torch.tensor([[int(cy_cells), int(cx_cells)]])
    t = coder.encode(box, ij, torch.tensor([a]))
    # build a raw grid whose prediction at (i, j, a) has sigmoid(tx) = t_x*, tw = t_w*
    raw = torch.zeros(1, 5 * 8, 5, 7, dtype=torch.float64)
    p = coder.split(raw)  # view into raw
    p[0, ij[0, 0], ij[0, 1], a, 0:2] = torch.logit(t[0, 0:2].clamp(1e-9, 1 - 1e-9))
    p[0, ij[0, 0], ij[0, 1], a, 2:4] = t[0, 2:4]
    coder.anchors = coder.anchors.double()
    dec = coder.decode_cxcywh(p)[0, ij[0, 0], ij[0, 1], a]
    assert torch.allclose(dec, box[0], atol=1e-6)


def test_decoded_score_is_objectness_times_class_softmax():
    """score = sigmoid(t_o) * softmax(class logits)[c], at the prediction's own index
    (the flattening is h, w, anchor): the formula the ONNX file's metadata states."""
    coder = BoxCoder(ANCHORS, 3, 16)
    raw = torch.zeros(1, 5 * 8, 4, 6, dtype=torch.float64)
    p = coder.split(raw)  # a view: writing p writes raw
    i, j, a = 2, 5, 3
    t_o, logits = 0.7, torch.tensor([2.0, -1.0, 0.5], dtype=torch.float64)
    p[0, i, j, a, 4] = t_o
    p[0, i, j, a, 5:] = logits
    _, scores = coder.decode(raw)
    k = (i * 6 + j) * 5 + a
    expected = torch.sigmoid(torch.tensor(t_o)) * torch.softmax(logits, 0)
    assert torch.allclose(scores[0, k], expected.to(scores.dtype))
    assert torch.allclose(scores[0, k].sum(), torch.sigmoid(torch.tensor(t_o)).double())
    # equal logits elsewhere: sigmoid(0) / C for every class
    assert torch.allclose(scores[0, k - 1], torch.full((3,), 0.5 / 3, dtype=scores.dtype))


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 900), st.integers(1, 900), st.floats(0, 1), st.floats(0, 1))
def test_letterbox_box_mapping_round_trip(h, w, fx, fy):
    info = letterbox_info(h, w, (416, 352))
    box = np.array([[fx * w * 0.5, fy * h * 0.5, w * (0.5 + fx / 2), h * (0.5 + fy / 2)]])
    back = info.to_image(info.to_input(box))
    assert np.allclose(back, box, atol=1e-6)
    full = info.to_input(np.array([[0, 0, w, h]]))[0]
    assert full[0] >= 0 and full[1] >= 0 and full[2] <= 416 + 1e-9 and full[3] <= 352 + 1e-9


def test_preprocess_layout_and_letterbox_of_kinect_frame():
    rgb = np.zeros((424, 512, 3), np.uint8)
    rgb[..., 0] = 255  # red channel
    x, info = preprocess(rgb, (416, 352))
    assert x.shape == (1, 3, 352, 416) and x.dtype == np.float32
    assert info.sx == pytest.approx(416 / 512) and info.pad_x == 0
    # 424 * 0.8125 = 344.5 -> 344 rows (or 345), centred with a few rows of grey
    rows = round(424 * 416 / 512)
    assert info.pad_y == (352 - rows) // 2
    assert x[0, 0, info.pad_y + 10, 10] == pytest.approx(1.0)  # RGB order kept
    assert x[0, 0, 0, 0] == pytest.approx(114 / 255)  # padding


def test_grey_image_is_replicated_and_bad_images_refused():
    grey = np.full((20, 30), 77, np.uint8)
    assert check_image(grey).shape == (20, 30, 3)
    assert np.all(check_image(grey[..., None]) == 77)
    for bad, msg in [
        (np.zeros((20, 30, 3), np.float32), "uint8"),
        (np.zeros((20, 30, 4), np.uint8), "shape"),
        (np.zeros((0, 30, 3), np.uint8), "size 0"),
        (np.zeros((20, 0), np.uint8), "size 0"),
        ([[1, 2]], "numpy"),
    ]:
        with pytest.raises(ValueError, match=msg):
            check_image(bad)


def test_numpy_nms_matches_torchvision_batched_nms():
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 200, (300, 2))
    wh = rng.uniform(5, 60, (300, 2))
    boxes = np.concatenate([xy, xy + wh], 1)
    scores = rng.uniform(0, 1, 300)
    cls = rng.integers(0, 3, 300)
    ours = nms_np(boxes + cls[:, None] * CLASS_OFFSET, scores, 0.45)
    ref = batched_nms(
        torch.from_numpy(boxes), torch.from_numpy(scores), torch.from_numpy(cls), 0.45
    ).numpy()
    assert np.array_equal(np.sort(ours), np.sort(ref))
    # stopping at max_keep gives the head of the full result (torchvision's is score-ordered)
    assert np.array_equal(ours, ref)
    for k in (1, 7, len(ours), len(ours) + 5):
        capped = nms_np(boxes + cls[:, None] * CLASS_OFFSET, scores, 0.45, max_keep=k)
        assert np.array_equal(capped, ours[:k])


def test_postprocess_maps_boxes_back_and_thresholds():
    info = letterbox_info(424, 512, (416, 352))
    img_box = np.array([[100.0, 50.0, 140.0, 90.0]])
    boxes = np.concatenate([info.to_input(img_box), info.to_input(img_box) + 1.0])
    scores = np.array([[0.1, 0.9], [0.05, 0.6]])
    dets = postprocess(boxes, scores, info, ["a", "b"], 0.25, 0.45, 100)
    assert len(dets) == 1  # the second overlaps the first (same class) and goes
    assert dets[0].class_name == "b" and dets[0].score == pytest.approx(0.9)
    assert np.allclose(dets[0].box_xyxy, img_box[0], atol=1e-9)
    assert postprocess(boxes, scores, info, ["a", "b"], 0.95, 0.45, 100) == []


def test_every_class_candidates_are_each_box_class_pair_over_the_threshold():
    info = letterbox_info(424, 512, (416, 352))
    img_box = np.array([[100.0, 50.0, 140.0, 90.0]])
    boxes = info.to_input(img_box)
    scores = np.array([[0.3, 0.6]])  # best class b; a is over the threshold too
    best = postprocess(boxes, scores, info, ["a", "b"], 0.25, 0.45, 100)
    every = postprocess(boxes, scores, info, ["a", "b"], 0.25, 0.45, 100, every_class=True)
    assert [(d.class_name, d.score) for d in best] == [("b", pytest.approx(0.6))]
    assert [(d.class_name, d.score) for d in every] == [
        ("b", pytest.approx(0.6)),
        ("a", pytest.approx(0.3)),
    ]
    assert np.allclose(every[1].box_xyxy, img_box[0], atol=1e-9)


def test_every_class_postprocess_is_per_class_nms_of_all_pairs():
    """Against torchvision's batched_nms over the flattened (box, class) pairs; with one
    class scoring per box it is the best-class result itself."""
    info = letterbox_info(352, 416, (416, 352))  # identity letterbox
    rng = np.random.default_rng(1)
    xy = rng.uniform(0, 300, (200, 2))
    boxes = np.concatenate([xy, xy + rng.uniform(5, 60, (200, 2))], 1)
    scores = rng.uniform(0, 0.5, (200, 3))
    names = ["a", "b", "c"]
    got = postprocess(boxes, scores, info, names, 0.2, 0.45, 1000, every_class=True)
    p, c = np.nonzero(scores >= 0.2)
    keep = batched_nms(
        torch.from_numpy(boxes[p]), torch.from_numpy(scores[p, c]), torch.from_numpy(c), 0.45
    ).numpy()
    assert [(d.class_id, d.score) for d in got] == [(int(c[k]), scores[p[k], c[k]]) for k in keep]
    assert np.allclose([d.box_xyxy for d in got], boxes[p[keep]])
    # max_det caps each class (COCOeval's maxDets counts per image and class)
    capped = postprocess(boxes, scores, info, names, 0.2, 0.45, 5, every_class=True)
    for k in range(3):
        assert [d.score for d in capped if d.class_id == k] == [
            d.score for d in got if d.class_id == k
        ][:5]
    assert [d.score for d in capped] == sorted((d.score for d in capped), reverse=True)
    one_hot = np.zeros_like(scores)
    one_hot[np.arange(200), rng.integers(0, 3, 200)] = rng.uniform(0, 1, 200)
    best = postprocess(boxes, one_hot, info, names, 0.2, 0.45, 1000)
    every = postprocess(boxes, one_hot, info, names, 0.2, 0.45, 1000, every_class=True)
    assert [(d.class_id, d.score) for d in every] == [(d.class_id, d.score) for d in best]


DECODE_ANCHORS = [[12.0, 18.0], [20.0, 20.0], [28.0, 40.0]]


def test_decode_xyxy_is_cxcywh_converted():
    coder = BoxCoder(DECODE_ANCHORS, 2, 16)
    h, w = 3, 5
    raw = torch.zeros(1, 3 * 7, h, w, dtype=torch.float64)
    boxes, _ = coder.decode(raw)
    b = boxes.view(h, w, 3, 4)
    a = torch.tensor(DECODE_ANCHORS, dtype=b.dtype)
    assert torch.allclose(b[..., 2] - b[..., 0], a[:, 0].expand(h, w, 3))
    assert torch.allclose(b[..., 3] - b[..., 1], a[:, 1].expand(h, w, 3))
    cx = (torch.arange(w, dtype=b.dtype) + 0.5) * 16
    cy = (torch.arange(h, dtype=b.dtype) + 0.5) * 16
    assert torch.allclose(b[1, 3, 2], torch.stack([cx[3] - 14, cy[1] - 20, cx[3] + 14, cy[1] + 20]))
    # any raw grid: decode == decode_cxcywh converted to corners
    raw = torch.randn(
        2, 3 * 7, h, w, dtype=torch.float64, generator=torch.Generator().manual_seed(0)
    )
    boxes, _ = coder.decode(raw)
    c = coder.decode_cxcywh(coder.split(raw)).reshape(2, -1, 4)
    ref = torch.cat([c[..., :2] - c[..., 2:] / 2, c[..., :2] + c[..., 2:] / 2], -1)
    assert torch.allclose(boxes, ref.to(boxes.dtype))


def test_odd_gap_puts_the_extra_row_and_column_after_the_image():
    info = letterbox_info(10, 20, (20, 13))  # r = 1: 20 x 10 on 20 x 13, gap 3 rows
    assert (info.pad_x, info.pad_y) == (0, 1)
    canvas, _ = letterbox(np.zeros((10, 20, 3), np.uint8), (20, 13))
    grey = np.all(canvas == PAD_VALUE, axis=(1, 2))
    assert grey.tolist() == [True] + [False] * 10 + [True, True]
    info = letterbox_info(20, 10, (13, 20))  # gap 3 columns
    assert (info.pad_x, info.pad_y) == (1, 0)
