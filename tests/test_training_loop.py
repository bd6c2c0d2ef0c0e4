"""The training step's learning-rate schedule and precision choice (training/step.py)."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest
import torch

from vlink.config import load_config
from vlink.detector import build_model
from vlink.training.config import TrainConfig
from vlink.training.step import autocast_dtype, cpu_runs_bfloat16, lr_factor

ROOT = Path(__file__).resolve().parent.parent
CPU_BF16 = cpu_runs_bfloat16()


def _cpuinfo_flags() -> set[str] | None:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("flags"):
            return set(line.split(":", 1)[1].split())
    return None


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


@pytest.mark.skipif(_cpuinfo_flags() is None, reason="no /proc/cpuinfo flags to compare with")
def test_bfloat16_probe_agrees_with_the_kernel_cpu_flags():
    """An independent source for the probe: the kernel's CPU flags (Linux)."""
    flags = _cpuinfo_flags()
    assert cpu_runs_bfloat16() == bool({"amx_tile", "amx_bf16", "avx512_bf16"} & flags)


@pytest.mark.skipif(not CPU_BF16, reason="this CPU has neither AMX nor AVX512-BF16")
def test_bfloat16_forward_keeps_the_float32_detections_close():
    """bfloat16 has an 8-bit mantissa: the raw outputs of the shipped config's network
    (configs/train/yolov2_tiny.yaml) move by about 2^-8 of their scale per layer."""
    torch.manual_seed(0)
    cfg = load_config(TrainConfig, ROOT / "configs/train/yolov2_tiny.yaml", [])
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
