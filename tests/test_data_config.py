"""The synth config: shipped YAML = defaults with every key documented; split assignment."""

from __future__ import annotations

import re

import pytest
from pydantic import BaseModel

from vlink.config import load_config
from vlink.data.config import SPLITS, SynthConfig
from vlink.data.synth_job import DEFAULT_CONFIG, parse_shard, weights_note
from vlink.data.writer import split_counts, split_of
from vlink.errors import ConfigError
from vlink.jobs import default_path


def _keys(model: type[BaseModel], prefix: str = "") -> list[str]:
    out = []
    for name, f in model.model_fields.items():
        out.append(prefix + name)
        if isinstance(f.annotation, type) and issubclass(f.annotation, BaseModel):
            out += _keys(f.annotation, prefix + name + ".")
    return out


def test_shipped_config_is_the_defaults_and_documents_every_key():
    path = default_path(DEFAULT_CONFIG)
    assert load_config(SynthConfig, path) == SynthConfig()
    documented: dict[str, bool] = {}  # dotted key -> has a comment on its line
    stack: list[tuple[int, str]] = []
    for line in path.read_text().splitlines():
        m = re.match(r"(\s*)([a-z_]+):", line)
        if not m:
            continue
        indent = len(m.group(1))
        while stack and stack[-1][0] >= indent:
            stack.pop()
        key = ".".join([*(k for _, k in stack), m.group(2)])
        documented[key] = "#" in line
        stack.append((indent, m.group(2)))
    for key in _keys(SynthConfig):
        assert key in documented, f"{key} missing from {DEFAULT_CONFIG}"
        parent = key.rpartition(".")[0]
        # documented on its own line, or self-explanatory inside a documented section
        assert documented[key] or documented.get(parent), f"{key} has no comment"
    assert set(documented) <= set(_keys(SynthConfig))


def test_split_counts_sum_and_follow_proportions():
    for frames in (1, 2, 7, 10, 999):
        cfg = SynthConfig(frames=frames)
        counts = split_counts(cfg)
        assert sum(counts.values()) == frames
    assert split_counts(SynthConfig(frames=1000)) == {"train": 800, "val": 100, "test": 100}
    cfg = SynthConfig(frames=10, splits={"train": 1, "val": 0, "test": 1})
    assert split_counts(cfg) == {"train": 5, "val": 0, "test": 5}


def test_split_proportions_that_do_not_sum_to_1_are_named_with_the_counts():
    assert weights_note(SynthConfig(frames=100)) is None
    close = {"train": 0.7, "val": 0.2, "test": 0.1}  # sums to 0.9999999999999999
    assert weights_note(SynthConfig(frames=100, splits=close)) is None
    note = weights_note(SynthConfig(frames=190, splits={"test": 1}))  # the others stay 0.8, 0.1
    assert note is not None
    assert "train 0.8 + val 0.1 + test 1 = 1.9, not 1" in note
    assert "80 train / 10 val / 100 test frames" in note
    assert note.endswith("(to share them otherwise, give all three, summing to 1)")


def test_split_of_is_contiguous_and_complete():
    cfg = SynthConfig(frames=23)
    seen = {s: [] for s in SPLITS}
    for i in range(cfg.frames):
        s, local = split_of(i, cfg)
        seen[s].append(local)
    for s, n in split_counts(cfg).items():
        assert seen[s] == list(range(n))
    with pytest.raises(ValueError):
        split_of(23, cfg)


@pytest.mark.parametrize(
    "override, needle",
    [
        ("balls.count_min=7", "count_max"),
        ("balls.radius_max=0.01", "radius_max"),
        ("camera.far=0.2", "far"),
        ("splits={train: 0, val: 0, test: 0}", "not all be 0"),
        ("classes=[{name: a, rgb: [0, 0, 2]}]", "colour"),
        ("classes=[{name: a, rgb: [0, 0, 1]}, {name: a, rgb: [1, 0, 0]}]", "unique"),
        ("noise.lateral.sigma=1", "unknown key"),
        ("frames=0", "frames"),
        ("frames=99999999999999999999", "less than or equal to 10000000"),  # had hung
    ],
)
def test_bad_values_name_their_key(override, needle):
    with pytest.raises(ConfigError, match=re.escape(needle)):
        load_config(SynthConfig, None, [override])


def test_parse_shard():
    assert parse_shard("1/4") == (1, 4)
    for bad in ("4/4", "-1/2", "a/b", "1"):
        with pytest.raises(ConfigError):
            parse_shard(bad)


@pytest.mark.parametrize(
    "override, says",
    [
        ("appearance.light_strength_min=1.5", "light_strength_max (1.2) < light_strength_min"),
        ("appearance.ambient_min=0.9", "ambient_max (0.8) < ambient_min"),
        ("noise.dropout.min_range_m=5", "no depth would be valid"),
    ],
)
def test_ranges_that_would_fail_mid_run_or_give_empty_depth_are_refused(override, says):
    with pytest.raises(ConfigError, match=re.escape(says)):
        load_config(SynthConfig, default_path(DEFAULT_CONFIG), [override])
