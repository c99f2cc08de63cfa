"""Linearization of Eq. 14 at hover (Section 2.3, Eq. 15): x_dot = A x + B_u u + B_d d.

x and u are deviations from the hover point x* = 0, u* = (-(m + m_p) g, 0, 0, 0), d* = 0. The
columns of A for x, y, z and psi are zero, so the hover point may sit at any position and heading.
"""

from __future__ import annotations

import numpy as np

from .dynamics import state_derivative
from .params import UAVParams
from .state import N_DIST, N_INPUT, N_Q, N_STATE

__all__ = ["hover_point", "linearize", "numerical_jacobians"]


def hover_point(params: UAVParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x*, u*, d*) of Section 2.3."""
    return np.zeros(N_STATE), np.array([params.hover_thrust, 0.0, 0.0, 0.0]), np.zeros(N_DIST)


def linearize(params: UAVParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed-form (A, B_u, B_d) of Section 2.3, shapes (16, 16), (16, 4), (16, 6).

    A = [[0, I], [A_n, 0]]; B_u has B_n in the rows of z, phi, theta, psi accelerations; B_d maps
    (d_v, d_p) to the accelerations of x, y, z, alpha, beta. These are the printed closed forms;
    tests show they equal the Jacobian of the nonlinear model.
    """
    m, mp, g, l = params.m, params.m_p, params.g, params.l
    mt = m + mp
    A_n = np.zeros((N_Q, N_Q))
    A_n[0, 4], A_n[0, 7] = -g * mt / m, g * mp / m  # x_ddot: theta, beta
    A_n[1, 3], A_n[1, 6] = g * mt / m, -g * mp / m  # y_ddot: phi, alpha
    A_n[6, 3], A_n[6, 6] = g * mt / (m * l), -g * mt / (m * l)  # alpha_ddot
    A_n[7, 4], A_n[7, 7] = g * mt / (m * l), -g * mt / (m * l)  # beta_ddot
    A = np.zeros((N_STATE, N_STATE))
    A[:N_Q, N_Q:] = np.eye(N_Q)
    A[N_Q:, :N_Q] = A_n
    B_u = np.zeros((N_STATE, N_INPUT))
    B_u[10:14, :] = np.diag([1 / mt, 1 / params.I_xx, 1 / params.I_yy, 1 / params.I_zz])  # B_n
    B_d = np.zeros((N_STATE, N_DIST))
    B_d[8, 0] = 1 / m
    B_d[9, 1] = 1 / m
    B_d[10, 2] = B_d[10, 5] = 1 / mt
    B_d[14, 1], B_d[14, 4] = 1 / (l * m), -1 / (l * mp)
    B_d[15, 0], B_d[15, 3] = -1 / (l * m), 1 / (l * mp)
    return A, B_u, B_d


def numerical_jacobians(
    params: UAVParams,
    x0: np.ndarray | None = None,
    u0: np.ndarray | None = None,
    step: float = 1e-6,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Central-difference Jacobians of the nonlinear state derivative (Eq. 14) at (x0, u0, d = 0).

    Defaults to the hover point. The truncation error is O(step^2) and the round-off error
    O(eps / step), about 1e-10 for step = 1e-6 and derivatives of order one.
    """
    xs, us, ds = hover_point(params)
    x0 = xs if x0 is None else np.asarray(x0, dtype=float)
    u0 = us if u0 is None else np.asarray(u0, dtype=float)

    def jac(fun, z0):
        cols = []
        for k in range(z0.size):
            dz = np.zeros_like(z0)
            dz[k] = step
            cols.append((fun(z0 + dz) - fun(z0 - dz)) / (2 * step))
        return np.column_stack(cols)

    A = jac(lambda x: state_derivative(0.0, x, u0, ds, params), x0)
    B_u = jac(lambda u: state_derivative(0.0, x0, u, ds, params), u0)
    B_d = jac(lambda d: state_derivative(0.0, x0, u0, d, params), ds)
    return A, B_u, B_d
