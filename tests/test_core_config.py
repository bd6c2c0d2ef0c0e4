"""Typed configs: overrides, validation errors naming the key path, frozen models."""

from __future__ import annotations

import pytest
from pydantic import Field, ValidationError

from vlink.config import Config, apply_overrides, load_config, parse_override
from vlink.errors import ConfigError


class Noise(Config):
    enabled: bool = True
    sigma: float = Field(0.1, ge=0)


class Job(Config):
    noise: Noise = Noise()
    frames: int = Field(10, gt=0)
    classes: tuple[str, ...] = ("blue_ball",)


def test_overrides_are_typed_yaml_scalars():
    assert parse_override("a.b=3") == (["a", "b"], 3)
    assert parse_override("a=false") == (["a"], False)
    assert parse_override("a=[1, 2]") == (["a"], [1, 2])
    assert parse_override("a=hello") == (["a"], "hello")
    assert parse_override("a=") == (["a"], "")


def test_load_yaml_then_overrides(tmp_path):
    p = tmp_path / "job.yaml"
    p.write_text("frames: 4\nnoise:\n  sigma: 0.5\n")
    cfg = load_config(Job, p, ["noise.enabled=false"])
    assert cfg.frames == 4 and cfg.noise.sigma == 0.5 and cfg.noise.enabled is False


@pytest.mark.parametrize(
    ("overrides", "needle"),
    [
        (["noise.bogus=1"], "noise.bogus: unknown key; accepted: enabled, sigma"),
        (["noise.sigma=-1"], "noise.sigma: Input should be greater than or equal to 0"),
        (["frames=abc"], "frames:"),
        (["frames=1", "noise=3"], "noise:"),
        (["frames=1", "frames.x=1"], "frames is a value, not a section"),
        (["justaword"], "not of the form key.sub=value"),
    ],
)
def test_bad_keys_and_values_name_the_path(overrides, needle):
    with pytest.raises(ConfigError) as e:
        load_config(Job, None, overrides)
    assert needle in str(e.value)
    if ":" in needle:  # a value the model rejected: the message says where it came from
        assert str(e.value).startswith("invalid key=value overrides")


def test_validation_messages_are_not_repeated_or_cascaded() -> None:
    """A bad item of a list is one line (not also "too short"); a validator's message is not
    prefixed with pydantic's "Value error," or "<root>", nor followed by the value it names."""
    from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

    from vlink.config import format_validation_error

    class M(BaseModel):
        model_config = ConfigDict(extra="forbid")
        items: tuple[int, ...] = Field((1,), min_length=1)
        lo: float = 0.0
        hi: float = 1.0

        @model_validator(mode="after")
        def _order(self):
            if self.lo > self.hi:
                raise ValueError(f"lo must be <= hi, got {[self.lo, self.hi]}")
            return self

    with pytest.raises(ValidationError) as e:
        M.model_validate({"items": ["x"]})
    msg = format_validation_error(e.value, "src")
    assert msg.startswith("invalid src: items.0: ") and "\n" not in msg and "too_short" not in msg
    with pytest.raises(ValidationError) as e:
        M.model_validate({"items": []})  # too short on its own: kept
    assert "at least 1 item" in format_validation_error(e.value, "src")
    with pytest.raises(ValidationError) as e:
        M.model_validate({"lo": 2.0})
    msg = format_validation_error(e.value, "src")
    assert msg == "invalid src: lo must be <= hi, got [2.0, 1.0]", msg


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config(Job, tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="is a folder, not a file"):
        load_config(Job, tmp_path)
    bad = tmp_path / "bad.yaml"
    bad.write_text("frames: [1,\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(Job, bad)
    lst = tmp_path / "list.yaml"
    lst.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="must hold a mapping"):
        load_config(Job, lst)


def test_configs_are_frozen_and_round_trip(tmp_path):
    cfg = load_config(Job, None, ["frames=7"])
    with pytest.raises(ValidationError):
        cfg.frames = 3  # type: ignore[misc]
    cfg.save(tmp_path / "resolved.yaml")
    assert load_config(Job, tmp_path / "resolved.yaml") == cfg


def test_apply_overrides_does_not_mutate_input():
    data = {"noise": {"sigma": 1.0}}
    out = apply_overrides(data, ["noise.sigma=2"])
    assert data == {"noise": {"sigma": 1.0}} and out == {"noise": {"sigma": 2}}


def _config_classes() -> list[type[Config]]:
    """Every Config subclass the jobs import."""
    import importlib

    from vlink.cli import JOBS

    for module, _ in JOBS.values():
        importlib.import_module(module)
    found, todo = [], list(Config.__subclasses__())
    while todo:
        cls = todo.pop()
        found.append(cls)
        todo += cls.__subclasses__()
    return sorted(found, key=lambda c: f"{c.__module__}.{c.__qualname__}")


def test_every_seed_of_every_config_refuses_a_negative_value() -> None:
    """numpy's and torch's generators take seeds >= 0: a negative one is the config's error,
    not a traceback from deep in a job."""
    seeds = [
        (cls, name)
        for cls in _config_classes()
        for name, field in cls.model_fields.items()
        if (name == "seed" or name.endswith("_seed")) and field.annotation is int
    ]
    assert len(seeds) >= 6
    for cls, name in seeds:
        with pytest.raises(ValidationError) as info:
            cls.model_validate({name: -1})
        assert any(e["loc"] == (name,) for e in info.value.errors()), f"{cls.__name__}.{name}"


def test_a_shipped_config_named_by_its_repository_path_is_found_from_any_folder(
    tmp_path, monkeypatch, capsys
):
    """``vlink run configs/sim/teleop.yaml`` run outside the repository had read "not found";
    a file of that name in the current folder still wins, and a missing one is still named."""
    from pathlib import Path

    from vlink.jobs import default_path, split_rest
    from vlink.study.config import TeleopConfig

    monkeypatch.chdir(tmp_path)
    path, rest = split_rest(["configs/sim/teleop.yaml", "episodes=1"], None)
    assert path == default_path("configs/sim/teleop.yaml") and path.is_file()
    assert rest == ["episodes=1"]
    assert f"using the shipped {path}" in capsys.readouterr().err
    assert split_rest(["../configs/sim/teleop.yaml"], None)[0] == Path("../configs/sim/teleop.yaml")
    (tmp_path / "configs" / "sim").mkdir(parents=True)
    (tmp_path / "configs" / "sim" / "teleop.yaml").write_text("{}\n")
    assert split_rest(["configs/sim/teleop.yaml"], None)[0] == Path("configs/sim/teleop.yaml")
    with pytest.raises(ConfigError, match=r"'configs/sim/nope\.yaml' not found"):
        load_config(TeleopConfig, split_rest(["configs/sim/nope.yaml"], None)[0], [])


@pytest.mark.parametrize(
    ("job", "config", "whose"),
    [
        ("train", "configs/data/kinect2_balls.yaml", "vlink synth"),
        ("synth", "configs/train/yolov2_tiny.yaml", "vlink train"),
        ("eval-loc", "configs/sim/teleop.yaml", "vlink run or experiment"),
        ("run", "configs/loc/eval.yaml", "vlink eval-loc"),
    ],
)
def test_another_job_s_config_is_named_as_such_in_one_line(job, config, whose, tmp_path, capsys):
    """It had listed every key as unknown, a dozen lines, without naming the mix-up."""
    from vlink.cli import main
    from vlink.jobs import default_path

    argv = [job, str(default_path(config)), "--out", str(tmp_path / "o")]
    argv += ["--data", str(tmp_path)] if job in ("train", "eval-loc") else []
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"is a config of {whose}, not of this job" in err, err
    assert not (tmp_path / "o").exists()


def test_a_config_of_this_job_with_a_typo_still_names_the_key(tmp_path, capsys):
    from vlink.cli import main

    bad = tmp_path / "t.yaml"
    bad.write_text("batch_sise: 8\n")  # all its keys unknown, but no other job's either
    assert main(["train", str(bad), "--data", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "batch_sise: unknown key" in capsys.readouterr().err


class Numbers(Config):
    n: int = 1
    x: float | None = None
    size: tuple[int, int] = (1, 2)
    many: tuple[float, ...] = ()
    weights: dict[str, float] = Field(default_factory=dict)
    flag: bool = False
    either: int | bool = 0


BOOLS_FOR_NUMBERS = [("n=yes", "n"), ("x=on", "x"), ("size=[true, 2]", "size"),
                     ("many=[1, off]", "many"), ("weights={a: true}", "weights")]  # fmt: skip


@pytest.mark.parametrize(("override", "key"), BOOLS_FOR_NUMBERS)
def test_a_boolean_is_not_taken_for_a_number(override, key) -> None:
    """pydantic takes True as 1: ``limit=yes`` had meant ``limit=1`` without a word."""
    with pytest.raises(ConfigError, match=rf"{key}: a number is expected, not a boolean"):
        load_config(Numbers, None, [override])
    cfg = load_config(Numbers, None, ["flag=yes", "either=true", "n=3", "x=0", "size=[0, 1]"])
    assert cfg.flag is True and cfg.either is True and (cfg.n, cfg.x, cfg.size) == (3, 0.0, (0, 1))


REPEATS = [
    ["epochs=2", "epochs=3"],
    ["epochs=2", "epochs=2"],
    ["model.width=1", "model={width: 2}"],
    ["model={width: 2}", "model.width=1"],
]


@pytest.mark.parametrize("items", REPEATS)
def test_one_key_set_by_two_overrides_is_refused(items) -> None:
    """The later had silently won; which one the user meant is unknown."""
    from vlink.jobs import job_parser, resolve_config
    from vlink.training.config import TrainConfig

    args = job_parser("train", None, "configs/train/yolov2_tiny.yaml").parse_args(items)
    with pytest.raises(ConfigError, match=r"overrides '.+' and '.+' both set (epochs|model): give"):
        resolve_config(TrainConfig, args)
