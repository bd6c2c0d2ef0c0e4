"""``channels_last: true``: training in NHWC memory computes what NCHW does.

The identities: one network and one batch in either memory layout give the same loss and
gradients (float64 to 1e-9 of each tensor's norm; the layouts differ only in the order of
the convolutions' sums); a run trains in the layout the config asks, its checkpoints
load into a plain (NCHW) network, as export and evaluation build one, and a run resumes
in the other layout.
"""

from __future__ import annotations

import copy

import pytest
import torch

from vlink.config import load_config
from vlink.detector import build_model
from vlink.jobs import default_path
from vlink.training import loop
from vlink.training.config import TrainConfig
from vlink.training.loss import RegionLoss

SMALL = ["model.input_size=[160,128]", "model.width=0.25", "amp=false", "threads=2"]
NHWC = torch.channels_last


def _cfg(*extra: str) -> TrainConfig:
    path = default_path("configs/train/yolov2_tiny.yaml")
    return load_config(TrainConfig, path, [*SMALL, "compile=false", *extra])


def _loss_and_grads(model: torch.nn.Module, fmt: torch.memory_format):
    cfg = _cfg()
    w, h = cfg.model.input_size
    x = torch.rand(4, 3, h, w, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    boxes = torch.tensor([[0, 20.0, 30.0, 50.0, 62.0, 0.0], [2, 90.0, 40.0, 110.0, 61.0, 0.0]])
    targets = [boxes, boxes[:1], boxes[1:], boxes[:0]]
    net = copy.deepcopy(model).to(memory_format=fmt)
    raw = net(x.contiguous(memory_format=fmt))
    loss, _ = RegionLoss(cfg.loss, model.coder)(raw, targets, 10**6)
    loss.backward()
    return float(loss.detach()), [p.grad for p in net.parameters()]


def test_channels_last_gives_the_nchw_loss_and_gradients():
    anchors = torch.tensor([[22, 7], [14, 14], [19, 19], [27, 27], [36, 37]], dtype=torch.float32)
    torch.manual_seed(0)
    model = build_model(_cfg().model, 4, anchors).train().double()
    l_nchw, g_nchw = _loss_and_grads(model, torch.contiguous_format)
    l_nhwc, g_nhwc = _loss_and_grads(model, NHWC)
    errors = [
        float((b - a).norm() / a.norm().clamp_min(1e-12))
        for a, b in zip(g_nchw, g_nhwc, strict=True)
    ]
    assert l_nhwc == pytest.approx(l_nchw, rel=1e-12)
    assert len(errors) == len(list(model.parameters())) and max(errors) < 1e-9


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    from vlink.training.toy_data import write_toy_dataset

    return write_toy_dataset(tmp_path_factory.mktemp("toy"), {"train": 8, "val": 2}, seed=5)


@pytest.mark.slow
def test_a_run_trains_in_the_asked_layout_and_its_checkpoint_loads_into_nchw(toy, tmp_path, capsys):
    common = [f"data={toy}", "epochs=1", "batch_size=4", "limit_val=2", "augment.enabled=false"]
    nhwc = loop.train(_cfg(*common, f"out={tmp_path / 'l'}"), progress=True)
    assert "float32, channels-last, eager" in capsys.readouterr().out  # the header says so
    nchw = loop.train(_cfg(*common, f"out={tmp_path / 'n'}", "channels_last=false"), progress=False)
    assert nhwc.first_loss == pytest.approx(nchw.first_loss, rel=1e-4)
    assert nhwc.last_loss == pytest.approx(nchw.last_loss, rel=1e-3)
    ck_l = torch.load(nhwc.last, weights_only=True)
    ck_n = torch.load(nchw.last, weights_only=True)
    for key in ("model", "raw_model"):
        # a 3x3 conv past the first: its NHWC strides are not NCHW's
        name = next(k for k, v in ck_l[key].items() if v.ndim == 4 and v.shape[1] > 1)
        w_l, w_n = ck_l[key][name], ck_n[key][name]
        assert w_l.is_contiguous(memory_format=NHWC) and not w_l.is_contiguous()
        assert w_n.is_contiguous() and not w_n.is_contiguous(memory_format=NHWC)
        plain = build_model(_cfg().model, len(ck_l["class_names"]), ck_l["anchors"].float())
        plain.load_state_dict(ck_l[key])
        assert all(p.is_contiguous() for p in plain.parameters())
    # the layout is the machine's choice: an NCHW run resumes in NHWC
    on = loop.train(_cfg(*common, f"out={tmp_path / 'n'}", "epochs=2"), resume=True, progress=False)
    assert on.epochs_run == 1 and torch.isfinite(torch.tensor(on.last_loss))
