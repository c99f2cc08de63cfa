"""The control law of Eqs. 22-30 compiled, row by row (described in `baselines.controllers`).

The 5 x 5 solve of the thrust channel is Gaussian elimination with partial pivoting, as LAPACK's
dgesv that numpy calls, with an exactly zero pivot treated as numpy's LinAlgError.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from uav_payload_env.actuators import LIMIT_THRUST_MAX, LIMIT_THRUST_MIN, LIMIT_TORQUE_MAX
from uav_payload_env.kernels import generated_model
from uav_payload_env.params import PARAM_G, PARAM_M, PARAM_M_P
from uav_payload_env.state import N_INPUT, N_Q

from ..gains import ControllerGains

__all__ = [
    "N_GAIN_ENTRIES",
    "ControlLawArrays",
    "ControlLawScratch",
    "clip",
    "control_law_kernel",
    "control_law_row",
    "control_law_rows",
    "control_law_scratch",
    "gains_as_array",
]

# Layout of gains_as_array: K1..K4 of the active channels (z, phi, theta, psi), K1..K4 of the
# passive channels (x, y), then max_tilt.
_KP1, _KP2, _KD1, _KD2 = 0, 4, 8, 12
_KP3, _KP4, _KD3, _KD4 = 16, 18, 20, 22
_MAX_TILT = 24
N_GAIN_ENTRIES = 25

_TWO_PI = 2.0 * math.pi


def gains_as_array(gains: ControllerGains) -> np.ndarray:
    """ControllerGains packed for the kernels, shape (25,).

    Order: kp1_active (4), kp2_active (4), kd1_active (4), kd2_active (4), kp3_passive (2),
    kp4_passive (2), kd3_passive (2), kd4_passive (2), max_tilt [rad].
    """
    return np.array(
        [
            *gains.kp1_active,
            *gains.kp2_active,
            *gains.kd1_active,
            *gains.kd2_active,
            *gains.kp3_passive,
            *gains.kp4_passive,
            *gains.kd3_passive,
            *gains.kd4_passive,
            gains.max_tilt,
        ],
        dtype=np.float64,
    )


class ControlLawArrays(NamedTuple):
    """N rows of the control law: what `control_law_rows` reads for each row, and what it writes."""

    X: np.ndarray  # (N, 16) states
    D: np.ndarray  # (N, 6) disturbance estimates (d_v, d_p) [N]
    params: np.ndarray  # (1 or N, N_PARAMS) `UAVParams.as_array()`: shared or per row
    gains: np.ndarray  # (25,) `gains_as_array`
    limits: np.ndarray  # `ActuatorLimits.as_array()`
    yaw: np.ndarray  # (1 or N,) psi_d [rad]
    U: np.ndarray  # (N, 4) receives the commands [N, N m]
    attitude: np.ndarray  # (N, 3) receives (phi_d, theta_d, psi_d) [rad]


class ControlLawScratch(NamedTuple):
    """Scratch arrays of `control_law_row`, allocated once per block of rows (`control_law_scratch`)."""

    M: np.ndarray  # (64,) the mass matrix, row-major
    h: np.ndarray  # (8,) the bias vector
    Q_d: np.ndarray  # (8,) E(q) d_hat
    A: np.ndarray  # (5, 5) the thrust channel's system
    rhs: np.ndarray  # (5,) its right-hand side
    zeros_u: np.ndarray  # (4,) zeros (no input in E(q) d_hat)


@numba.njit(cache=True, nogil=True)
def control_law_scratch():
    """A new `ControlLawScratch`."""
    return ControlLawScratch(
        np.empty(N_Q * N_Q), np.empty(N_Q), np.empty(N_Q), np.empty((5, 5)), np.empty(5), np.zeros(N_INPUT)
    )


@numba.njit(cache=True, nogil=True)
def _remainder_two_pi(x):
    """math.remainder(x, 2 pi), exactly (numba has no math.remainder).

    fmod is exact, and each subtraction below has operands within a factor two of each other, so
    it is exact too (Sterbenz); ties go to the even multiple of 2 pi as IEEE 754 requires.
    """
    y = _TWO_PI
    r = np.fmod(x, 2.0 * y)  # x = 2 y k + r, |r| < 2 y
    a = abs(r)
    if a <= 0.5 * y:
        return r
    b = a - y
    if b >= 0.5 * y:
        b -= y
    return b if r > 0 else -b


@numba.njit(cache=True, nogil=True)
def clip(v, lo, hi):
    """min(max(v, lo), hi) with NaN passing through, as the scalar code's min/max and np.clip."""
    if v < lo:
        return lo
    if v > hi:
        return hi
    return v


@numba.njit(cache=True, nogil=True)
def _solve_third_unknown(A, b):
    """Third entry of the solution of A x = b (5 x 5) by Gaussian elimination, partial pivoting.

    A and b are overwritten. Returns (x[2], singular); singular means an exactly zero pivot, where
    LAPACK's dgesv (numpy.linalg.solve) reports a singular matrix.
    """
    n = 5
    for col in range(n):
        pivot_row = col
        pivot_abs = abs(A[col, col])
        for r in range(col + 1, n):
            if abs(A[r, col]) > pivot_abs:
                pivot_abs = abs(A[r, col])
                pivot_row = r
        if pivot_abs == 0.0:
            return 0.0, True
        if pivot_row != col:
            for c in range(col, n):
                A[col, c], A[pivot_row, c] = A[pivot_row, c], A[col, c]
            b[col], b[pivot_row] = b[pivot_row], b[col]
        for r in range(col + 1, n):
            factor = A[r, col] / A[col, col]
            for c in range(col + 1, n):
                A[r, c] -= factor * A[col, c]
            b[r] -= factor * b[col]
    for r in range(n - 1, 1, -1):
        s = b[r]
        for c in range(r + 1, n):
            s -= A[r, c] * b[c]
        b[r] = s / A[r, r]
    return b[2], False


@numba.njit(cache=True, nogil=True)
def control_law_row(x, ref, d_hat, p, k, lim, yaw_reference, scratch, u, att):
    """The control law (Eqs. 22-30) for one state x (16,); writes u (4,) and att (3,).

    ref (3, 3) the references, d_hat (6,) the disturbance [N], p `UAVParams.as_array()`, k
    `gains_as_array`, lim `ActuatorLimits.as_array()`, yaw_reference psi_d [rad], scratch a
    `ControlLawScratch`.
    """
    M, h, Q_d, A, rhs, zeros_u = scratch
    q = x[:N_Q]
    qd = x[N_Q:]
    generated_model.mass_matrix_flat(q, p, M)
    generated_model.bias_vector(q, qd, p, h)
    generated_model.generalized_forces(q, zeros_u, d_hat, p, Q_d)  # E(q) d_hat
    m, g, m_p = p[PARAM_M], p[PARAM_G], p[PARAM_M_P]
    hover_thrust = -(m + m_p) * g

    # z channel (Eq. 25) and its exact linearization: unknowns (x_dd, y_dd, a_dd, b_dd, U1).
    eta_z = ref[2, 2] + (
        k[_KP1] * math.tanh(k[_KP2] * (ref[0, 2] - q[2])) + k[_KD1] * math.tanh(k[_KD2] * (ref[1, 2] - qd[2]))
    )
    sf, cf = math.sin(q[3]), math.cos(q[3])
    st, ct = math.sin(q[4]), math.cos(q[4])
    sp, cp = math.sin(q[5]), math.cos(q[5])
    b0 = cf * st * cp + sf * sp  # body k axis, third row of R (Eq. 2)
    b1 = cf * st * sp - sf * cp
    b2 = cf * ct
    for r in range(5):
        row = r if r < 3 else r + 3  # rows x, y, z, alpha, beta of M
        A[r, 0] = M[row * N_Q + 0]
        A[r, 1] = M[row * N_Q + 1]
        A[r, 3] = M[row * N_Q + 6]
        A[r, 4] = M[row * N_Q + 7]
        A[r, 2] = 0.0
        rhs[r] = Q_d[row] - h[row] - M[row * N_Q + 2] * eta_z
    A[0, 2], A[1, 2], A[2, 2] = -b0, -b1, -b2  # thrust enters the x, y, z rows
    U1, singular = _solve_third_unknown(A, rhs)
    if singular or not math.isfinite(U1):
        U1 = hover_thrust
    U1 = min(max(U1, -lim[LIMIT_THRUST_MAX]), -lim[LIMIT_THRUST_MIN])

    # Passive x, y (Eqs. 26-28), then the attitude references (Eqs. 29-30).
    eta_x = ref[2, 0] + (
        k[_KP3] * math.tanh(k[_KP4] * (ref[0, 0] - q[0])) + k[_KD3] * math.tanh(k[_KD4] * (ref[1, 0] - qd[0]))
    )
    eta_y = ref[2, 1] + (
        k[_KP3 + 1] * math.tanh(k[_KP4 + 1] * (ref[0, 1] - q[1]))
        + k[_KD3 + 1] * math.tanh(k[_KD4 + 1] * (ref[1, 1] - qd[1]))
    )
    u_x = (m * eta_x - (d_hat[0] + d_hat[3])) / U1
    u_y = (m * eta_y - (d_hat[1] + d_hat[4])) / U1
    s_max = math.sin(k[_MAX_TILT])
    phi_d = math.asin(clip(u_x * sp - u_y * cp, -s_max, s_max))
    theta_d = math.asin(clip((u_x * cp + u_y * sp) / math.cos(phi_d), -s_max, s_max))
    att[0], att[1], att[2] = phi_d, theta_d, yaw_reference

    # Attitude channels (Eq. 25, attitude-reference rates taken as zero) and exact linearization.
    e0 = phi_d - q[3]
    e1 = theta_d - q[4]
    e2 = _remainder_two_pi(yaw_reference - q[5])
    eta0 = k[_KP1 + 1] * math.tanh(k[_KP2 + 1] * e0) + k[_KD1 + 1] * math.tanh(k[_KD2 + 1] * -qd[3])
    eta1 = k[_KP1 + 2] * math.tanh(k[_KP2 + 2] * e1) + k[_KD1 + 2] * math.tanh(k[_KD2 + 2] * -qd[4])
    eta2 = k[_KP1 + 3] * math.tanh(k[_KP2 + 3] * e2) + k[_KD1 + 3] * math.tanh(k[_KD2 + 3] * -qd[5])
    u[0] = U1
    for j in range(3):
        row = (3 + j) * N_Q
        torque = M[row + 3] * eta0 + M[row + 4] * eta1 + M[row + 5] * eta2 + h[3 + j] - Q_d[3 + j]
        u[1 + j] = clip(torque, -lim[LIMIT_TORQUE_MAX + j], lim[LIMIT_TORQUE_MAX + j])


@numba.njit(cache=True, nogil=True)
def control_law_rows(law, R, first, stop):
    """Rows first..stop-1 of law (a `ControlLawArrays`, or the plain tuple of its members) tracking
    the references R (N, 3, 3), with the scratch arrays allocated once for the block."""
    X, D, P, k, lim, yaw, U, att = law
    scratch = control_law_scratch()
    for i in range(first, stop):
        p = P[i if P.shape[0] > 1 else 0]
        psi_d = yaw[i if yaw.shape[0] > 1 else 0]
        control_law_row(X[i], R[i], D[i], p, k, lim, psi_d, scratch, U[i], att[i])


@numba.njit(parallel=True, cache=True)
def control_law_kernel(law, R, n_chunks):
    """`control_law_rows` over n_chunks blocks of rows, one per thread (law a `ControlLawArrays`).

    n_chunks: numba.get_num_threads() inside a kernel would keep it from being cached.
    """
    n = R.shape[0]
    for c in numba.prange(n_chunks):
        control_law_rows(law, R, c * n // n_chunks, (c + 1) * n // n_chunks)
