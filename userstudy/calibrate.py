"""Calibrating the human-operator model on the paper's figures *without* the algorithm.

Targets (:class:`CalibrationTargets`): the mean completion time without the algorithm,
50.64 s (Sec. 5.2), and the per-trial collision rate of each skill group without it
(Fig. 9b). The paper's text gives no number for Fig. 9b, only that non-skilled operators
collided "dramatically" more often (Sec. 5.1) and that "even experienced subjects were
occasionally hit the robot with obstacles" (Sec. 6); the defaults, 0.15 for skilled and
0.50 for non-skilled operators, are this reading, to be replaced by the figure's values
where they are known (docs/userstudy.md).

Parameters fitted (everything else keeps its documented literature value):

1. σ_depth per group (``depth_sigma_m``), for the collision rates. The detour geometry does
   not depend on the time constants, so one curve serves both groups: the collision rate
   of the calibration scenes is measured on a grid of σ (common random numbers: the same
   scenes, goals and noise at every σ, at ``time_scale`` 0.3 to save time), and each
   group's σ is the linear interpolation where the curve first reaches its target.
2. ``time_scale`` (multiplying Fitts's a and b and the dwell), for the mean time: with the
   σ's fixed, s ← s · 50.64 / T̄(s) on the calibration scenes (both groups, equally
   many), ``iterations`` times (T̄ is close to proportional to s).

Only the without-condition is ever run here: no parameter sees the with-condition.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from pydantic import Field

from vlink.config import Config
from vlink.userstudy.config import HumanModelConfig
from vlink.userstudy.protocol import TrialSpec
from vlink.userstudy.store import TrialRecord


class CalibrationTargets(Config):
    """The paper's without-algorithm figures the model is fitted to."""

    time_without_s: float = Field(50.64, gt=0)
    collision_rate: dict[str, float] = Field(
        default_factory=lambda: {"skilled": 0.15, "non-skilled": 0.50}
    )
    scenes: int = Field(40, ge=4, le=10000)
    seed: int = Field(2024, ge=0)
    sigma_grid_m: tuple[float, ...] = (0.0, 0.02, 0.04, 0.06, 0.08, 0.11, 0.15, 0.2)
    iterations: int = Field(2, ge=1, le=10)


def calibration_specs(targets: CalibrationTargets, goals: Sequence[str]) -> list[TrialSpec]:
    """The calibration scenes: without-condition trials, goals uniform, from their own seed
    (not any study's)."""
    rng = np.random.default_rng([targets.seed, 7])
    return [
        TrialSpec(
            "without", i, False, goals[int(rng.integers(len(goals)))], int(rng.integers(2**31))
        )
        for i in range(targets.scenes)
    ]


RunFn = Callable[[HumanModelConfig, TrialSpec, str], TrialRecord]


def _with(cfg: HumanModelConfig, **update) -> HumanModelConfig:
    return HumanModelConfig.model_validate({**cfg.model_dump(), **update})


def _crossing(grid: Sequence[float], rate: Sequence[float], target: float) -> float:
    """The σ where the piecewise-linear curve first reaches ``target`` (the grid's end
    where it never does)."""
    for k in range(1, len(grid)):
        if rate[k] >= target:
            lo, hi = rate[k - 1], rate[k]
            f = 0.0 if hi == lo else (target - lo) / (hi - lo)
            return float(grid[k - 1] + f * (grid[k] - grid[k - 1]))
    return float(grid[-1])


def calibrate(
    base: HumanModelConfig,
    targets: CalibrationTargets,
    goals: Sequence[str],
    run: RunFn,
    log: Callable[[str], None] = lambda s: None,
) -> dict:
    """Fit σ_depth per group and ``time_scale`` (module docstring); returns the fitted
    config's values, the collision curve, the iterations and the fitted model's figures
    on the calibration scenes. ``run(cfg, spec, skill)`` runs one without-trial."""
    specs = calibration_specs(targets, goals)
    fast = _with(base, time_scale=0.3)
    curve = []
    for sd in targets.sigma_grid_m:
        cfg = _with(fast, depth_sigma_m={"skilled": sd, "non-skilled": sd})
        recs = [run(cfg, s, "skilled") for s in specs]
        rate = sum(r.collisions > 0 for r in recs) / len(recs)
        curve.append(rate)
        log(f"sigma {sd:.3f} m: collision rate {rate:.3f}")
    sig = {
        g: _crossing(targets.sigma_grid_m, curve, targets.collision_rate[g])
        for g in ("skilled", "non-skilled")
    }
    cfg = _with(base, depth_sigma_m=sig)
    steps = []
    scale = cfg.time_scale
    for _ in range(targets.iterations):
        cfg = _with(cfg, time_scale=scale)
        recs = {g: [run(cfg, s, g) for s in specs] for g in ("skilled", "non-skilled")}
        t = [r.completion_time_s for g in recs for r in recs[g] if r.success]
        mean_t = float(np.mean(t))
        steps.append(
            {
                "time_scale": scale,
                "mean_time_s": mean_t,
                "collision_rate": {
                    g: sum(r.collisions > 0 for r in recs[g]) / len(specs) for g in recs
                },
            }
        )
        log(f"time_scale {scale:.3f}: mean time {mean_t:.2f} s")
        scale = scale * targets.time_without_s / mean_t
    cfg = _with(cfg, time_scale=scale)
    recs = {g: [run(cfg, s, g) for s in specs] for g in ("skilled", "non-skilled")}
    t = [r.completion_time_s for g in recs for r in recs[g] if r.success]
    fitted = {
        "mean_time_s": float(np.mean(t)),
        "success_rate": sum(r.success for g in recs for r in recs[g]) / (2 * len(specs)),
        "collision_rate": {g: sum(r.collisions > 0 for r in recs[g]) / len(specs) for g in recs},
        "time_by_group_s": {
            g: float(np.mean([r.completion_time_s for r in recs[g] if r.success])) for g in recs
        },
    }
    log(f"fitted: {fitted}")
    return {
        "targets": targets.model_dump(mode="json"),
        "sigma_curve": {"sigma_m": list(targets.sigma_grid_m), "collision_rate": curve},
        "depth_sigma_m": sig,
        "time_scale": scale,
        "time_steps": steps,
        "fitted": fitted,
        "human": cfg.model_dump(mode="json"),
    }
