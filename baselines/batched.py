"""The baselines of Section 3 evaluated on N environments at once (numba kernels over arrays).

This module is the one implementation of the control law and of the observer. `control_law_batch`
is the law of Eqs. 22-30 (described in `baselines.controllers`) applied to each row of (N, 16)
states, `BatchedObserver` is N observers of Eqs. 17-18 (described in `baselines.observer`), and
`BatchedReferenceController` / `BatchedDOBCController` are N controllers with per-environment
reset, so an autoresetting vector environment can reset some environments while the others keep
their observer state. The one-environment `ReferenceController`, `DOBCController` and
`DisturbanceObserver` are these with N = 1. tests/test_batched.py checks them against the readable
NumPy version of the equations in tests/reference_controllers.py.

Two implementation notes. The 5 x 5 solve of the thrust channel is Gaussian elimination with
partial pivoting, as LAPACK's dgesv that numpy calls, with an exactly zero pivot treated as
numpy's LinAlgError. The parallel loops run over one chunk of rows per thread, so each thread
allocates its scratch arrays (M, h, the 5 x 5 system, the observer forcing) once per call and not once
per row; a call that one block would do runs in the calling thread.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import prange

from uav_payload_env.actuators import LIMIT_THRUST_MAX, LIMIT_THRUST_MIN, LIMIT_TORQUE_MAX, N_LIMITS, ActuatorLimits
from uav_payload_env.integrators import DP5_A, DP5_B, DP5_C
from uav_payload_env.kernels import generated_model
from uav_payload_env.linearize import linearize
from uav_payload_env.params import N_PARAMS, PARAM_G, PARAM_M, PARAM_M_P, UAVParams
from uav_payload_env.state import N_DIST, N_INPUT, N_Q, N_STATE
from uav_payload_env.vector_env import AUTO_THREADS_MIN_ENVS

from .gains import PAPER_L, ControllerGains

__all__ = [
    "MODE_DOBC",
    "MODE_ORACLE",
    "MODE_REFERENCE",
    "N_GAIN_ENTRIES",
    "BatchedDOBCController",
    "BatchedObserver",
    "BatchedOracleController",
    "BatchedReferenceController",
    "control_law_batch",
    "gains_as_array",
    "control_law_scratch",
    "input_to_action_row",
    "observer_scratch",
    "policy_command_row",
    "policy_act_rows",
    "policy_observe_row",
    "policy_observe_rows",
    "policy_observe_selected",
]

# Layout of gains_as_array: K1..K4 of the active channels (z, phi, theta, psi), K1..K4 of the
# passive channels (x, y), then max_tilt.
_KP1, _KP2, _KD1, _KD2 = 0, 4, 8, 12
_KP3, _KP4, _KD3, _KD4 = 16, 18, 20, 22
_MAX_TILT = 24
N_GAIN_ENTRIES = 25

_TWO_PI = 2.0 * math.pi


def gains_as_array(gains: ControllerGains) -> np.ndarray:
    """ControllerGains packed for `control_law_batch`, shape (25,).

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


# ---------------------------------------------------------------------------------------------
# Compiled kernels.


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
def _clip(v, lo, hi):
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
def _control_law_row(x, ref, d_hat, p, k, lim, yaw_reference, M, h, Q_d, A, rhs, zeros_u, u, att):
    """The control law (Eqs. 22-30) for one state; writes u (4,) and att (3,).

    p is `UAVParams.as_array()`, k `gains_as_array`, lim `ActuatorLimits.as_array()`.

    M (64,), h (8,), Q_d (8,), A (5, 5), rhs (5,) are scratch; zeros_u is (4,) zeros.
    """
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
    phi_d = math.asin(_clip(u_x * sp - u_y * cp, -s_max, s_max))
    theta_d = math.asin(_clip((u_x * cp + u_y * sp) / math.cos(phi_d), -s_max, s_max))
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
        u[1 + j] = _clip(torque, -lim[LIMIT_TORQUE_MAX + j], lim[LIMIT_TORQUE_MAX + j])


@numba.njit(cache=True, nogil=True)
def control_law_scratch():
    """The scratch arrays of `_control_law_row`: (M (64,), h (8,), Q_d (8,), A (5, 5), rhs (5,),
    zeros_u (4,) zeros), allocated once per block of rows."""
    return np.empty(N_Q * N_Q), np.empty(N_Q), np.empty(N_Q), np.empty((5, 5)), np.empty(5), np.zeros(N_INPUT)


@numba.njit(cache=True, nogil=True)
def observer_scratch():
    """The scratch arrays of `policy_observe_row`: (raw (36,), forcing, forcing_rate (6,), slope (16,))."""
    return np.empty(36), np.empty(N_DIST), np.empty(N_DIST), np.empty(N_STATE)


@numba.njit(cache=True, nogil=True)
def _control_law_rows(X, R, D_hat, P, k, lim, yaw, U, att, first, stop):
    """Rows first..stop-1 of U (N, 4) and att (N, 3); P is (1, 9) or (N, 9), yaw is (1,) or (N,).

    The scratch arrays are allocated once for the block of rows.
    """
    M, h, Q_d, A, rhs, zeros_u = control_law_scratch()
    for i in range(first, stop):
        p = P[i if P.shape[0] > 1 else 0]
        psi_d = yaw[i if yaw.shape[0] > 1 else 0]
        _control_law_row(X[i], R[i], D_hat[i], p, k, lim, psi_d, M, h, Q_d, A, rhs, zeros_u, U[i], att[i])


@numba.njit(parallel=True, cache=True)
def _control_law_kernel(X, R, D_hat, P, k, lim, yaw, U, att, n_chunks):
    """`_control_law_rows` over n_chunks blocks of rows, one per thread.

    n_chunks: numba.get_num_threads() inside a kernel would keep it from being cached.
    """
    n = X.shape[0]
    for c in prange(n_chunks):
        _control_law_rows(X, R, D_hat, P, k, lim, yaw, U, att, c * n // n_chunks, (c + 1) * n // n_chunks)


_ZERO6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@numba.njit(cache=True, nogil=True, inline="always")
def _axpy6(y, a, x):
    """y + a x for 6-tuples y and x and a scalar a, entry by entry: one product and one sum per
    entry, as a loop's `acc += a * x[r]`."""
    return (y[0] + a * x[0], y[1] + a * x[1], y[2] + a * x[2], y[3] + a * x[3], y[4] + a * x[4], y[5] + a * x[5])


@numba.njit(cache=True, nogil=True, inline="always")
def _column6(y, F, j, x):
    """y + F[:, j] x for a 6-tuple y, column j of the 6 x 6 array F and a scalar x."""
    return (
        y[0] + F[0, j] * x, y[1] + F[1, j] * x, y[2] + F[2, j] * x,
        y[3] + F[3, j] * x, y[4] + F[4, j] * x, y[5] + F[5, j] * x,
    )  # fmt: skip


@numba.njit(cache=True, nogil=True, inline="always")
def _observer_rate(zs, F, forcing, forcing_rate, t):
    """dz/dt = F zs + forcing + forcing_rate t (6-tuples), each entry summed as
    `acc = forcing[r] + forcing_rate[r] t; acc += F[r, j] zs[j]` for j = 0..5."""
    acc = (
        forcing[0] + forcing_rate[0] * t, forcing[1] + forcing_rate[1] * t, forcing[2] + forcing_rate[2] * t,
        forcing[3] + forcing_rate[3] * t, forcing[4] + forcing_rate[4] * t, forcing[5] + forcing_rate[5] * t,
    )  # fmt: skip
    acc = _column6(acc, F, 0, zs[0])
    acc = _column6(acc, F, 1, zs[1])
    acc = _column6(acc, F, 2, zs[2])
    acc = _column6(acc, F, 3, zs[3])
    acc = _column6(acc, F, 4, zs[4])
    return _column6(acc, F, 5, zs[5])


@numba.njit(cache=True, nogil=True, inline="always")
def _observer_rk5(z, F, forcing, forcing_rate, a, b, c, t0, h):
    """One Dormand-Prince RK5 step of h [s] from z at t0 (`integrators.rk5_step`'s sums in its
    order, every sum started from 0.0), on 6-tuples: the stages stay in registers (the loops over
    (6, 6) scratch arrays they replace were slower, for loads and stores LLVM could not prove
    independent), with the same bits (tests/test_observer_bits.py)."""
    k0 = _observer_rate(_axpy6(z, h, _ZERO6), F, forcing, forcing_rate, t0 + c[0] * h)
    s1 = _axpy6(_ZERO6, a[1, 0], k0)
    k1 = _observer_rate(_axpy6(z, h, s1), F, forcing, forcing_rate, t0 + c[1] * h)
    s2 = _axpy6(_axpy6(_ZERO6, a[2, 0], k0), a[2, 1], k1)
    k2 = _observer_rate(_axpy6(z, h, s2), F, forcing, forcing_rate, t0 + c[2] * h)
    s3 = _axpy6(_ZERO6, a[3, 0], k0)
    s3 = _axpy6(_axpy6(s3, a[3, 1], k1), a[3, 2], k2)
    k3 = _observer_rate(_axpy6(z, h, s3), F, forcing, forcing_rate, t0 + c[3] * h)
    s4 = _axpy6(_axpy6(_ZERO6, a[4, 0], k0), a[4, 1], k1)
    s4 = _axpy6(_axpy6(s4, a[4, 2], k2), a[4, 3], k3)
    k4 = _observer_rate(_axpy6(z, h, s4), F, forcing, forcing_rate, t0 + c[4] * h)
    s5 = _axpy6(_axpy6(_ZERO6, a[5, 0], k0), a[5, 1], k1)
    s5 = _axpy6(_axpy6(_axpy6(s5, a[5, 2], k2), a[5, 3], k3), a[5, 4], k4)
    k5 = _observer_rate(_axpy6(z, h, s5), F, forcing, forcing_rate, t0 + c[5] * h)
    acc = _axpy6(_axpy6(_axpy6(_ZERO6, b[0], k0), b[1], k1), b[2], k2)
    acc = _axpy6(_axpy6(_axpy6(acc, b[3], k3), b[4], k4), b[5], k5)
    return _axpy6(z, h, acc)


@numba.njit(cache=True, nogil=True)
def _observer_update_row(
    i, dt_i, active_i, z, x_last, X_new, U, F, G_x, G_u, L, u_hover, sim_dt, max_estimate, a, b, c, D, forcing,
    forcing_rate, slope,
):  # fmt: skip
    """The observer update of row i (Eqs. 17-18 over one sample period dt_i [s]) if active_i; D[i]
    gets the row's estimate either way.

    z (N, 6) and x_last (N, 16) are updated in place when active_i. Between the samples the
    state is x_old + slope t (first-order hold), so G_x x(t) = G_x x_old + (G_x slope) t.
    (a, b, c) is the DP5 tableau; forcing (G_x x_old + G_u (u - u*)) and forcing_rate (G_x slope),
    each (6,), and slope (16,) are scratch.
    """
    if active_i:
        n_sub = max(1, round(dt_i / sim_dt))
        step = dt_i / n_sub
        for j in range(N_STATE):  # the slope, once per entry (the same quotient for every r)
            slope[j] = (X_new[i, j] - x_last[i, j]) / dt_i
        for r in range(N_DIST):
            acc = 0.0
            rate = 0.0
            for j in range(N_STATE):
                acc += G_x[r, j] * x_last[i, j]
                rate += G_x[r, j] * slope[j]
            for j in range(N_INPUT):
                acc += G_u[r, j] * (U[i, j] - u_hover[j])
            forcing[r] = acc
            forcing_rate[r] = rate
        f = (forcing[0], forcing[1], forcing[2], forcing[3], forcing[4], forcing[5])
        f_rate = (forcing_rate[0], forcing_rate[1], forcing_rate[2], forcing_rate[3], forcing_rate[4], forcing_rate[5])
        zt = (z[i, 0], z[i, 1], z[i, 2], z[i, 3], z[i, 4], z[i, 5])
        for s in range(n_sub):
            zt = _observer_rk5(zt, F, f, f_rate, a, b, c, s * step, step)
        z[i, 0], z[i, 1], z[i, 2], z[i, 3], z[i, 4], z[i, 5] = zt
        for j in range(N_STATE):
            x_last[i, j] = X_new[i, j]
    finite = True
    for r in range(N_DIST):
        acc = z[i, r]
        for j in range(N_STATE):
            acc += L[r, j] * x_last[i, j]
        D[i, r] = acc
        finite = finite and math.isfinite(acc)
    if active_i:
        for r in range(N_DIST):
            # Non-finite estimates restart from 0; the clip keeps z consistent (Eq. 18).
            d = _clip(D[i, r] if finite else 0.0, -max_estimate, max_estimate)
            D[i, r] = d
            acc = d
            for j in range(N_STATE):
                acc -= L[r, j] * x_last[i, j]
            z[i, r] = acc


@numba.njit(cache=True, nogil=True)
def _observer_update_rows(
    z, x_last, X_new, U, dt, active, F, G_x, G_u, L, u_hover, sim_dt, max_estimate, a, b, c, D, first, stop
):
    """`_observer_update_row` for rows first..stop-1 (dt (N,) [s], active (N,) bool), with the
    scratch arrays allocated once for the block."""
    forcing = np.empty(N_DIST)
    forcing_rate = np.empty(N_DIST)
    slope = np.empty(N_STATE)
    for i in range(first, stop):
        _observer_update_row(
            i, dt[i], active[i], z, x_last, X_new, U, F, G_x, G_u, L, u_hover, sim_dt, max_estimate, a, b, c, D,
            forcing, forcing_rate, slope,
        )  # fmt: skip


@numba.njit(parallel=True, cache=True)
def _observer_update_kernel(
    z, x_last, X_new, U, dt, active, F, G_x, G_u, L, u_hover, sim_dt, max_estimate, a, b, c, D, n_chunks
):
    """`_observer_update_rows` over n_chunks blocks of rows, one per thread (as `_control_law_kernel`)."""
    n = z.shape[0]
    for chunk in prange(n_chunks):
        _observer_update_rows(
            z,
            x_last,
            X_new,
            U,
            dt,
            active,
            F,
            G_x,
            G_u,
            L,
            u_hover,
            sim_dt,
            max_estimate,
            a,
            b,
            c,
            D,
            chunk * n // n_chunks,
            (chunk + 1) * n // n_chunks,
        )


# ---------------------------------------------------------------------------------------------
# The policy step: observation -> observer -> control law -> action, in one compiled pass.

MODE_REFERENCE, MODE_DOBC, MODE_ORACLE = 0, 1, 2


@numba.njit(cache=True, nogil=True)
def _observer_reset_row(i, X, d0, z, x_last, L):
    """Restart observer row i from the sample X (16,) with the estimate d0 (6,): z = d0 - L x."""
    for j in range(N_STATE):
        x_last[i, j] = X[j]
    for r in range(N_DIST):
        acc = 0.0
        for j in range(N_STATE):
            acc += L[r, j] * X[j]
        z[i, r] = d0[r] - acc


@numba.njit(cache=True, nogil=True)
def _observer_estimates(z, x_last, L, D):
    """D = z + L x_last row by row (Eq. 18), in the summation order of `_observer_update_rows`."""
    for i in range(z.shape[0]):
        for r in range(N_DIST):
            acc = z[i, r]
            for j in range(N_STATE):
                acc += L[r, j] * x_last[i, j]
            D[i, r] = acc


@numba.njit(cache=True, nogil=True)
def policy_observe_row(
    i, obs, start, mode, ctrl_dt, pol_fresh, times, ctrl_fresh, ctrl_t, ctrl_u, needs_init, hover_thrust,
    z, x_last, F, G_x, G_u, L, u_hover, sim_dt, max_estimate, a, b, c, scale, lim, X, R, D, applied, advance,
    raw, forcing, forcing_rate, slope,
):  # fmt: skip
    """`policy_observe_rows` for row i alone, from its observation obs (>= 36,) and its episode
    start flag; raw (36,), forcing, forcing_rate (6,) and slope (16,) are scratch.

    The rows are independent, so calling this for every row gives the bits of one
    `policy_observe_rows` pass (the fused step of `agents.held_step` calls it row by row).
    """
    if start:
        ctrl_fresh[i] = True
        ctrl_u[i, 0] = hover_thrust
        for j in range(1, N_INPUT):
            ctrl_u[i, j] = 0.0
        if mode == MODE_DOBC:
            for j in range(N_STATE):
                raw[j] = 0.0
            _observer_reset_row(i, raw[:N_STATE], raw[:N_DIST], z, x_last, L)
            needs_init[i] = True
        times[i] = 0.0
        pol_fresh[i] = True
    span = lim[LIMIT_THRUST_MAX] - lim[LIMIT_THRUST_MIN]
    for j in range(36):
        raw[j] = np.float64(obs[j]) * scale[j]
    x = X[i]
    for j in range(3):
        x[j] = raw[19 + j]
        x[3 + j] = raw[6 + j]
        x[8 + j] = raw[22 + j]
        x[11 + j] = raw[9 + j]
        R[i, 0, j] = raw[j] + x[j]
        R[i, 1, j] = raw[3 + j] + raw[22 + j]
        R[i, 2, j] = raw[16 + j]
    x[6], x[7] = raw[12], raw[13]
    x[14], x[15] = raw[14], raw[15]
    a0 = _clip(raw[25], -1.0, 1.0)
    applied[i, 0] = -(lim[LIMIT_THRUST_MIN] + 0.5 * (a0 + 1.0) * span)
    for j in range(3):
        applied[i, 1 + j] = _clip(raw[26 + j], -1.0, 1.0) * lim[LIMIT_TORQUE_MAX + j]
    if not pol_fresh[i]:
        times[i] += ctrl_dt
    advance[i] = not ctrl_fresh[i]
    if mode == MODE_DOBC:
        if ctrl_fresh[i] and needs_init[i]:
            for j in range(N_DIST):
                raw[j] = 0.0
            _observer_reset_row(i, x, raw[:N_DIST], z, x_last, L)
            needs_init[i] = False
        dt_i = times[i] - ctrl_t[i] if advance[i] else 1.0
        _observer_update_row(
            i, dt_i, advance[i], z, x_last, X, applied, F, G_x, G_u, L, u_hover, sim_dt, max_estimate, a, b, c, D,
            forcing, forcing_rate, slope,
        )  # fmt: skip
    elif mode == MODE_REFERENCE:
        for r in range(N_DIST):
            D[i, r] = 0.0
    ctrl_t[i] = times[i]
    ctrl_fresh[i] = False
    pol_fresh[i] = False


@numba.njit(cache=True, nogil=True)
def policy_observe_rows(
    obs, starts, mode, ctrl_dt, pol_fresh, times, ctrl_fresh, ctrl_t, ctrl_u, needs_init, hover_thrust,
    z, x_last, F, G_x, G_u, L, u_hover, sim_dt, max_estimate, a, b, c, scale, lim, X, R, D, applied, advance,
):  # fmt: skip
    """`baselines.policy.BaselinePolicy.observe` for every row, without the per-call NumPy work:
    restart the rows in `starts`, recover (X, R, last action) from the observations (the inverse
    of `uav_payload_env.observation.build_observation`), advance each observer over ctrl_dt under
    the applied input, and leave the disturbance used by the control law in D.

    mode: MODE_REFERENCE (D = 0), MODE_DOBC (the observer) or MODE_ORACLE (D given by the caller,
    left untouched). The other arrays are the policy's, the controller's and the observer's state
    (their attributes, updated in place), so this and the array path of the classes agree.
    """
    policy_observe_selected(
        np.arange(obs.shape[0]), obs, starts, mode, ctrl_dt, pol_fresh, times, ctrl_fresh, ctrl_t, ctrl_u, needs_init,
        hover_thrust, z, x_last, F, G_x, G_u, L, u_hover, sim_dt, max_estimate, a, b, c, scale, lim, X, R, D, applied,
        advance,
    )  # fmt: skip


@numba.njit(cache=True, nogil=True)
def input_to_action_row(u, lim, out):
    """The normalized action (float32 (4,) into out) of the command u (4,) [N, N m], saturated
    first: `uav_payload_env.actuators.input_to_action` then the cast to float32."""
    span = lim[LIMIT_THRUST_MAX] - lim[LIMIT_THRUST_MIN]
    u0 = _clip(u[0], -lim[LIMIT_THRUST_MAX], -lim[LIMIT_THRUST_MIN])
    out[0] = np.float32(_clip(2.0 * (-u0 - lim[LIMIT_THRUST_MIN]) / span - 1.0, -1.0, 1.0))
    for j in range(3):
        t_max = lim[LIMIT_TORQUE_MAX + j]
        uj = _clip(u[1 + j], -t_max, t_max)
        out[1 + j] = np.float32(_clip(uj / t_max, -1.0, 1.0))


@numba.njit(cache=True, nogil=True)
def policy_observe_selected(
    rows, obs, starts, mode, ctrl_dt, pol_fresh, times, ctrl_fresh, ctrl_t, ctrl_u, needs_init, hover_thrust,
    z, x_last, F, G_x, G_u, L, u_hover, sim_dt, max_estimate, a, b, c, scale, lim, X, R, D, applied, advance,
):  # fmt: skip
    """`policy_observe_rows` for the row indices `rows` only (obs and starts have all N rows);
    the other rows are left as they are."""
    raw, forcing, forcing_rate, slope = observer_scratch()
    for i in rows:
        policy_observe_row(
            i, obs[i], starts[i], mode, ctrl_dt, pol_fresh, times, ctrl_fresh, ctrl_t, ctrl_u, needs_init,
            hover_thrust, z, x_last, F, G_x, G_u, L, u_hover, sim_dt, max_estimate, a, b, c, scale, lim, X, R, D,
            applied, advance, raw, forcing, forcing_rate, slope,
        )  # fmt: skip


@numba.njit(cache=True, nogil=True)
def policy_command_row(i, X, ref, D, P, k, lim, yaw, U, att, ctrl_u, M, h, Q_d, A, rhs, zeros_u):
    """The control law of `policy_act_rows` for row i alone, tracking the references ref (3, 3),
    into U[i], att[i] and ctrl_u[i] (the action: `input_to_action_row(U[i], ...)`); M (64,),
    h, Q_d (8,), A (5, 5), rhs (5,) are scratch and zeros_u (4,) zeros."""
    p = P[i if P.shape[0] > 1 else 0]
    psi_d = yaw[i if yaw.shape[0] > 1 else 0]
    _control_law_row(X[i], ref, D[i], p, k, lim, psi_d, M, h, Q_d, A, rhs, zeros_u, U[i], att[i])
    for j in range(N_INPUT):
        ctrl_u[i, j] = U[i, j]


@numba.njit(cache=True, nogil=True)
def policy_act_rows(X, R, D, P, k, lim, yaw, U, att, ctrl_u, actions):
    """The control law for every row (U, `last_attitude_reference` att, the controller's last
    output ctrl_u) and U as normalized actions (float32, `uav_payload_env.actuators.input_to_action`)."""
    n = X.shape[0]
    _control_law_rows(X, R, D, P, k, lim, yaw, U, att, 0, n)
    for i in range(n):
        for j in range(N_INPUT):
            ctrl_u[i, j] = U[i, j]
        input_to_action_row(U[i], lim, actions[i])


# ---------------------------------------------------------------------------------------------
# Argument checking.


def _float_array(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    return np.ascontiguousarray(a)


def _per_env(name: str, value, n: int, tail: tuple[int, ...] = ()) -> np.ndarray:
    """value of shape tail (shared) or (n, *tail), as a C-contiguous (1 or n, *tail) array."""
    a = np.asarray(value, dtype=np.float64)
    if a.shape == tail:
        return np.ascontiguousarray(a.reshape((1, *tail)))
    if a.shape == (n, *tail):
        return np.ascontiguousarray(a)
    raise ValueError(f"{name} must have shape {tail} or {(n, *tail)}, got {a.shape}")


def _mask(mask, n: int) -> np.ndarray:
    if mask is None:
        return np.ones(n, dtype=bool)
    m = np.asarray(mask)
    if m.shape != (n,) or m.dtype != np.bool_:
        raise ValueError(f"mask must be a boolean array of shape ({n},), got {m.dtype} {m.shape}")
    return m


def _run_rows(rows, kernel, n: int, *args) -> None:
    """rows(*args, 0, n) in this thread when one block would do, so a call pays no thread-pool
    dispatch; else kernel(*args, n_chunks) with one block of rows per numba thread, none empty.
    Both run the same row code, so the results do not depend on the choice.

    One block: N = 1, one numba thread, or fewer rows than the vector env's threshold for threads
    (`uav_payload_env.vector_env.AUTO_THREADS_MIN_ENVS`): on a busy 2-core machine, waking the
    thread pool at every step made a batch of 16 DOBC commands take milliseconds (the residual
    training adapter stepped at 1,052 env steps/s with it, N = 16), as it did for the plant."""
    n_chunks = 1 if n < AUTO_THREADS_MIN_ENVS else min(n, numba.get_num_threads())
    if n_chunks == 1:
        rows(*args, 0, n)
    else:
        kernel(*args, n_chunks)


def _n_envs(n_envs) -> int:
    if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
        raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}")
    return int(n_envs)


def control_law_batch(
    X: np.ndarray,
    R: np.ndarray,
    D_hat: np.ndarray,
    params: np.ndarray,
    gains_array: np.ndarray,
    limits_array: np.ndarray,
    yaw_reference: float | np.ndarray = 0.0,
    attitude_reference_out: np.ndarray | None = None,
) -> np.ndarray:
    """The control law (Eqs. 22-30) for N states at once.

    Args:
        X: states (N, 16) (Eq. 14).
        R: references (N, 3, 3): desired position, velocity, acceleration per row [m, m/s, m/s^2].
        D_hat: disturbance estimates (d_v, d_p) (N, 6) [N]; zeros for the Reference controller.
        params: `UAVParams.as_array()`, shape (N_PARAMS,) shared or (N, N_PARAMS) per environment.
        gains_array: `gains_as_array(gains)`, shape (25,).
        limits_array: `ActuatorLimits.as_array()`, shape (N_LIMITS,).
        yaw_reference: psi_d [rad], scalar or shape (N,).
        attitude_reference_out: optional float64 (N, 3) array that receives
            (phi_d, theta_d, psi_d) of Eqs. 29-30 [rad].

    Returns:
        U (N, 4): (U1, U2, U3, U4) [N, N m], saturated at the limits.
    """
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != N_STATE:
        raise ValueError(f"X must have shape (N, {N_STATE}), got {X.shape}")
    n = X.shape[0]
    X = np.ascontiguousarray(X)
    R = _float_array("R", R, (n, 3, 3))
    D_hat = _float_array("D_hat", D_hat, (n, N_DIST))
    P = _per_env("params", params, n, (N_PARAMS,))
    k = _float_array("gains_array", gains_array, (N_GAIN_ENTRIES,))
    lim = _float_array("limits_array", limits_array, (N_LIMITS,))
    yaw = _per_env("yaw_reference", yaw_reference, n).reshape(-1)
    if attitude_reference_out is None:
        att = np.empty((n, 3))
    else:
        att = attitude_reference_out
        if (
            not isinstance(att, np.ndarray)
            or att.shape != (n, 3)
            or att.dtype != np.float64
            or not att.flags.c_contiguous
            or not att.flags.writeable
        ):
            raise ValueError(
                f"attitude_reference_out must be a writeable C-contiguous float64 array of shape "
                f"({n}, 3), got {getattr(att, 'dtype', type(att))} {np.shape(att)}"
            )
    U = np.empty((n, N_INPUT))
    _run_rows(_control_law_rows, _control_law_kernel, n, X, R, D_hat, P, k, lim, yaw, U, att)
    return U


# ---------------------------------------------------------------------------------------------
# Observer and controllers.


class BatchedObserver:
    """N disturbance observers (Eqs. 17-18, integrated as `baselines.observer` describes).

    Each environment has its own internal state z (N, 6) and last sample x (N, 16); all share
    params, L, sim_dt and max_estimate.

    Args:
        n_envs: N.
        params: physical parameters of the model the observers assume (the nominal one).
        L: observer gain (6, 16); default `PAPER_L` (Eq. 32).
        sim_dt: integration step [s] (the plant's, 2 ms in the paper).
        max_estimate: bound on |d_hat| per component [N]; the estimate is clipped to it and the
            internal state is kept consistent, so a wild transient cannot wind the observer up.
    """

    def __init__(
        self,
        n_envs: int,
        params: UAVParams | None = None,
        L: np.ndarray | None = None,
        sim_dt: float = 0.002,
        max_estimate: float = 100.0,
    ) -> None:
        self.n_envs = _n_envs(n_envs)
        self.params = params or UAVParams()
        self.L = np.array(PAPER_L if L is None else L, dtype=float)
        if self.L.shape != (N_DIST, N_STATE) or not np.all(np.isfinite(self.L)):
            raise ValueError(f"L must be a finite array of shape (6, 16), got shape {self.L.shape}")
        if not (np.isfinite(sim_dt) and sim_dt > 0):
            raise ValueError(f"sim_dt must be positive, got {sim_dt!r}")
        if not (np.isfinite(max_estimate) and max_estimate > 0):
            raise ValueError(f"max_estimate must be positive, got {max_estimate!r}")
        self.sim_dt = float(sim_dt)
        self.max_estimate = float(max_estimate)
        A, B_u, B_d = linearize(self.params)
        self.A, self.B_u, self.B_d = A, B_u, B_d
        self.u_hover = np.array([self.params.hover_thrust, 0.0, 0.0, 0.0])
        # z_dot = F z + G_x x + G_u (u - u*), the terms of Eq. 17 regrouped.
        self.F = -self.L @ B_d
        self.G_x = -self.L @ B_d @ self.L - self.L @ A
        self.G_u = -self.L @ B_u
        self.z = np.zeros((self.n_envs, N_DIST))
        self._x = np.zeros((self.n_envs, N_STATE))

    @property
    def last_state(self) -> np.ndarray:
        """The latest state samples (N, 16) (read-only view)."""
        view = self._x.view()
        view.setflags(write=False)
        return view

    @property
    def d_hat(self) -> np.ndarray:
        """Current estimates (d_v, d_p) [N], shape (N, 6) (Eq. 18)."""
        D = np.empty((self.n_envs, N_DIST))
        _observer_estimates(self.z, self._x, self.L, D)  # the update kernel's summation order
        return D

    def reset(self, X0: np.ndarray, mask: np.ndarray | None = None, d_hat0: np.ndarray | None = None) -> None:
        """Restart the environments in mask from the samples X0 with the estimates d_hat0.

        Args:
            X0: states (N, 16); rows outside mask are ignored.
            mask: boolean (N,), default all.
            d_hat0: (6,) shared or (N, 6); default 0.
        """
        n = self.n_envs
        X0 = _float_array("X0", X0, (n, N_STATE))
        m = _mask(mask, n)
        d0 = np.zeros((1, N_DIST)) if d_hat0 is None else _per_env("d_hat0", d_hat0, n, (N_DIST,))
        d0 = np.ascontiguousarray(np.broadcast_to(d0, (n, N_DIST)))
        for i in np.flatnonzero(m):  # z = d_hat0 - L x, so that d_hat(0) = d_hat0 (Eq. 18)
            _observer_reset_row(i, np.ascontiguousarray(X0[i]), d0[i], self.z, self._x, self.L)

    def update(
        self,
        X_new: np.ndarray,
        U_applied: np.ndarray,
        dt: float | np.ndarray,
        mask: np.ndarray | None = None,
    ) -> np.ndarray:
        """Advance the environments in mask from their last samples to X_new, dt later.

        Args:
            X_new: states (N, 16) sampled dt after the previous ones.
            U_applied: inputs (N, 4) held since the previous samples (absolute, not deviations).
            dt: time since the previous samples [s], scalar or (N,); > 0 in the masked rows.
            mask: boolean (N,), default all; the other rows keep their state.

        Returns:
            d_hat (N, 6) at the new samples (the current estimate in rows outside mask).
        """
        n = self.n_envs
        X_new = _float_array("X_new", X_new, (n, N_STATE))
        U_applied = _float_array("U_applied", U_applied, (n, N_INPUT))
        dt = np.ascontiguousarray(np.broadcast_to(_per_env("dt", dt, n).reshape(-1), (n,)))
        m = np.ascontiguousarray(_mask(mask, n))
        if not np.all(np.isfinite(dt[m]) & (dt[m] > 0)):
            raise ValueError(f"dt must be positive and finite in the updated rows, got {dt[m]}")
        D = np.empty((n, N_DIST))
        _run_rows(
            _observer_update_rows,
            _observer_update_kernel,
            n,
            self.z,
            self._x,
            X_new,
            U_applied,
            dt,
            m,
            self.F,
            self.G_x,
            self.G_u,
            self.L,
            self.u_hover,
            self.sim_dt,
            self.max_estimate,
            DP5_A,
            DP5_B,
            DP5_C,
            D,
        )
        return D


class BatchedReferenceController:
    """The paper's "Reference" controller (Section 3 without disturbance compensation) for N
    environments, evaluated in one call.

    Call it as ``U = controller(t, X, R)`` with X (N, 16), R (N, 3, 3) and t a scalar or (N,)
    per-environment times [s]; U (N, 4) in N and N m. Construction resets every environment.

    Args:
        n_envs: N.
        params: the nominal model the controller assumes (shared).
        gains: Eqs. 25 and 28.
        limits: actuator limits; the output is saturated at them.
        yaw_reference: psi_d [rad], scalar or (N,).
    """

    needs_disturbance = False

    def __init__(
        self,
        n_envs: int,
        params: UAVParams | None = None,
        gains: ControllerGains | None = None,
        limits: ActuatorLimits | None = None,
        yaw_reference: float | np.ndarray = 0.0,
    ) -> None:
        self.n_envs = _n_envs(n_envs)
        self.params = params or UAVParams()
        self.gains = gains or ControllerGains()
        self.limits = limits or ActuatorLimits()
        yaw = _per_env("yaw_reference", yaw_reference, self.n_envs).reshape(-1)
        self.yaw_reference = np.broadcast_to(yaw, (self.n_envs,)).copy()
        self._params_array = self.params.as_array()
        self._gains_array = gains_as_array(self.gains)
        self._limits_array = self.limits.as_array()
        n = self.n_envs
        self.last_attitude_reference = np.zeros((n, 3))
        self._t = np.zeros(n)
        self._u = np.zeros((n, N_INPUT))
        self._fresh = np.ones(n, dtype=bool)  # no call since the last reset
        self.reset()

    def reset(self, X0: np.ndarray | None = None, mask: np.ndarray | None = None) -> None:
        """Forget the previous episode of the environments in mask (default all).

        Args:
            X0: initial states (N, 16) (rows outside mask ignored), or None.
            mask: boolean (N,).
        """
        m = _mask(mask, self.n_envs)
        if X0 is not None:
            X0 = _float_array("X0", X0, (self.n_envs, N_STATE))
        self._fresh[m] = True
        self._u[m] = (self.params.hover_thrust, 0.0, 0.0, 0.0)
        self._reset_estimator(X0, m)

    def _reset_estimator(self, X0: np.ndarray | None, mask: np.ndarray) -> None:
        return None

    def __call__(
        self,
        t: float | np.ndarray,
        X: np.ndarray,
        R: np.ndarray,
        applied_input: np.ndarray | None = None,
    ) -> np.ndarray:
        """Compute U at the times t.

        Args:
            t: time [s], scalar or (N,).
            X: states (N, 16).
            R: references (N, 3, 3): desired position, velocity, acceleration.
            applied_input: the inputs (N, 4) actually applied since the previous call, if they
                differ from this controller's last output; only the observer-based controller
                uses them.
        """
        R = _float_array("R", R, (self.n_envs, 3, 3))
        self.observe(t, X, applied_input)
        return self.act(R)

    def observe(self, t: float | np.ndarray, X: np.ndarray, applied_input: np.ndarray | None = None) -> np.ndarray:
        """The first half of a call: advance the estimator to the samples X at the times t.

        Returns the disturbance estimates (N, 6) [N] that `act` will use. ``controller(t, X, R)``
        is ``observe(t, X)`` followed by ``act(R)``; splitting them lets a caller choose the
        reference after the estimate is known (the setpoint residual of `agents.residual`).
        """
        n = self.n_envs
        X = _float_array("X", X, (n, N_STATE))
        t = np.broadcast_to(_per_env("t", t, n).reshape(-1), (n,))
        if applied_input is not None:
            applied_input = _float_array("applied_input", applied_input, (n, N_INPUT))
        self._D_used = self._estimate(t, X, applied_input)
        self._X_observed = X
        self._t[:] = t
        self._fresh[:] = False
        return self._D_used

    def act(self, R: np.ndarray) -> np.ndarray:
        """The second half of a call: the command U (N, 4) for references R (N, 3, 3) at the
        samples and estimates of the last `observe`."""
        if getattr(self, "_X_observed", None) is None:
            raise RuntimeError("act() before observe()")
        R = _float_array("R", R, (self.n_envs, 3, 3))
        U = self.control_law(self._X_observed, R, self._D_used)
        self._u[:] = U
        return U

    def control_law(self, X: np.ndarray, R: np.ndarray, D_hat: np.ndarray) -> np.ndarray:
        """Eqs. 22-30 with this controller's model, gains, limits and yaw reference, no memory.

        Args:
            X: states (N, 16).
            R: references (N, 3, 3): desired position, velocity, acceleration.
            D_hat: disturbance estimates (d_v, d_p) (N, 6) [N].

        Returns:
            U (N, 4) [N, N m]; `last_attitude_reference` (N, 3) receives (phi_d, theta_d, psi_d).
        """
        return control_law_batch(
            X,
            R,
            D_hat,
            self._params_array,
            self._gains_array,
            self._limits_array,
            self.yaw_reference,
            self.last_attitude_reference,
        )

    def _estimate(self, t, X, applied_input) -> np.ndarray:
        return np.zeros((self.n_envs, N_DIST))


class BatchedDOBCController(BatchedReferenceController):
    """The paper's "Observed" controller (Section 3 with the observer of Section 2.4) for N
    environments, evaluated in one call.

    At each call the observer of every environment that was called before since its reset is
    advanced over dt = t - t_previous under the input applied in between (this controller's own
    last output unless `applied_input` is given); environments called for the first time since
    their reset use the initial estimate, so environments may be reset at different times.

    Args:
        observer: a `BatchedObserver` with n_envs environments; default: the paper's gain
            (Eq. 32) on the nominal model.
        Other arguments as `BatchedReferenceController`.
    """

    def __init__(
        self,
        n_envs: int,
        params: UAVParams | None = None,
        gains: ControllerGains | None = None,
        limits: ActuatorLimits | None = None,
        yaw_reference: float | np.ndarray = 0.0,
        observer: BatchedObserver | None = None,
        sim_dt: float = 0.002,
    ) -> None:
        n_envs = _n_envs(n_envs)
        params = params or UAVParams()
        if observer is None:
            observer = BatchedObserver(n_envs, params, sim_dt=sim_dt)
        if observer.n_envs != n_envs:
            raise ValueError(f"observer.n_envs = {observer.n_envs}, need n_envs = {n_envs}")
        self.observer = observer
        self._needs_init = np.zeros(n_envs, dtype=bool)
        super().__init__(n_envs, params, gains, limits, yaw_reference)

    def _reset_estimator(self, X0: np.ndarray | None, mask: np.ndarray) -> None:
        # Without X0 the observer starts from the first sample instead.
        self.observer.reset(np.zeros((self.n_envs, N_STATE)) if X0 is None else X0, mask)
        self._needs_init[mask] = X0 is None

    def _estimate(self, t, X, applied_input) -> np.ndarray:
        initialise = self._fresh & self._needs_init
        if initialise.any():
            self.observer.reset(X, initialise)
            self._needs_init[initialise] = False
        advance = ~self._fresh
        if not advance.any():
            return self.observer.d_hat
        U_applied = self._u if applied_input is None else applied_input
        dt = np.where(advance, t - self._t, 1.0)
        if not np.all(dt > 0):
            raise ValueError(f"t must increase between calls, got dt = {dt[advance]}")
        return self.observer.update(X, U_applied, dt, advance)

    @property
    def d_hat(self) -> np.ndarray:
        """The observers' current estimates (d_v, d_p) [N], shape (N, 6)."""
        return self.observer.d_hat


class BatchedOracleController(BatchedReferenceController):
    """The DOBC control law fed the true disturbance instead of an estimate: a bound, not realizable.

    Call it as ``U = controller(t, X, R, disturbance=D)`` with D (N, 6) the disturbance
    (d_v, d_p) [N] of Eq. 13 that acts on the plant at the sampled states X, in the
    generalized-force sense of Eqs. 12-13 (it enters as E(q) d, the quantity the observer of
    Eqs. 17-18 estimates). In this environment that is the wind drag of Eq. 31 at the sample
    (`uav_payload_env.wind.drag.disturbance_forces` of the sampled state and the wind at the
    sample time), held over the control period while the plant recomputes it at every RK5 stage.
    The controller knows the disturbance, not the randomized parameters: its model is still the
    nominal one. With D = 0 it is the Reference control law with the same gains.

    Args: as `BatchedReferenceController`.
    """

    needs_disturbance = True

    def __call__(self, t, X, R, applied_input=None, disturbance=None) -> np.ndarray:
        """Compute U at the times t for the true disturbances `disturbance` (N, 6) [N]."""
        R = _float_array("R", R, (self.n_envs, 3, 3))
        self.observe(t, X, applied_input, disturbance=disturbance)
        return self.act(R)

    def observe(self, t, X, applied_input=None, disturbance=None) -> np.ndarray:
        """As the base class's, with the true disturbances (N, 6) [N] at the samples X."""
        if disturbance is None:
            raise ValueError("the oracle controller needs the true disturbance (N, 6): pass disturbance=")
        self._disturbance = _float_array("disturbance", disturbance, (self.n_envs, N_DIST))
        return super().observe(t, X, applied_input)

    def _estimate(self, t, X, applied_input) -> np.ndarray:
        return self._disturbance
