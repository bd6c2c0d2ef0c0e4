"""The calibration procedure recovers known parameters from a model whose answer is known,
and runs the without-condition only."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from vlink.userstudy.calibrate import CalibrationTargets, calibrate, calibration_specs
from vlink.userstudy.config import HumanModelConfig
from vlink.userstudy.store import TrialRecord


def test_calibrate_recovers_the_sigma_and_time_scale_of_a_known_model():
    # a stand-in trial whose law is known: scene k collides when sigma * |z_k| > 0.05 m
    # (z_k fixed per scene: common random numbers), and takes 40 s x time_scale (+3 s
    # non-skilled); the fitted sigma must then put each target rate's quantile at 0.05 m
    conditions = []

    def run(cfg: HumanModelConfig, spec, skill: str) -> TrialRecord:
        conditions.append(spec.condition)
        z = abs(np.random.default_rng(spec.scene_seed).normal())
        sd = cfg.depth_sigma_m[skill]
        t = 40.0 * cfg.time_scale + (3.0 if skill == "non-skilled" else 0.0)
        return TrialRecord("c", skill, spec.condition, spec.index, False, spec.goal,
                           spec.scene_seed, "stand-in", True, int(sd * z > 0.05), t, 0.1,
                           0.6)  # fmt: skip

    targets = CalibrationTargets(scenes=400, sigma_grid_m=tuple(np.linspace(0, 0.3, 61)))
    res = calibrate(HumanModelConfig(), targets, ("red_ball", "white_ball"), run)
    assert set(conditions) == {"without"}  # the with-condition is never run
    for g, rate in targets.collision_rate.items():
        # P(sigma |z| > 0.05) = rate  <=>  sigma = 0.05 / Phi^-1(1 - rate / 2)
        want = 0.05 / stats.norm.ppf(1 - rate / 2)
        assert res["depth_sigma_m"][g] == pytest.approx(want, rel=0.12)
        assert res["fitted"]["collision_rate"][g] == pytest.approx(rate, abs=0.04)
    assert res["time_scale"] == pytest.approx((50.64 - 1.5) / 40.0, rel=1e-3)
    assert res["fitted"]["mean_time_s"] == pytest.approx(50.64, rel=1e-3)


def test_the_calibration_scenes_are_their_own():
    t = CalibrationTargets(scenes=10)
    a = calibration_specs(t, ("red_ball", "yellow_ball", "white_ball"))
    assert a == calibration_specs(t, ("red_ball", "yellow_ball", "white_ball"))
    assert len({s.scene_seed for s in a}) == 10 and {s.condition for s in a} == {"without"}
    assert a != calibration_specs(CalibrationTargets(scenes=10, seed=1), ("red_ball",) * 3)
