"""``channels_last: true``: training in NHWC memory computes what NCHW does.

The identities: one training step (``optimise_step``: forward, region loss, backward, clip,
AdamW) of one network on one batch gives the same loss and gradients in either memory
layout: in float64 to 1e-9 of each tensor's norm, and in float32 (oneDNN's kernels, which
training runs) the loss to 1e-5 and the gradients behind the last max-pool to 1e-4 (before
it, a near-tie of a pool window can route a gradient otherwise, as under torch.compile:
tests/test_training_compile.py). A run steps on NHWC batches through NHWC weights where the
config asks, its checkpoints rebuild (``model_from_checkpoint``, as export and evaluation
do) into a plain NCHW network with the same values, and a run resumes in the other layout.
"""

from __future__ import annotations

import copy

import pytest
import torch
from test_training_compile import _cfg as small_cfg
from test_training_compile import after_last_pool  # the layers no max-pool routes

from vlink.detector import build_model
from vlink.detector.checkpoint import load_checkpoint, model_from_checkpoint
from vlink.training import loop
from vlink.training.config import TrainConfig
from vlink.training.loss import RegionLoss
from vlink.training.step import make_optimizer, optimise_step

NHWC = torch.channels_last


def _cfg(*extra: str) -> TrainConfig:
    """The compile tests' small tiny config, eager."""
    return small_cfg("compile=false", *extra)


def _step(model: torch.nn.Module, fmt: torch.memory_format):
    """Loss and gradients of one ``optimise_step`` of a copy of ``model`` in layout ``fmt``."""
    cfg = _cfg()
    w, h = cfg.model.input_size
    g = torch.Generator().manual_seed(1)
    x = torch.rand(4, 3, h, w, generator=g, dtype=next(model.parameters()).dtype)
    boxes = torch.tensor([[0, 20.0, 30.0, 50.0, 62.0, 0.0], [2, 90.0, 40.0, 110.0, 61.0, 0.0]])
    targets = [boxes, boxes[:1], boxes[1:], boxes[:0]]
    net = copy.deepcopy(model).to(memory_format=fmt)
    opt = make_optimizer(net, cfg)
    scaler = torch.amp.GradScaler("cuda", enabled=False)
    loss, _ = optimise_step(
        net,
        RegionLoss(cfg.loss, net.coder),
        opt,
        scaler,
        None,
        1e9,
        x.contiguous(memory_format=fmt),
        targets,
        10**6,
    )
    return float(loss.detach()), [p.grad for p in net.parameters()]


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_a_channels_last_step_gives_the_nchw_loss_and_gradients(dtype):
    anchors = torch.tensor([[22, 7], [14, 14], [19, 19], [27, 27], [36, 37]], dtype=torch.float32)
    torch.manual_seed(0)
    model = build_model(_cfg().model, 4, anchors).train().to(dtype)
    l_nchw, g_nchw = _step(model, torch.contiguous_format)
    l_nhwc, g_nhwc = _step(model, NHWC)
    errors = [
        float((b.double() - a.double()).norm() / a.double().norm().clamp_min(1e-12))
        for a, b in zip(g_nchw, g_nhwc, strict=True)
    ]
    if dtype == torch.float64:
        assert l_nhwc == pytest.approx(l_nchw, rel=1e-12) and max(errors) < 1e-9
    else:
        late = [e for e, k in zip(errors, after_last_pool(model), strict=True) if k]
        assert l_nhwc == pytest.approx(l_nchw, rel=1e-5)
        assert len(late) >= 3 and max(late) < 1e-4


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    from vlink.training.toy_data import write_toy_dataset

    return write_toy_dataset(tmp_path_factory.mktemp("toy"), {"train": 8, "val": 2}, seed=5)


def _nhwc_conv(state: dict[str, torch.Tensor]) -> str:
    """Name of a 3x3 conv weight past the first: its NHWC strides are not NCHW's."""
    return next(k for k, v in state.items() if v.ndim == 4 and v.shape[1] > 1)


@pytest.mark.slow
def test_a_run_steps_in_the_asked_layout_and_its_checkpoint_rebuilds_in_nchw(
    toy, tmp_path, capsys, monkeypatch
):
    seen: list[tuple[bool, bool]] = []  # per step: batch NHWC?, first conv weight NHWC?
    step = loop.optimise_step

    def recording_step(net, loss_fn, optimizer, scaler, amp, clip, x, targets, n):
        w = next(p for p in net.parameters() if p.ndim == 4 and p.shape[1] > 1)
        seen.append((x.is_contiguous(memory_format=NHWC), w.is_contiguous(memory_format=NHWC)))
        return step(net, loss_fn, optimizer, scaler, amp, clip, x, targets, n)

    monkeypatch.setattr(loop, "optimise_step", recording_step)
    common = [f"data={toy}", "epochs=1", "batch_size=4", "limit_val=2", "augment.enabled=false"]
    nhwc = loop.train(_cfg(*common, f"out={tmp_path / 'l'}"), progress=True)
    assert "float32, channels-last, eager" in capsys.readouterr().out  # the header says so
    assert seen == [(True, True)] * 2
    seen.clear()
    nchw = loop.train(_cfg(*common, f"out={tmp_path / 'n'}", "channels_last=false"), progress=False)
    assert seen == [(False, False)] * 2
    assert nhwc.first_loss == pytest.approx(nchw.first_loss, rel=1e-4)
    assert nhwc.last_loss == pytest.approx(nchw.last_loss, rel=1e-3)
    ck_l, ck_n = load_checkpoint(nhwc.last), load_checkpoint(nchw.last)
    for key in ("model", "raw_model"):  # EMA and raw weights
        name = _nhwc_conv(ck_l[key])
        assert ck_l[key][name].is_contiguous(memory_format=NHWC)
        assert not ck_l[key][name].is_contiguous()
        assert ck_n[key][name].is_contiguous()
        plain, *_ = model_from_checkpoint(ck_l, key)
        rebuilt = plain.state_dict()
        assert all(rebuilt[k].is_contiguous() for k in rebuilt)
        assert all(torch.equal(rebuilt[k], v) for k, v in ck_l[key].items())
    # the layout is the machine's choice: the NCHW run resumes in NHWC
    seen.clear()
    on = loop.train(_cfg(*common, f"out={tmp_path / 'n'}", "epochs=2"), resume=True, progress=False)
    assert on.epochs_run == 1 and seen == [(True, True)] * 2
    resumed = load_checkpoint(on.last)["raw_model"]
    assert resumed[_nhwc_conv(resumed)].is_contiguous(memory_format=NHWC)
