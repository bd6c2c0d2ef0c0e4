"""Robust least squares by iteratively reweighted Gauss-Newton (IRLS).

Minimises ``Σ ρ((f_i(x)/f_scale)²)`` for scipy's robust losses (the same ``ρ`` as
``scipy.optimize.least_squares(loss=...)``): each step solves
``(Jᵀ W J + μ I) δ = -Jᵀ W f`` with ``W = diag ρ'(s_i)``, ``s_i = (f_i/f_scale)²``, and halves
the step while the cost rises. For a handful of parameters and a few hundred residuals a step
costs tens of microseconds, about a tenth of the trust-region bookkeeping of
``least_squares``, which keeps a sphere fit near a millisecond.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

#: ρ'(s) of scipy's robust losses, s = (e / f_scale)²: the IRLS weight of a residual.
LOSSES = {
    "linear": lambda s: np.ones_like(s),
    "soft_l1": lambda s: 1.0 / np.sqrt(1.0 + s),
    "huber": lambda s: np.where(s <= 1.0, 1.0, 1.0 / np.sqrt(np.maximum(s, 1e-300))),
    "cauchy": lambda s: 1.0 / (1.0 + s),
}
_LOSS_RHO = {
    "linear": lambda s: s,
    "soft_l1": lambda s: 2.0 * (np.sqrt(1.0 + s) - 1.0),
    "huber": lambda s: np.where(s <= 1.0, s, 2.0 * np.sqrt(np.maximum(s, 0.0)) - 1.0),
    "cauchy": lambda s: np.log1p(s),
}


def robust_gauss_newton(
    fun: Callable[[np.ndarray], np.ndarray],
    jac: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray,
    loss: str,
    f_scale: float,
    iters: int = 10,
) -> np.ndarray:
    """``x`` minimising ``Σ ρ((fun(x)/f_scale)²)`` from ``x0``; ``jac(x)`` is (n, k).

    Stops after ``iters`` steps, when a step moves no parameter by 1e-6, or when no step
    length down to 1/1000 lowers the cost.
    """
    weight, rho = LOSSES[loss], _LOSS_RHO[loss]

    def cost(f: np.ndarray) -> float:
        return float(np.sum(rho((f / f_scale) ** 2)))

    x = x0.copy()
    f = fun(x)
    c = cost(f)
    for _ in range(iters):
        J = jac(x)
        w = weight((f / f_scale) ** 2)
        A = J.T @ (J * w[:, None])
        g = J.T @ (w * f)
        try:
            step = -np.linalg.solve(A + 1e-9 * np.trace(A) * np.eye(len(x)), g)
        except np.linalg.LinAlgError:
            break
        t = 1.0
        while t > 1e-3:
            xn = x + t * step
            fn = fun(xn)
            cn = cost(fn)
            if cn <= c:
                break
            t *= 0.5
        else:
            break
        done = float(np.abs(xn - x).max()) < 1e-6
        x, f, c = xn, fn, cn
        if done:
            break
    return x
