"""The torch twin of an exported file: it computes what the trained model computed, at the
export's input size and at any other, from the (batch-norm-folded) file alone."""

from __future__ import annotations

import dataclasses

import numpy as np
import onnx
import pytest
import torch

from vlink.detector import ModelConfig, OnnxDetector, PostConfig, TorchDetector, build_model
from vlink.detector.export import export_model, to_onnx_bytes
from vlink.errors import ModelError

torch.set_num_threads(1)
NAMES = ["blue_ball", "red_ball"]
ANCHORS = [[12.0, 12.0], [20.0, 20.0], [28.0, 28.0], [36.0, 36.0], [48.0, 48.0]]
SIZE, OTHER = (160, 128), (224, 192)
CASES = {
    "darknet19 (passthrough)": ModelConfig(arch="darknet19", width=0.125, input_size=SIZE),
    "tiny, stride 16, channels": ModelConfig(
        input_size=SIZE, stride=16, channels=(8, 8, 16, 16, 24, 24, 32)
    ),
}


def trained_like(cfg: ModelConfig) -> torch.nn.Module:
    """A model whose batch norms have non-trivial statistics and affine terms, so that
    folding them into the convolutions changes every weight."""
    with torch.random.fork_rng():
        torch.manual_seed(0)
        model = build_model(cfg, len(NAMES), ANCHORS).eval()
        with torch.no_grad():
            for m in model.modules():
                if isinstance(m, torch.nn.BatchNorm2d):
                    m.running_mean.uniform_(-0.1, 0.1)
                    m.running_var.uniform_(0.5, 1.5)
                    m.weight.uniform_(0.8, 1.2)
                    m.bias.uniform_(-0.1, 0.1)
    return model


def export(cfg: ModelConfig, path) -> torch.nn.Module:
    model = trained_like(cfg)
    post = PostConfig(conf_threshold=0.3)
    export_model(model, NAMES, SIZE, post, path, arch=cfg.arch, width=cfg.width,
                 channels=cfg.channels)  # fmt: skip
    return model


def raw(model: torch.nn.Module, x: np.ndarray) -> np.ndarray:
    with torch.inference_mode():
        return model(torch.from_numpy(x)).numpy()


@pytest.mark.parametrize("case", list(CASES))
def test_twin_reproduces_the_trained_model_at_the_export_size_and_another(tmp_path, case):
    cfg = CASES[case]
    model = export(cfg, tmp_path / "m.onnx")
    twin = TorchDetector.from_onnx(tmp_path / "m.onnx")
    assert twin.class_names == NAMES and twin.input_size == SIZE
    assert twin.conf_threshold == 0.3
    rng = np.random.default_rng(1)
    for w, h in (SIZE, OTHER):  # fully convolutional: any multiple of 32
        x = rng.random((2, 3, h, w), dtype=np.float32)
        assert np.abs(raw(twin.model, x) - raw(model, x)).max() <= 1e-4


def test_a_re_export_at_another_input_size_runs_the_same_network(tmp_path):
    cfg = CASES["tiny, stride 16, channels"]
    model = export(cfg, tmp_path / "m.onnx")
    src = OnnxDetector(tmp_path / "m.onnx", threads=1)
    twin = TorchDetector.from_onnx(src.path)
    meta = dataclasses.replace(src.meta, input_size=OTHER)
    (tmp_path / "big.onnx").write_bytes(to_onnx_bytes(twin.model, OTHER, meta))
    big = OnnxDetector(tmp_path / "big.onnx", threads=1)
    assert big.input_size == OTHER and big.meta.anchors == src.meta.anchors
    x = np.random.default_rng(2).random((1, 3, OTHER[1], OTHER[0]), dtype=np.float32)
    assert np.abs(big.raw(x)[0] - raw(model, x)).max() <= 1e-4


def test_a_file_whose_graph_is_not_its_metadatas_architecture_is_refused(tmp_path):
    export(CASES["darknet19 (passthrough)"], tmp_path / "m.onnx")
    proto = onnx.load(str(tmp_path / "m.onnx"))
    for p in proto.metadata_props:
        if p.key == "width":
            p.value = "0.25"  # the file's convolutions are those of width 0.125
    onnx.save(proto, str(tmp_path / "wrong.onnx"))
    OnnxDetector(tmp_path / "wrong.onnx", threads=1)  # onnxruntime alone cannot tell
    with pytest.raises(ModelError, match=r"wrong.onnx'.*do not fit the metadata's arch"):
        TorchDetector.from_onnx(tmp_path / "wrong.onnx")
