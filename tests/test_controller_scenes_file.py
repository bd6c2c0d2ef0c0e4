"""Explicit scenes (``vlink run --scenes FILE``): a good file runs one episode per scene and
per condition, with the scene's index and name in summary.json; each bad file is one line
naming what is wrong, before any episode runs (exit 2 from the command)."""

from __future__ import annotations

import json

import pytest

from vlink.errors import ConfigError
from vlink.study.config import TeleopConfig
from vlink.study.scenes_file import load_scenes, with_scenes
from vlink.study.study import check_scenes

GOOD = {
    "scenes": [
        {"name": "above", "start": [0.41, -0.41, 0.45], "goal": [0.526, 0.245, 0.45],
         "obstacles": [{"center": [0.468, -0.08, 0.63], "radius": 0.06}]},
        {"start": [0.41, -0.41, 0.45], "goal": [0.56, 0.15, 0.45],
         "obstacles": [{"center": [0.48, -0.13, 0.45], "radius": 0.05,
                        "velocity": [0.0, 0.02, 0.0]}]},
    ]
}  # fmt: skip


NEGATIVE = {"center": [0.5, 0, 0.6], "radius": -0.1}
IN_THE_WRIST = {
    "name": "wrist in the ball", "start": [0.41, -0.41, 0.45], "goal": [0.526, 0.245, 0.45],
    "obstacles": [{"center": [0.41, -0.41, 0.64], "radius": 0.06}],
}  # fmt: skip


def write(tmp_path, data, name="scenes.json"):
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else json.dumps(data), encoding="utf-8")
    return p


def test_a_good_file_gives_one_episode_per_scene_and_condition(tmp_path) -> None:
    from vlink.study.experiment import Condition
    from vlink.study.study import run_study

    cfg = with_scenes(TeleopConfig(plot=False, workers=1), write(tmp_path, GOOD))
    assert cfg.episodes == 2 and cfg.scenes[0].name == "above"
    conds = [Condition("direct", True), Condition("careful", False)]
    res = run_study(cfg, conds, tmp_path / "out", "test", show_progress=False)
    eps = json.loads((tmp_path / "out" / "summary.json").read_text())["episodes"]
    assert len(eps) == 4
    assert [(e["scene_index"], e["scene_name"]) for e in eps] == [
        (0, "above"), (0, "above"), (1, ""), (1, "")]  # fmt: skip
    assert eps[2]["obstacles"][0]["velocity"] == [0.0, 0.02, 0.0]
    assert not any(e.collided for e in res.episodes if e.avoidance)


def test_yaml_files_read_as_json_ones(tmp_path) -> None:
    import yaml

    a = load_scenes(write(tmp_path, GOOD))
    b = load_scenes(write(tmp_path, yaml.safe_dump(GOOD), "scenes.yaml"))
    assert a == b


@pytest.mark.parametrize(
    "data, message",
    [
        ({"scenes": [{"goal": [0.5, 0, 0.45]}]}, r"scenes\[0\]\.start: missing key"),
        ('{"scenes": [{"start": [NaN, 0, 0.45], "goal": [0.5, 0, 0.45]}]}', r"scenes\[0\]\.start"),
        ({"scenes": [{**GOOD["scenes"][0], "obstacles": [NEGATIVE]}]},
         r"scenes\[0\]\.obstacles\[0\]\.radius: Input should be greater than 0"),
        ({"scenes": []}, "'scenes' is empty"),
        ({"scene": []}, "needs a top-level key 'scenes'"),
        ("{not json", "is not valid JSON or YAML"),
    ],
)  # fmt: skip
def test_bad_files_are_one_line_naming_the_problem(tmp_path, data, message) -> None:
    with pytest.raises(ConfigError, match=message) as e:
        load_scenes(write(tmp_path, data))
    assert "\n" not in str(e.value)


def test_an_unreadable_file_is_one_line(tmp_path) -> None:
    with pytest.raises(ConfigError, match="cannot be read"):
        load_scenes(tmp_path / "missing.yaml")
    with pytest.raises(ConfigError, match="cannot be read"):
        load_scenes(tmp_path)  # a folder


def test_an_arm_that_starts_in_contact_is_refused_naming_the_scene(tmp_path) -> None:
    """The wrist of the start pose inside a ball: refused with the scene's index and the link,
    where the tool-point check alone let it start (the tool point is 0.19 m from the ball)."""
    bad = {"scenes": [GOOD["scenes"][1], IN_THE_WRIST]}
    cfg = with_scenes(TeleopConfig(plot=False), write(tmp_path, bad))
    with pytest.raises(
        ConfigError, match=r"scene 1 \(wrist in the ball\): lbr_iiwa_link_\d touches"
    ):
        check_scenes(cfg)


def test_an_unreachable_start_is_refused_naming_the_scene(tmp_path) -> None:
    bad = {"scenes": [{**GOOD["scenes"][0], "start": [1.5, 0.0, 0.45]}]}
    cfg = with_scenes(TeleopConfig(plot=False), write(tmp_path, bad))
    with pytest.raises(ConfigError, match=r"scene 0 \(above\): start .* out of the arm's reach"):
        check_scenes(cfg)


def test_the_command_exits_2_with_one_line(tmp_path, capsys) -> None:
    from vlink.cli import main

    rc = main(
        ["run", "--scenes", str(write(tmp_path, {"scenes": []})), "--out", str(tmp_path / "o")]
    )
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "'scenes' is empty" in err
