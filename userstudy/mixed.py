"""Linear mixed models condition × skill with a participant random intercept, and their
estimated marginal means (the paper's Figs. 9b, 10b, 11c).

    y_pk = β0 + β1 [cond_k = with] + β2 [skill_p = non-skilled]
           + β3 [cond_k = with][skill_p = non-skilled] + u_p + ε_pk,
    u_p ~ N(0, σ_u²), ε ~ N(0, σ²)

fitted by REML (``statsmodels.regression.mixed_linear_model.MixedLM``). With one level of
each factor per cell the estimated marginal mean of cell (condition, skill) is its fixed
part x·β̂, with standard error sqrt(x Σ̂ xᵀ) (Σ̂ the fixed effects' covariance) and a
normal 95 % interval. Rows are what the caller passes: one per trial (completion time) or
one per participant and condition (collision count, NASA-TLX overall).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np

COLUMNS = ("intercept", "with", "non-skilled", "with:non-skilled")


def design_row(condition: str, skill: str) -> np.ndarray:
    """x (4,) of a cell, in :data:`COLUMNS` order."""
    c, s = float(condition == "with"), float(skill == "non-skilled")
    return np.array([1.0, c, s, c * s])


def fit_emm(rows: Sequence[tuple[str, str, str, float]]) -> dict:
    """Fit the model to ``rows`` (participant, condition, skill, y) and return its fixed
    effects, the participant variance, whether it converged, the warnings it gave, and the
    EMM of each cell present: ``{"emm": [{"condition", "skill", "mean", "se", "ci"}]}``.
    A model that cannot be fitted (too few rows, a singular design) is reported as such
    (``"error"``), not raised: the descriptive figures stand without it."""
    from statsmodels.regression.mixed_linear_model import MixedLM

    rows = [r for r in rows if r[3] is not None and np.isfinite(r[3])]
    cells = sorted({(c, s) for _, c, s, _ in rows}, key=lambda cs: (cs[0] != "without", cs[1]))
    out: dict = {"columns": list(COLUMNS), "n": len(rows), "emm": []}
    if len(rows) < 5 or len({p for p, *_ in rows}) < 2:
        out["error"] = "too few observations for a mixed model"
        return out
    X = np.array([design_row(c, s) for _, c, s, _ in rows])
    keep = [j for j in range(4) if np.any(X[:, j])]  # a factor level no row has is dropped
    X = X[:, keep]
    if np.linalg.matrix_rank(X) < len(keep):
        out["error"] = "the design is singular (a condition or skill group has no rows)"
        return out
    y = np.array([r[3] for r in rows], dtype=np.float64)
    if np.ptp(y) == 0:
        out["error"] = f"every observation is {y[0]:g}: nothing to model"
        return out
    groups = np.array([r[0] for r in rows])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            res = MixedLM(y, X, groups).fit(reml=True)
        except (np.linalg.LinAlgError, ValueError) as e:
            out["error"] = f"the mixed model could not be fitted: {e}"
            return out
    k = len(keep)
    beta = np.asarray(res.fe_params, dtype=np.float64)
    cov = np.asarray(res.cov_params(), dtype=np.float64)[:k, :k]
    out.update(
        fixed={COLUMNS[j]: float(b) for j, b in zip(keep, beta, strict=True)},
        fixed_p={
            COLUMNS[j]: float(p) for j, p in zip(keep, np.asarray(res.pvalues)[:k], strict=True)
        },
        participant_var=float(np.asarray(res.cov_re).ravel()[0]),
        residual_var=float(res.scale),
        converged=bool(res.converged),
        warnings=sorted({str(w.message).splitlines()[0] for w in caught}),
    )
    for c, s in cells:
        x = design_row(c, s)[keep]
        m = float(x @ beta)
        se = float(np.sqrt(max(x @ cov @ x, 0.0)))
        out["emm"].append(
            {
                "condition": c,
                "skill": s,
                "mean": m,
                "se": se,
                "ci": [m - 1.959964 * se, m + 1.959964 * se],
            }
        )
    return out


def study_models(data) -> dict:
    """The three models of the paper's figures from a :class:`~vlink.userstudy.analysis.
    StudyData`: collision count (Fig. 9b), completion time per trial (Fig. 10b), NASA-TLX
    overall (Fig. 11c)."""
    coll = [
        (p, c, data.skill[p], float(n))
        for c in data.conditions
        for p, n in data.participant_collisions(c).items()
    ]
    time = [
        (r.participant, r.condition, data.skill[r.participant], r.completion_time_s)
        for r in data.trials
        if r.success and r.completion_time_s is not None
    ]
    tlx = [(p, c, data.skill[p], a.overall) for (p, c), a in data.tlx.items()]
    return {"collisions": fit_emm(coll), "time": fit_emm(time), "tlx_overall": fit_emm(tlx)}
