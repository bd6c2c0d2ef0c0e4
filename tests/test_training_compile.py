"""``compile: true``: the torch.compile'd training step computes what the eager one does.

The identities: the compiled forward and backward give the eager loss and gradients (in
float64 to 1e-9; in float32 where no max-pool near-tie can route them otherwise); a
compiled run writes the same plain checkpoints as an eager one; where compiling fails at
the first step, the run goes on eagerly with the eager numbers; where no C++ compiler is
found, compile is skipped.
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
from vlink.training.step import compile_blocker, compile_net, cpu_runs_bfloat16

needs_compile = pytest.mark.skipif(
    compile_blocker(torch.device("cpu")) is not None, reason="torch.compile cannot run here"
)

SMALL = ["model.input_size=[160,128]", "model.width=0.25", "amp=false", "threads=2"]


def _cfg(*extra: str) -> TrainConfig:
    path = default_path("configs/train/yolov2_tiny.yaml")
    return load_config(TrainConfig, path, [*SMALL, *extra])


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    from vlink.training.toy_data import write_toy_dataset

    # 10 frames at batch 4: steps of 4, 4 and 2 images, so the last batch compiles again
    return write_toy_dataset(tmp_path_factory.mktemp("toy"), {"train": 10, "val": 2}, seed=3)


def _loss_and_grads(
    model, nets_amps, fmt=torch.contiguous_format
) -> list[tuple[float, list[torch.Tensor]]]:
    """Loss and parameter gradients of one fixed batch (in memory layout ``fmt``) through
    each (net, bfloat16?).

    A net of float64 parameters (a double copy of ``model``) is run in float64."""
    cfg = _cfg()
    w, h = cfg.model.input_size
    x = torch.rand(4, 3, h, w, generator=torch.Generator().manual_seed(1))
    boxes = torch.tensor([[0, 20.0, 30.0, 50.0, 62.0, 0.0], [2, 90.0, 40.0, 110.0, 61.0, 0.0]])
    targets = [boxes, boxes[:1], boxes[1:], boxes[:0]]
    loss_fn = RegionLoss(cfg.loss, model.coder)
    out = []
    for net, amp in nets_amps:
        params = list(net.parameters())
        net.zero_grad(set_to_none=True)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=amp):
            raw = net(x.to(params[0].dtype).contiguous(memory_format=fmt))
        loss, _ = loss_fn(raw.float() if amp else raw, targets, 10**6)
        loss.backward()
        out.append((float(loss.detach()), [p.grad.clone() for p in params]))
    return out


def _grad_errors(ref: list[torch.Tensor], other: list[torch.Tensor]) -> list[float]:
    """|other - ref| / |ref| (Frobenius norms) of each parameter tensor."""
    pairs = zip(ref, other, strict=True)
    return [float((b.double() - a.double()).norm() / a.norm().clamp_min(1e-12)) for a, b in pairs]


def _grad_error(ref: list[torch.Tensor], other: list[torch.Tensor]) -> float:
    """Worst, over parameter tensors, of |other - ref| / |ref|."""
    return max(_grad_errors(ref, other))


def _model_and_compiled(fmt=torch.contiguous_format):
    anchors = torch.tensor([[22, 7], [14, 14], [19, 19], [27, 27], [36, 37]], dtype=torch.float32)
    torch.manual_seed(0)
    model = build_model(_cfg().model, 4, anchors).train().to(memory_format=fmt)
    compiled, mode = compile_net(model, _cfg("compile=true"), torch.device("cpu"))
    assert mode == "torch.compile" and compiled is not model
    return model, compiled


def after_last_pool(model) -> list[bool]:
    """Per parameter: whether it lies after the backbone's last max-pool (no pool behind it)."""
    feats = list(model.backbone.features)
    last = max(k for k, m in enumerate(feats) if isinstance(m, torch.nn.MaxPool2d))
    late = {id(p) for m in feats[last + 1 :] for p in m.parameters()}
    late |= {id(p) for p in model.head.parameters()}
    return [id(p) in late for p in model.parameters()]


@needs_compile
@pytest.mark.slow
@pytest.mark.parametrize(
    "fmt", [torch.contiguous_format, torch.channels_last], ids=["nchw", "nhwc"]
)
def test_compiled_forward_and_backward_equal_eager(fmt):
    """In float64 the compiled gradients equal eager's to 1e-9 of each tensor's norm
    (4e-14 measured). float32 cannot be held to that before a max-pool: where two inputs of
    a pool window nearly tie, rounding in another order routes the gradient to the other one
    (seen: 2.3e-3 of the first layer's gradient on an AVX2 EPYC, 7.6e-6 on a Sapphire
    Rapids), so in float32 the loss must agree and the gradients of the layers after the last
    pool (7e-6 measured). A wrong gradient (a missed term, a wrong sign) is off by order 1.
    Both memory layouts: the tiny config trains channels-last (``channels_last: true``)."""
    model, compiled = _model_and_compiled(fmt)
    model64 = copy.deepcopy(model).double()
    compiled64, mode = compile_net(model64, _cfg("compile=true"), torch.device("cpu"))
    assert mode == "torch.compile"
    (l64_eager, g64_eager), (l64_comp, g64_comp) = _loss_and_grads(
        model64, [(model64, False), (compiled64, False)], fmt
    )
    e64 = _grad_errors(g64_eager, g64_comp)
    (l_eager, g_eager), (l_comp, g_comp) = _loss_and_grads(
        model, [(model, False), (compiled, False)], fmt
    )
    late = after_last_pool(model)
    e32 = [e for e, k in zip(_grad_errors(g_eager, g_comp), late, strict=True) if k]
    print(f"\nworst gradient difference: float64 {max(e64):.1e}, float32 late {max(e32):.1e}")
    assert l64_comp == pytest.approx(l64_eager, rel=1e-12) and max(e64) < 1e-9
    assert l_comp == pytest.approx(l_eager, rel=1e-5)
    assert len(e32) >= 3 and max(e32) < 1e-4


@needs_compile
@pytest.mark.slow
@pytest.mark.skipif(not cpu_runs_bfloat16(), reason="neither AMX nor AVX512-BF16 here")
def test_compiled_bfloat16_is_as_close_to_float32_as_eager_bfloat16():
    """bfloat16 rounds each layer's output to 8 bits of mantissa, and the fused kernels
    round at other points than eager: the compiled bfloat16 gradients need not equal the
    eager ones (0.23 of a tensor's norm apart, measured), but must approximate the float32
    gradients as well (0.44 and 0.47 of the norm at worst, measured)."""
    model, compiled = _model_and_compiled()
    (l32, g32), (l_eager, g_eager), (l_comp, g_comp) = _loss_and_grads(
        model, [(model, False), (model, True), (compiled, True)]
    )
    e_eager, e_comp = _grad_error(g32, g_eager), _grad_error(g32, g_comp)
    print(f"\nfrom float32: eager bfloat16 {e_eager:.3f}, compiled bfloat16 {e_comp:.3f}")
    assert l_comp == pytest.approx(l32, rel=2e-3) and l_eager == pytest.approx(l32, rel=2e-3)
    assert e_comp < 1.5 * e_eager


@needs_compile
@pytest.mark.slow
def test_compiled_run_trains_like_eager_and_writes_plain_checkpoints(toy, tmp_path):
    common = [f"data={toy}", "epochs=1", "batch_size=4", "limit_val=2", "augment.enabled=false"]
    comp = loop.train(_cfg(*common, f"out={tmp_path / 'c'}", "compile=true"), progress=False)
    eager = loop.train(_cfg(*common, f"out={tmp_path / 'e'}", "compile=false"), progress=False)
    assert comp.step_mode == "torch.compile" and eager.step_mode == "eager"
    assert comp.first_loss == pytest.approx(eager.first_loss, rel=1e-4)
    assert comp.last_loss == pytest.approx(eager.last_loss, rel=1e-3)
    ck_c = torch.load(comp.last, weights_only=True)
    ck_e = torch.load(eager.last, weights_only=True)
    for key in ("model", "raw_model"):
        assert list(ck_c[key]) == list(ck_e[key])  # no torch.compile prefixes in the keys


@needs_compile
def test_a_failing_compile_falls_back_to_eager(toy, tmp_path, monkeypatch, capsys):
    def broken_backend(gm, example_inputs):
        raise RuntimeError("this backend always fails")

    monkeypatch.setattr(
        loop,
        "compile_net",
        lambda net, cfg, dev: (torch.compile(net, backend=broken_backend), "torch.compile"),
    )
    common = [f"data={toy}", "epochs=1", "batch_size=4", "limit_val=2", "augment.enabled=false"]
    fell_back = loop.train(_cfg(*common, f"out={tmp_path / 'f'}", "compile=true"), progress=True)
    printed = capsys.readouterr()
    assert "torch.compile failed (" in printed.out + printed.err
    assert fell_back.step_mode.startswith("eager (torch.compile failed: ")
    assert "this backend always fails" in fell_back.step_mode
    monkeypatch.undo()
    eager = loop.train(_cfg(*common, f"out={tmp_path / 'e'}", "compile=false"), progress=False)
    # the backend failed before the compiled graph ran, so the eager redo is the whole step
    assert fell_back.first_loss == eager.first_loss
    assert fell_back.last_loss == eager.last_loss


def test_no_cxx_compiler_means_eager_with_a_note():
    from torch._inductor import config as inductor_config
    from torch._inductor.cpp_builder import cpp_compiler_search

    cpp_compiler_search.cache_clear()
    try:
        with inductor_config.patch({"cpp.cxx": (None, "no-such-c++-compiler")}):
            why = compile_blocker(torch.device("cpu"))
            net = torch.nn.Linear(2, 2)
            same, mode = compile_net(net, _cfg("compile=true"), torch.device("cpu"))
    finally:
        cpp_compiler_search.cache_clear()
    assert why is not None and "no-such-c++-compiler" in why
    assert same is net and mode.startswith("eager (") and "compile=true is skipped" in mode
