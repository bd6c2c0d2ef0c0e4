"""Closed loop in pybullet with the oracle: a handful of randomised episodes per condition
(the 200-episode figures come from ``vlink experiment``, not from here), determinism across
workers, and the two jobs' outputs."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

import vlink.controller as ctl_pkg
from vlink.controller.perception import WorldState
from vlink.errors import ConfigError
from vlink.study import experiment_job, run_job
from vlink.study.config import TeleopConfig
from vlink.study.experiment import Condition, run_conditions
from vlink.study.perception import OraclePerception
from vlink.study.scene import sample_scene

CFG = TeleopConfig(plot=False)
WITH, WITHOUT = Condition("direct", True), Condition("direct", False)


@pytest.fixture(scope="module")
def direct_runs():
    return run_conditions(CFG, [WITH, WITHOUT], episodes=5, seed=11, workers=1, record_first=0)


def test_direct_operator_with_avoidance_never_collides(direct_runs) -> None:
    with_ = [r for r in direct_runs if r.avoidance]
    assert all(r.success and not r.collided for r in with_)
    assert min(r.min_link_obstacle_m for r in with_) > 0.02
    assert max(r.active_distance_dev_mm for r in with_) < 2.0
    assert max(r.max_orientation_err_deg for r in with_) < 2.0
    assert max(r.max_speed_ratio for r in with_) <= 1.0 + 1e-12
    assert all(r.active_time_s > 0 and 0 < r.peak_force_n <= 12.0 for r in with_)


def test_direct_operator_without_avoidance_collides(direct_runs) -> None:
    without = [r for r in direct_runs if not r.avoidance]
    assert sum(r.collided for r in without) >= 4
    assert all(r.active_time_s == 0 and r.peak_force_n == 0 for r in without)


def test_noisy_late_oracle_and_careful_operator() -> None:
    cfg = TeleopConfig(plot=False, perception={"noise_sigma_m": 0.003, "delay_s": 0.033})
    conds = [WITH, Condition("careful", False)]
    runs = run_conditions(cfg, conds, episodes=3, seed=5, workers=1, record_first=0)
    assert all(r.success and not r.collided for r in runs)
    noisy = [r for r in runs if r.avoidance]
    assert min(r.min_tool_obstacle_m for r in noisy) > cfg.controller.threshold_m - 0.015


def test_oracle_delay_rate_and_noise() -> None:
    scene = sample_scene(CFG.scene, np.random.default_rng(0))
    world = WorldState(0.0, np.zeros(7), scene.obstacles)
    perc = OraclePerception(0.0, 0.05, 30.0, np.random.default_rng(0))
    assert perc.estimates(0.0, world) == []  # the first measurement is not out yet
    assert perc.estimates(0.049, world) == []
    est = perc.estimates(0.05, world)
    assert len(est) == 1 and est[0].stamp_s == 0.0
    np.testing.assert_allclose(est[0].center_world, scene.obstacles[0].center_world)
    assert perc.estimates(0.06, world)[0].stamp_s == 0.0  # same list until the next tick
    assert perc.estimates(1 / 30 + 0.05, world)[0].stamp_s == pytest.approx(1 / 30)
    noisy = OraclePerception(0.003, 0.0, 30.0, np.random.default_rng(0))
    errs = []
    for k in range(300):
        e = noisy.estimates(k / 30, world)[0]
        errs.append(e.center_world - scene.obstacles[0].center_world)
    assert np.std(errs) == pytest.approx(0.003, rel=0.1)


def test_results_do_not_depend_on_workers() -> None:
    one = run_conditions(CFG, [WITH], episodes=2, seed=3, workers=1, record_first=0)
    two = run_conditions(CFG, [WITH], episodes=2, seed=3, workers=2, record_first=0)
    assert [r.to_dict() for r in one] == [r.to_dict() for r in two]


def test_run_job_writes_the_summary_and_a_second_study_waits(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    rc = run_job.main(["--out", str(out), "--episodes", "2", "--seed", "1", "workers=1",
                       "perception.noise_sigma_m=0.003"])  # fmt: skip
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["episodes"]) == 2
    keys = {"operator": str, "avoidance": bool, "perception": str, "seed": int,
            "success": bool, "collided": bool, "min_tool_obstacle_m": float,
            "min_link_obstacle_m": float}  # fmt: skip
    for ep in summary["episodes"]:
        for k, typ in keys.items():
            assert isinstance(ep[k], typ), k
        assert ep["completion_time_s"] is None or isinstance(ep["completion_time_s"], float)
        assert ep["operator"] == "direct" and ep["avoidance"] and ep["perception"] == "oracle"
    assert (out / "top_view.png").stat().st_size > 10_000
    assert (out / "config.yaml").is_file()
    from vlink.cli import main
    from vlink.io import hold_folder

    capsys.readouterr()
    with hold_folder(out, "vlink run or experiment"):  # a study still running there
        assert main(["run", "--out", str(out), "--episodes", "1", "workers=1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "in use by another vlink run or experiment" in err, err
    assert len(json.loads((out / "summary.json").read_text())["episodes"]) == 2  # untouched


def test_experiment_job_table(tmp_path, capsys) -> None:
    out = tmp_path / "exp"
    assert experiment_job.main(["--out", str(out), "--episodes", "1", "--workers", "2"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["episodes"]) == 4
    assert {(e["operator"], e["avoidance"]) for e in summary["episodes"]} == {
        ("direct", True), ("direct", False), ("careful", True), ("careful", False)}  # fmt: skip
    assert len({e["goal"] for e in summary["episodes"]}) == 1  # the same scene everywhere
    report = (out / "report.md").read_text()
    assert "direct/with avoidance" in report and "completion time change" in report
    assert "completion time change" in capsys.readouterr().out
    assert (out / "completion_times.png").is_file()
    # the saved config replays what ran: both operators, with and without the avoidance
    saved = TeleopConfig.model_validate(yaml.safe_load((out / "config.yaml").read_text()))
    assert saved.operators == ("direct", "careful") and saved.avoidance == (True, False)


def test_experiment_refuses_keys_it_would_ignore_and_flags_against_overrides(
    tmp_path, capsys
) -> None:
    from vlink.cli import main

    out = tmp_path / "exp"
    for args, message in (
        (["experiment", "--out", str(out), "operators=[careful]"], "operators: vlink experiment"),
        (["run", "--out", str(out), "--episodes", "2", "episodes=1"], "'episodes=1' and the flag"),
        (["run", "--out", str(out), "perception.detector.model=m.onnx"], "the oracle, which would"),
        (["experiment", "--out", str(out), "perception.detector={rate_hz: 10}"], "give --perc"),
    ):
        assert main(args) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1, err
    assert not out.exists()


def test_a_flag_and_an_override_that_agree_are_one_setting() -> None:
    """The same value given twice is no conflict: a number either way, or a path written
    with ./ or a trailing / (argparse's Path flags drop both)."""
    from pathlib import Path

    from vlink.jobs import job_parser, resolve_config
    from vlink.training.val_job import ValConfig

    p = job_parser("val", None, None)
    p.add_argument("--data", type=Path)
    for flag, override in (("./d/test", "data=./d/test"), ("d/test/", "data=d/test/"),
                           ("d/test", "data=d//test")):  # fmt: skip
        args = p.parse_args(["--data", flag, override])
        cfg = resolve_config(ValConfig, args, [f"data={args.data}"])
        assert cfg.data == Path("d/test")
    args = p.parse_args(["--data", "d/test", "data=d/other"])
    with pytest.raises(ConfigError, match="disagree"):
        resolve_config(ValConfig, args, [f"data={args.data}"])
    rp = job_parser("run", None, "configs/sim/teleop.yaml")
    args = rp.parse_args(["episodes=2"])
    assert resolve_config(TeleopConfig, args, ["episodes=2"]).episodes == 2


def test_public_surface_imports() -> None:
    for name in ctl_pkg.__all__:
        assert getattr(ctl_pkg, name) is not None
    code = ("import sys, vlink.controller, vlink.controller.perception; "
            "print('pybullet' in sys.modules or 'matplotlib' in sys.modules)")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"  # the perception interface is a light import


def test_a_moving_ball_is_drawn_at_its_start_and_where_the_episodes_end() -> None:
    """Fig. 9a of a drifting ball: a faint disc at c0, the solid one at c0 + v T (T: the last
    recorded time over the episodes), each with its threshold circle; a still ball is one
    disc at c0."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    from vlink.study.plots import top_view_figure

    def discs(fig) -> list[tuple[float, float, float]]:
        ax = fig.axes[0]
        out = [(*p.center, p.radius) for p in ax.patches if isinstance(p, Circle)]
        plt.close(fig)
        return out

    d = CFG.controller.threshold_m
    cfg = TeleopConfig(plot=False, scene={"obstacle_speed": 0.2})
    eps = run_conditions(cfg, [WITH, WITHOUT], episodes=1, seed=4, workers=1, record_first=1)
    c0, v = np.array(eps[0].obstacle_center_m), np.array(eps[0].obstacle_velocity_mps)
    assert np.linalg.norm(v) == pytest.approx(0.2) and v[2] == 0.0
    t_end = max(ep.trajectory[-1][0] for ep in eps)
    assert t_end > 1.0
    c1, r = c0 + v * t_end, eps[0].obstacle_radius_m
    want = [(*c0[:2], r), (*c0[:2], d), (*c1[:2], r), (*c1[:2], d)]
    np.testing.assert_allclose(discs(top_view_figure(eps, d)), want, atol=1e-12)

    still = run_conditions(CFG, [WITH], episodes=1, seed=4, workers=1, record_first=1)
    assert still[0].obstacle_velocity_mps == [0.0, 0.0, 0.0]
    c = still[0].obstacle_center_m
    want = [(c[0], c[1], still[0].obstacle_radius_m), (c[0], c[1], d)]
    np.testing.assert_allclose(discs(top_view_figure(still, d)), want, atol=1e-12)
