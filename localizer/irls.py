"""Robust least squares by iteratively reweighted Gauss-Newton (IRLS).

Minimises ``Σ ρ((f_i(x)/f_scale)²)`` for scipy's robust losses (the same ``ρ`` as
``scipy.optimize.least_squares(loss=...)``): each step solves
``(Jᵀ W J + μ I) δ = -Jᵀ W f`` with ``W = diag ρ'(s_i)``, ``s_i = (f_i/f_scale)²``,
``μ = 10⁻⁹ tr(Jᵀ W J)``, and halves the step while the cost rises. The model returns the
residuals and the Jacobian together (``fun_jac``), so a step evaluates it once at the trial
point, and the solution comes back with ``f`` and ``J`` there (the covariance needs them).
It minimises the same objective as ``least_squares`` without its trust-region bookkeeping
(docs/decisions.md, "Reweighted Gauss-Newton for the sphere fit").
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def _linear(s: np.ndarray) -> tuple[float, np.ndarray]:
    return float(s.sum()), np.ones_like(s)


def _soft_l1(s: np.ndarray) -> tuple[float, np.ndarray]:
    q = np.sqrt(1.0 + s)
    return 2.0 * float((q - 1.0).sum()), 1.0 / q


def _huber(s: np.ndarray) -> tuple[float, np.ndarray]:
    q = np.sqrt(np.maximum(s, 1e-300))  # only used where s > 1
    inner = s <= 1.0
    return float(np.where(inner, s, 2.0 * q - 1.0).sum()), np.where(inner, 1.0, 1.0 / q)


def _cauchy(s: np.ndarray) -> tuple[float, np.ndarray]:
    return float(np.log1p(s).sum()), 1.0 / (1.0 + s)


#: ``s -> (Σ ρ(s_i), ρ'(s))`` of scipy's robust losses, ``s = (e / f_scale)²``: the total
#: cost and each residual's IRLS weight. soft_l1: ``ρ = 2(sqrt(1 + s) - 1)``,
#: ``ρ' = 1/sqrt(1 + s)``; huber: ``ρ = s`` for ``s <= 1``, else ``2 sqrt(s) - 1``; cauchy:
#: ``ρ = log(1 + s)``.
LOSSES: dict[str, Callable[[np.ndarray], tuple[float, np.ndarray]]] = {
    "linear": _linear,
    "soft_l1": _soft_l1,
    "huber": _huber,
    "cauchy": _cauchy,
}

#: ``fun_jac(x)``: residuals (n,) and their Jacobian (n, k) at the parameters x (k,).
FunJac = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def robust_gauss_newton(
    fun_jac: FunJac,
    x0: np.ndarray,
    loss: str,
    f_scale: float,
    iters: int = 10,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(x, f, J)``: ``x`` (k,) minimising ``Σ ρ((f(x)/f_scale)²)`` from ``x0``, and the
    residuals ``f`` (n,) and Jacobian ``J`` (n, k) at ``x``.

    Stops after ``iters`` steps, when a step moves no parameter by 1e-6, or when no step
    length down to 1/1000 lowers the cost.
    """
    cost_w = LOSSES[loss]
    x = x0.copy()
    f, J = fun_jac(x)
    c, w = cost_w((f / f_scale) ** 2)  # the cost, and each residual's weight (n,)
    eye = np.eye(len(x))
    for _ in range(iters):
        A = J.T @ (J * w[:, None])  # (k, k)
        g = J.T @ (w * f)  # (k,)
        try:
            step = -np.linalg.solve(A + 1e-9 * A.trace() * eye, g)
        except np.linalg.LinAlgError:
            break
        t = 1.0
        while t > 1e-3:
            xn = x + t * step
            fn, Jn = fun_jac(xn)
            cn, wn = cost_w((fn / f_scale) ** 2)
            if cn <= c:
                break
            t *= 0.5
        else:
            break
        done = float(np.abs(xn - x).max()) < 1e-6
        x, f, J, w, c = xn, fn, Jn, wn, cn
        if done:
            break
    return x, f, J
