"""The training loop's schedule and precision choice."""

from __future__ import annotations

import itertools

import pytest
import torch

from vlink.detector import build_model
from vlink.training.config import TrainConfig
from vlink.training.loop import autocast_dtype, lr_factor

CPU_BF16 = torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported()


def test_lr_warms_up_linearly_then_decays_by_cosine_to_the_final_fraction():
    f = [lr_factor(i, 10, 110, 0.05) for i in range(130)]
    assert f[0] == pytest.approx(0.1) and f[9] == pytest.approx(1.0)
    assert f[60] == pytest.approx(0.05 + 0.95 * 0.5)  # half way through the cosine
    assert f[110] == pytest.approx(0.05) and f[129] == pytest.approx(0.05)  # held after the end
    assert all(a >= b for a, b in itertools.pairwise(f[9:]))


def test_autocast_dtype_follows_the_device_and_the_switch():
    on, off = TrainConfig(amp=True), TrainConfig(amp=False)
    assert autocast_dtype(off, torch.device("cpu")) is None
    assert autocast_dtype(off, torch.device("cuda")) is None
    assert autocast_dtype(on, torch.device("cuda")) is torch.float16
    assert autocast_dtype(on, torch.device("cpu")) is (torch.bfloat16 if CPU_BF16 else None)


@pytest.mark.skipif(not CPU_BF16, reason="this CPU has neither AMX nor AVX512-BF16")
def test_bfloat16_forward_keeps_the_float32_detections_close():
    """bfloat16 has an 8-bit mantissa: the raw outputs of the default network move by about
    2^-8 of their scale, far below what the loss or the ranking of the boxes notices."""
    torch.manual_seed(0)
    cfg = TrainConfig()
    anchors = torch.tensor([[22, 7], [14, 14], [19, 19], [27, 27], [36, 37]], dtype=torch.float32)
    model = build_model(cfg.model, 4, anchors).train()
    w, h = cfg.model.input_size
    x = torch.rand(2, 3, h, w)
    ref = model(x)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        low = model(x)
    assert low.dtype == torch.bfloat16
    err = (low.float() - ref).abs().max() / ref.abs().max()
    assert err < 0.03, float(err)
