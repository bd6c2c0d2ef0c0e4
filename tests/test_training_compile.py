"""``compile: true``: the torch.compile'd training step computes what the eager one does.

The identities: the compiled forward and backward give the eager loss and gradients (float32,
so only the order of floating-point sums differs); a compiled run writes the same plain
checkpoints as an eager one; where compiling fails at the first step, the run goes on
eagerly with the eager numbers; where no C++ compiler is found, compile is skipped.
"""

from __future__ import annotations

import pytest
import torch

from vlink.config import load_config
from vlink.detector import build_model
from vlink.jobs import default_path
from vlink.training import loop
from vlink.training.config import TrainConfig
from vlink.training.loss import RegionLoss

pytestmark = pytest.mark.skipif(
    loop.compile_blocker(torch.device("cpu")) is not None, reason="torch.compile cannot run here"
)

SMALL = ["model.input_size=[160,128]", "model.width=0.25", "amp=false", "threads=2"]


def _cfg(*extra: str) -> TrainConfig:
    return load_config(
        TrainConfig, default_path("configs/train/yolov2_tiny.yaml"), [*SMALL, *extra]
    )


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    from vlink.training.toy_data import write_toy_dataset

    return write_toy_dataset(tmp_path_factory.mktemp("toy"), {"train": 8, "val": 2}, seed=3)


def test_compiled_forward_and_backward_equal_eager():
    cfg = _cfg()
    anchors = torch.tensor([[22, 7], [14, 14], [19, 19], [27, 27], [36, 37]], dtype=torch.float32)
    torch.manual_seed(0)
    model = build_model(cfg.model, 4, anchors).train()
    w, h = cfg.model.input_size
    x = torch.rand(4, 3, h, w, generator=torch.Generator().manual_seed(1))
    boxes = torch.tensor([[0, 20.0, 30.0, 50.0, 62.0, 0.0], [2, 90.0, 40.0, 110.0, 61.0, 0.0]])
    targets = [boxes, boxes[:1], boxes[1:], boxes[:0]]
    loss_fn = RegionLoss(cfg.loss, model.coder)
    compiled, mode = loop.compile_net(model, cfg, torch.device("cpu"))
    assert mode == "torch.compile" and compiled is not model

    grads = []
    for net in (model, compiled):
        model.zero_grad(set_to_none=True)
        loss, _ = loss_fn(net(x), targets, 10**6)
        loss.backward()
        grads.append((float(loss.detach()), [p.grad.clone() for p in model.parameters()]))
    (l_eager, g_eager), (l_comp, g_comp) = grads
    assert l_comp == pytest.approx(l_eager, rel=1e-5)
    # per parameter tensor, relative to its norm: float32 sums in another order differ by
    # ~1e-5 of the norm (7.6e-6 measured); a wrong gradient (a missed term, a wrong sign) by order 1
    pairs = zip(g_eager, g_comp, strict=True)
    errs = [float((b - a).norm() / a.norm().clamp_min(1e-12)) for a, b in pairs]
    print(f"\nworst relative gradient difference {max(errs):.2e}")
    assert max(errs) < 1e-4, errs


def test_compiled_run_trains_like_eager_and_writes_plain_checkpoints(toy, tmp_path):
    common = [f"data={toy}", "epochs=1", "batch_size=4", "limit_val=2", "augment.enabled=false"]
    comp = loop.train(_cfg(*common, f"out={tmp_path / 'c'}", "compile=true"), progress=False)
    eager = loop.train(_cfg(*common, f"out={tmp_path / 'e'}", "compile=false"), progress=False)
    assert comp.first_loss == pytest.approx(eager.first_loss, rel=1e-4)
    assert comp.last_loss == pytest.approx(eager.last_loss, rel=1e-3)
    ck_c = torch.load(comp.last, weights_only=True)
    ck_e = torch.load(eager.last, weights_only=True)
    for key in ("model", "raw_model"):
        assert list(ck_c[key]) == list(ck_e[key])  # no torch.compile prefixes in the keys


def test_a_failing_compiler_falls_back_to_eager_at_the_first_step(
    toy, tmp_path, monkeypatch, capsys
):
    def broken_backend(gm, example_inputs):
        raise RuntimeError("this backend always fails")

    monkeypatch.setattr(
        loop, "compile_net", lambda net, cfg, dev: (torch.compile(net, backend=broken_backend), "x")
    )
    common = [f"data={toy}", "epochs=1", "batch_size=4", "limit_val=2", "augment.enabled=false"]
    fell_back = loop.train(_cfg(*common, f"out={tmp_path / 'f'}", "compile=true"), progress=True)
    printed = capsys.readouterr()
    assert "torch.compile failed (" in printed.out + printed.err
    monkeypatch.undo()
    eager = loop.train(_cfg(*common, f"out={tmp_path / 'e'}", "compile=false"), progress=False)
    # the backend failed before the compiled graph ran, so the eager redo is the whole step
    assert fell_back.first_loss == eager.first_loss
    assert fell_back.last_loss == eager.last_loss


def test_no_cxx_compiler_means_eager_with_a_note(monkeypatch):
    from torch._inductor import config as inductor_config
    from torch._inductor.cpp_builder import cpp_compiler_search

    monkeypatch.setattr(inductor_config.cpp, "cxx", (None, "no-such-c++-compiler"))
    cpp_compiler_search.cache_clear()
    try:
        why = loop.compile_blocker(torch.device("cpu"))
        net = torch.nn.Linear(2, 2)
        same, mode = loop.compile_net(net, _cfg("compile=true"), torch.device("cpu"))
    finally:
        monkeypatch.undo()
        cpp_compiler_search.cache_clear()
    assert why is not None and "C++ compiler" in why
    assert same is net and mode.startswith("eager (") and "compile=true is skipped" in mode
