"""A person's trials through vlink teleop: `vlink study scenes` writes a condition's planned
trials as a scenes file vlink teleop reads, `vlink study import` takes the session's
summary.json (as vlink teleop's records write it) back into the study."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vlink.cli import main
from vlink.errors import DataError
from vlink.study.episode import run_episode
from vlink.study.perception import make_perception
from vlink.study.scene import scene_from_spec
from vlink.study.scenes_file import load_scenes, with_scenes
from vlink.userstudy.bridge import import_session
from vlink.userstudy.config import UserStudyConfig
from vlink.userstudy.simulated import teleop_config
from vlink.userstudy.store import StudyStore
from vlink.userstudy.trials import trial_scene


@pytest.fixture
def study(tmp_path):
    cfg = UserStudyConfig(participants=[{"id": "P01", "skill": "non-skilled"}], trials=2,
                          practice_trials=1, time_limit_s=40.0)  # fmt: skip
    return StudyStore.setup(cfg, tmp_path / "S")


def _teleop_session(store, scenes_path, out, avoidance):
    """Run the scenes file's scenes as vlink teleop's session does and write its records."""
    from vlink.controller.kinematics import ArmModel
    from vlink.study.sim import SimWorld
    from vlink.teleop.records import TrialRecords

    teleop = with_scenes(teleop_config(store.cfg), scenes_path)
    arm = ArmModel(teleop.arm.tool_offset, tool_radius=teleop.arm.tool_radius_m)
    records = TrialRecords(out, {"device": "scripted stand-in for a person"})
    with SimWorld(teleop.arm.tool_offset, teleop.arm.tool_radius_m) as world:
        for i, spec in enumerate(teleop.scenes):
            perc = make_perception("oracle", teleop.perception, np.random.default_rng(i))
            res = run_episode(teleop, scene_from_spec(spec, i), "direct", avoidance, perc,
                              "oracle", np.random.default_rng(i), world, arm)  # fmt: skip
            records.append(res)
    return json.loads((out / "summary.json").read_text())["episodes"]


def test_scenes_out_trials_in(study, tmp_path):
    path = tmp_path / "without.yaml"
    assert main(["study", "scenes", str(study.folder), "--participant", "P01", "--condition",
                 "without", "--out", str(path)]) == 0  # fmt: skip
    specs = load_scenes(path)
    plan = study.plan("P01")
    trials = [t for t in plan.trials if t.condition == "without"]
    assert [s.name for s in specs] == [t.key for t in trials]  # practice first, in order
    teleop = teleop_config(study.cfg)
    for spec, t in zip(specs, trials, strict=True):
        sc = trial_scene(teleop, t)
        assert np.allclose(spec.goal, sc.goal) and np.allclose(spec.start, sc.start)
        assert np.allclose(spec.obstacles[0].center, sc.obstacles[0].center_world)
    out = study.participant_dir("P01") / "teleop" / "without"
    episodes = _teleop_session(study, path, out, avoidance=False)
    assert main(["study", "import", str(study.folder), "--participant", "P01", "--condition",
                 "without"]) == 0  # fmt: skip
    got = {r.key: r for r in study.trials("P01")}
    assert set(got) == {t.key for t in trials}
    for ep in episodes:
        r = got[ep["scene_name"]]
        assert r.operator == "person" and r.skill == "non-skilled"
        assert r.completion_time_s == ep["completion_time_s"]
        assert r.collisions == int(ep["collided"]) and r.success == ep["success"]
    assert import_session(study, "P01", "without") == []  # a second import adds nothing
    # a session run with the avoidance on is not the without condition's
    wrong = tmp_path / "wrong"
    _teleop_session(study, path, wrong, avoidance=True)
    for f in study.participant_dir("P01").glob("trials/*.json"):
        f.unlink()
    with pytest.raises(DataError, match="ran with the avoidance on"):
        import_session(study, "P01", "without", wrong)


def test_an_episode_of_another_scene_is_refused(study, tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "summary.json").write_text(
        json.dumps({"episodes": [{"scene_name": "with-07", "avoidance": True, "success": True}]})
    )
    with pytest.raises(DataError, match="episode 0 is scene 'with-07', not a trial of P01"):
        import_session(study, "P01", "with", tmp_path / "x")
    (tmp_path / "x" / "summary.json").write_text("[1, 2")
    with pytest.raises(DataError, match=r"teleop summary .* is corrupt"):
        import_session(study, "P01", "with", tmp_path / "x")
    assert main(["study", "scenes", str(study.folder), "--participant", "P01", "--condition",
                 "assisted", "--out", str(tmp_path / "s.yaml")]) == 2  # fmt: skip
