"""Fixed-step fifth-order Runge-Kutta integration (Section 4: RK5 with a 2 ms step).

The paper does not say which fifth-order method it uses. We take the fifth-order solution of the
Dormand-Prince 5(4) pair: it is the usual meaning of a fixed-step "RK5", it is the tableau of
``scipy.integrate.RK45`` (so its coefficients can be checked against scipy), its six stages are the
minimum for order five, and its error constants are among the smallest of the classical
fifth-order methods. The seventh (FSAL) stage of the pair only serves the embedded error estimate
and is not needed at a fixed step.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["DP5_A", "DP5_B", "DP5_C", "rk5_step", "integrate_fixed"]

# Dormand & Prince (1980), "A family of embedded Runge-Kutta formulae", J. Comp. Appl. Math. 6(1).
DP5_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0])
DP5_A = np.array(
    [
        [0.0, 0.0, 0.0, 0.0, 0.0],
        [1 / 5, 0.0, 0.0, 0.0, 0.0],
        [3 / 40, 9 / 40, 0.0, 0.0, 0.0],
        [44 / 45, -56 / 15, 32 / 9, 0.0, 0.0],
        [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0.0],
        [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
    ]
)
DP5_B = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])


def rk5_step(f: Callable[[float, np.ndarray], np.ndarray], t: float, x: np.ndarray, h: float) -> np.ndarray:
    """Advance x' = f(t, x) by one step h with the fifth-order Dormand-Prince formula.

    Args:
        f: right-hand side, f(t, x) -> dx/dt with the shape of x.
        t: time at the start of the step [s].
        x: state at t.
        h: step size [s].

    Returns:
        The state at t + h (global error O(h^5)).
    """
    x = np.asarray(x, dtype=float)
    k = np.empty((6,) + x.shape)
    for i in range(6):
        xi = x + h * np.tensordot(DP5_A[i, :i], k[:i], axes=1) if i else x
        k[i] = f(t + DP5_C[i] * h, xi)
    return x + h * np.tensordot(DP5_B, k, axes=1)


def integrate_fixed(
    f: Callable[[float, np.ndarray], np.ndarray], x0: np.ndarray, t_final: float, h: float
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate from t = 0 to t_final with n = round(t_final / h) RK5 steps.

    Returns:
        (t, x): times shape (n + 1,) and states shape (n + 1, *x0.shape).
    """
    n = round(t_final / h)
    if n < 1 or not np.isclose(n * h, t_final, rtol=1e-9, atol=0.0):
        raise ValueError(f"t_final={t_final} must be a positive multiple of h={h}")
    xs = np.empty((n + 1,) + np.shape(x0))
    xs[0] = x0
    for i in range(n):
        xs[i + 1] = rk5_step(f, i * h, xs[i], h)
    return np.arange(n + 1) * h, xs
