"""Compiled plant: accelerations from the structure of M(q), drag, RK5 steps, batched environments.

The compiled counterpart of the readable NumPy modules ``uav_payload_env.dynamics``
(``accelerations``), ``uav_payload_env.wind.drag`` and ``uav_payload_env.simulation``
(``plant_step``): equal to them to round-off, and tested so (tests/test_compiled.py). Every kernel is ``numba.njit(cache=True, nogil=True)`` and writes
into arrays the caller allocates; only ``step_batch`` allocates, one work array per chunk of
environments per call.

Instead of the 8 x 8 solve of Eq. 13 the kernels use the structure of M(q) (docs/model.md):

- M has no coupling between the attitude (phi, theta, psi) and the rest.
- Translation and swing, over (x, y, z, alpha, beta): [[(m + m_p) I3, Bc], [Bc^T, D]] with
  Bc = m_p [e_a, e_b], e_a = dr_p/dalpha and e_b = dr_p/dbeta (Eq. 3), D = m_p l^2 diag(1, c_a^2).
  e_a and e_b are orthogonal with |e_a| = l and |e_b| = l c_a, so the Schur complement
  D - Bc^T Bc / (m + m_p) = (m m_p l^2 / (m + m_p)) diag(1, c_a^2) is diagonal and the 5 x 5 block
  is solved by two divisions and a back-substitution.
- Attitude: M_rot = W^T J W, h_rot = W^T (J dW/dt q_dot + omega x J omega) with omega = W q_dot the
  body rates (Eqs. 5-7); the Euler-Lagrange equations of T_rot = 1/2 omega^T J omega are Euler's
  equations J omega_dot + omega x J omega = W^-T (U2, U3, U4), solved with W^-1 in closed form.

Q - h (Eqs. 11-13) is evaluated from one sine and cosine per angle, shared with the drag on the
payload (Eq. 31 sign corrected, as ``wind.drag``), hand-simplified from ``_generated_model``
(for example h_alpha loses l^2 m_p s_a c_a alpha_dot^2 (s_b^2 + c_b^2 - 1) = 0).
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np

from ..bounds import STATE_BOUND
from ..integrators import DP5_A, DP5_B
from ..params import (
    N_PARAMS,
    PARAM_C_D_P,
    PARAM_C_D_V,
    PARAM_G,
    PARAM_I_XX,
    PARAM_I_YY,
    PARAM_I_ZZ,
    PARAM_L,
    PARAM_M,
    PARAM_M_P,
)
from ..state import N_Q, N_STATE

__all__ = [
    "BATCH_CHUNKS",
    "STATUS_NON_FINITE",
    "STATUS_OK",
    "STATUS_SWING",
    "STATUS_TILT",
    "WORK_SHAPE",
    "CompiledPlant",
    "accelerations_into",
    "drag_into",
    "integrate_substeps",
    "rk5_plant_step",
    "step_batch",
    "step_single",
    "substep_status",
    "warmup",
]

# error_model="numpy": a division by zero gives inf or nan (which step_batch reports as status 1)
# instead of raising ZeroDivisionError out of a whole batch, and costs no branch per division.
_JIT = dict(cache=True, nogil=True, error_model="numpy")
# The helpers of an RK5 step are inlined into their callers at numba's level (inline="always"):
# LLVM then schedules a whole stage, with the same bits (README "Speed": 1.09 M -> 1.51 M compiled
# RK5 steps/s between the two benchmark files). fastmath was tried and left out: a few percent
# more for results that no longer equal the NumPy model's rounding.

STATUS_OK = 0
# Not finite, or an entry beyond bounds.STATE_BOUND: a diverging integration (a stiff drag, say)
# stops there, so the state it keeps, and everything computed from it, stays finite.
STATUS_NON_FINITE = 1
# A substep would leave the tilt or swing bound: the integration stops at the last state within it,
# so no state past the bound is ever integrated from (the coordinates are singular at 90 deg).
STATUS_TILT = 2
STATUS_SWING = 3

# Rows of the RK5 work array: 0-5 the stage derivatives k_i, 6 the stage state, 7 the drag d
# (first 6 entries), 8 the candidate state of a substep (kept apart so a non-finite one is dropped).
WORK_SHAPE = (9, N_STATE)
_STAGE_STATE, _DRAG, _CANDIDATE = 6, 7, 8
# step_batch splits the environments into at most this many contiguous chunks, one work array each.
# A constant, not numba.get_num_threads(): that is a ctypes call, which would keep step_batch out of
# the on-disk cache; prange hands the chunks to the threads.
BATCH_CHUNKS = 64


@numba.njit(**_JIT, inline="always")
def _drag_trig(qd, wind_uav, wind_payload, p, sa, ca, sb, cb, out):
    """d = (d_v, d_p) = C_d |w - r_dot| (w - r_dot) on UAV and payload (Eq. 31), out[:6] [N]."""
    l, c_d_v, c_d_p = p[PARAM_L], p[PARAM_C_D_V], p[PARAM_C_D_P]
    ad, bd = qd[6], qd[7]
    rx = wind_uav[0] - qd[0]
    ry = wind_uav[1] - qd[1]
    rz = wind_uav[2] - qd[2]
    k = c_d_v * math.sqrt(rx * rx + ry * ry + rz * rz)
    out[0] = k * rx
    out[1] = k * ry
    out[2] = k * rz
    # Payload velocity: time derivative of Eq. 3.
    rx = wind_payload[0] - (qd[0] + l * (-sa * sb * ad + ca * cb * bd))
    ry = wind_payload[1] - (qd[1] - l * ca * ad)
    rz = wind_payload[2] - (qd[2] + l * (-sa * cb * ad - ca * sb * bd))
    k = c_d_p * math.sqrt(rx * rx + ry * ry + rz * rz)
    out[3] = k * rx
    out[4] = k * ry
    out[5] = k * rz


@numba.njit(**_JIT, inline="always")
def _accelerations_trig(qd, u, d, p, sf, cf, st, ct, sp, cp, sa, ca, sb, cb, out, o):
    """q_ddot of Eq. 13 into out[o:o + 8], from the sines and cosines of phi..beta."""
    m, I_xx, I_yy, I_zz = p[PARAM_M], p[PARAM_I_XX], p[PARAM_I_YY], p[PARAM_I_ZZ]
    g, m_p, l = p[PARAM_G], p[PARAM_M_P], p[PARAM_L]
    phid, thetad, psid, ad, bd = qd[3], qd[4], qd[5], qd[6], qd[7]
    mt = m + m_p
    mpl = m_p * l
    U1 = u[0]
    ad2 = ad * ad
    bd2 = bd * bd
    swing2 = ad2 + bd2
    adbd2 = 2.0 * ad * bd

    # f = Q - h over (x, y, z): thrust along the body k axis, drag on both bodies, gravity and the
    # centripetal terms of the swinging payload (Eqs. 11-13).
    f_x = U1 * (sf * sp + cf * st * cp) + d[0] + d[3] + mpl * (ca * sb * swing2 + adbd2 * sa * cb)
    f_y = U1 * (cf * st * sp - sf * cp) + d[1] + d[4] - mpl * sa * ad2
    f_z = U1 * cf * ct + d[2] + d[5] + mt * g - mpl * (adbd2 * sa * sb - ca * cb * swing2)
    # Columns of Bc / m_p: e_a = dr_p/dalpha, e_b = dr_p/dbeta (Eq. 3); e_b[1] = 0.
    eax = -l * sa * sb
    eay = -l * ca
    eaz = -l * sa * cb
    ebx = l * ca * cb
    ebz = -l * ca * sb
    f_a = eax * d[3] + eay * d[4] + eaz * d[5] - mpl * sa * (g * cb + l * ca * bd2)
    f_b = ebx * d[3] + ebz * d[5] - mpl * ca * (g * sb - l * sa * adbd2)

    # Diagonal Schur complement (module docstring), then r_ddot = (f_r - Bc s_ddot) / (m + m_p).
    schur = m * m_p * l * l
    a_dd = (mt * f_a - m_p * (eax * f_x + eay * f_y + eaz * f_z)) / schur
    b_dd = (mt * f_b - m_p * (ebx * f_x + ebz * f_z)) / (schur * ca * ca)
    out[o + 0] = (f_x - m_p * (eax * a_dd + ebx * b_dd)) / mt
    out[o + 1] = (f_y - m_p * eay * a_dd) / mt
    out[o + 2] = (f_z - m_p * (eaz * a_dd + ebz * b_dd)) / mt
    out[o + 6] = a_dd
    out[o + 7] = b_dd

    # Attitude: body rates omega = W q_dot, torque tau = W^-T (U2, U3, U4), Euler's equations
    # J omega_dot = tau - omega x J omega, then q_ddot = W^-1 (omega_dot - dW/dt q_dot).
    tt = st / ct
    w_x = phid - st * psid
    w_y = cf * thetad + sf * ct * psid
    w_z = -sf * thetad + cf * ct * psid
    U2, U3, U4 = u[1], u[2], u[3]
    tau_x = U2
    tau_y = sf * tt * U2 + cf * U3 + sf / ct * U4
    tau_z = cf * tt * U2 - sf * U3 + cf / ct * U4
    thpsi = thetad * psid
    v_x = (tau_x - (I_zz - I_yy) * w_y * w_z) / I_xx + ct * thpsi
    v_y = (tau_y - (I_xx - I_zz) * w_z * w_x) / I_yy - (phid * w_z - sf * st * thpsi)
    v_z = (tau_z - (I_yy - I_xx) * w_x * w_y) / I_zz - (-phid * w_y - cf * st * thpsi)
    out[o + 3] = v_x + tt * (sf * v_y + cf * v_z)
    out[o + 4] = cf * v_y - sf * v_z
    out[o + 5] = (sf * v_y + cf * v_z) / ct


@numba.njit(**_JIT)
def accelerations_into(q, qd, u, d, p, out):
    """q_ddot solving Eq. 13 from the structure of M(q); equals ``dynamics.accelerations``.

    Args:
        q, qd: generalized coordinates and velocities, shape (8,) [m, rad, m/s, rad/s].
        u: (U1, U2, U3, U4) [N, N m], shape (4,).
        d: (d_v, d_p) inertial disturbance forces on UAV and payload [N], shape (6,).
        p: ``UAVParams.as_array()``, shape (9,).
        out: receives q_ddot, shape (8,).
    """
    sf, cf = math.sin(q[3]), math.cos(q[3])
    st, ct = math.sin(q[4]), math.cos(q[4])
    sp, cp = math.sin(q[5]), math.cos(q[5])
    sa, ca = math.sin(q[6]), math.cos(q[6])
    sb, cb = math.sin(q[7]), math.cos(q[7])
    _accelerations_trig(qd, u, d, p, sf, cf, st, ct, sp, cp, sa, ca, sb, cb, out, 0)


@numba.njit(**_JIT, inline="always")
def drag_into(q, qd, wind_uav, wind_payload, p, out6):
    """Wind drag d = (d_v, d_p) (Eq. 31, sign corrected); equals ``wind.disturbance_forces``.

    Args:
        q, qd: shape (8,); wind_uav, wind_payload: air velocity at UAV and payload [m/s], (3,).
        p: ``UAVParams.as_array()``, shape (9,).
        out6: receives d [N], shape (6,).
    """
    sa, ca = math.sin(q[6]), math.cos(q[6])
    sb, cb = math.sin(q[7]), math.cos(q[7])
    _drag_trig(qd, wind_uav, wind_payload, p, sa, ca, sb, cb, out6)


@numba.njit(**_JIT, inline="always")
def _state_derivative(xs, u, wind_uav, wind_payload, p, drag, k):
    """k = dx/dt (Eq. 14) with the drag of the stage velocities; drag: scratch, shape (>= 6,)."""
    sf, cf = math.sin(xs[3]), math.cos(xs[3])
    st, ct = math.sin(xs[4]), math.cos(xs[4])
    sp, cp = math.sin(xs[5]), math.cos(xs[5])
    sa, ca = math.sin(xs[6]), math.cos(xs[6])
    sb, cb = math.sin(xs[7]), math.cos(xs[7])
    qd = xs[N_Q:]
    _drag_trig(qd, wind_uav, wind_payload, p, sa, ca, sb, cb, drag)
    for j in range(N_Q):
        k[j] = xs[N_Q + j]
    _accelerations_trig(qd, u, drag, p, sf, cf, st, ct, sp, cp, sa, ca, sb, cb, k, N_Q)


@numba.njit(**_JIT, inline="always")
def rk5_plant_step(x, u, wind_uav, wind_payload, p, h, work, out):
    """One Dormand-Prince fifth-order step of Eq. 14, u and wind held, drag at every stage.

    Equals ``simulation.plant_step`` to round-off.

    Args:
        x: state (16,); u: (4,) [N, N m]; wind_uav, wind_payload: (3,) [m/s];
        p: ``UAVParams.as_array()`` (9,); h: step [s].
        work: scratch of shape ``WORK_SHAPE``, not aliasing x or out.
        out: receives x(t + h), shape (16,); may be x itself.
    """
    xs = work[_STAGE_STATE]
    drag = work[_DRAG]
    _state_derivative(x, u, wind_uav, wind_payload, p, drag, work[0])
    for i in range(1, 6):
        for j in range(N_STATE):
            acc = 0.0
            for s in range(i):
                acc += DP5_A[i, s] * work[s, j]
            xs[j] = x[j] + h * acc
        _state_derivative(xs, u, wind_uav, wind_payload, p, drag, work[i])
    for j in range(N_STATE):
        acc = 0.0
        for s in range(6):
            acc += DP5_B[s] * work[s, j]
        out[j] = x[j] + h * acc


@numba.njit(**_JIT, inline="always")
def _all_finite(x):
    # x * 0 is nan exactly for inf and nan; summing avoids a branch per entry.
    zero = 0.0
    for j in range(x.shape[0]):
        zero += x[j] * 0.0
    return zero == 0.0


@numba.njit(**_JIT, inline="always")
def substep_status(x, max_tilt, max_swing):
    """Status of a candidate substep state: non-finite or diverged first, then tilt, then swing."""
    for j in range(x.shape[0]):
        if not abs(x[j]) <= STATE_BOUND:  # also true for NaN
            return STATUS_NON_FINITE
    if max(abs(x[3]), abs(x[4])) > max_tilt:
        return STATUS_TILT
    if max(abs(x[6]), abs(x[7])) > max_swing:
        return STATUS_SWING
    return STATUS_OK


@numba.njit(**_JIT)
def integrate_substeps(x, u, winds, p, h, n_substeps, work, out, max_tilt, max_swing):
    """n_substeps RK5 steps from x into out; stops before the first substep state that is not
    finite or has an entry beyond STATE_BOUND (status 1), tilts past max_tilt (status 2) or swings
    past max_swing (status 3) [rad]."""
    for j in range(N_STATE):
        out[j] = x[j]
    if not _all_finite(out):
        return STATUS_NON_FINITE
    candidate = work[_CANDIDATE]
    for s in range(n_substeps):
        rk5_plant_step(out, u, winds[s, 0], winds[s, 1], p, h, work, candidate)
        status = substep_status(candidate, max_tilt, max_swing)
        if status != STATUS_OK:
            return status
        for j in range(N_STATE):
            out[j] = candidate[j]
    return STATUS_OK


@numba.njit(**_JIT)
def step_single(x, u, winds, p, h, n_substeps, work, out, max_tilt=math.inf, max_swing=math.inf):
    """One environment over n_substeps RK5 steps of h with u held and a wind per substep.

    Args:
        x: state (16,); u: (4,) [N, N m].
        winds: air velocity at (UAV, payload) for each substep, shape (n_substeps, 2, 3) [m/s].
        p: ``UAVParams.as_array()`` (9,); h: step [s]; work: ``WORK_SHAPE`` scratch.
        out: receives the final state (16,); may be x. When a substep fails (below) it holds the
            last substep state that passed (x itself if x is not finite).
        max_tilt, max_swing: bounds on max(|phi|, |theta|) and max(|alpha|, |beta|) [rad],
            checked at every substep (default: none).

    Returns:
        ``STATUS_OK`` (0), or the first failure: ``STATUS_NON_FINITE`` (1: not finite, or an entry
        beyond ``bounds.STATE_BOUND``), ``STATUS_TILT`` (2), ``STATUS_SWING`` (3).
    """
    if x.shape[0] != N_STATE or out.shape[0] != N_STATE or u.shape[0] != 4 or p.shape[0] != N_PARAMS:
        raise ValueError("step_single: x and out must be (16,), u (4,), p (9,)")
    if winds.shape[0] != n_substeps or winds.shape[1] != 2 or winds.shape[2] != 3:
        raise ValueError("step_single: winds must have shape (n_substeps, 2, 3)")
    if work.shape[0] != WORK_SHAPE[0] or work.shape[1] != WORK_SHAPE[1]:
        raise ValueError("step_single: work must have shape WORK_SHAPE")
    return integrate_substeps(x, u, winds, p, h, n_substeps, work, out, max_tilt, max_swing)


@numba.njit(parallel=True, **_JIT)
def step_batch(X, U, W, P, h, n_substeps, out, status, max_tilt=math.inf, max_swing=math.inf):
    """N environments over n_substeps RK5 steps of h each, in parallel over environments.

    Each environment gives the same bits as ``step_single`` with its rows.

    Args:
        X: states (N, 16); U: inputs held over the substeps (N, 4) [N, N m].
        W: air velocity at (UAV, payload) per substep, (N, n_substeps, 2, 3) [m/s].
        P: parameters per environment, rows of ``UAVParams.as_array()``, (N, 9).
        h: step [s]; n_substeps: RK5 steps per call.
        out: receives the states (N, 16); may be X.
        status: receives per environment the status of ``step_single``, int8 (N,).
        max_tilt, max_swing: bounds checked at every substep, as in ``step_single`` [rad].

    Pass C-contiguous float64 arrays (``warmup`` compiles that signature); another layout, such as
    a ``np.broadcast_to`` view, compiles a new specialization on first use (seconds).
    """
    n = X.shape[0]
    if X.shape[1] != N_STATE or out.shape[0] != n or out.shape[1] != N_STATE:
        raise ValueError("step_batch: X and out must have shape (N, 16)")
    if U.shape[0] != n or U.shape[1] != 4 or P.shape[0] != n or P.shape[1] != N_PARAMS:
        raise ValueError("step_batch: U must have shape (N, 4) and P (N, 9)")
    if W.shape[0] != n or W.shape[1] != n_substeps or W.shape[2] != 2 or W.shape[3] != 3:
        raise ValueError("step_batch: W must have shape (N, n_substeps, 2, 3)")
    if status.shape[0] != n:
        raise ValueError("step_batch: status must have shape (N,)")
    if n == 1:  # no thread launch: a parallel region costs ~3 us, and ms when a core is busy
        status[0] = integrate_substeps(
            X[0], U[0], W[0], P[0], h, n_substeps, np.empty(WORK_SHAPE), out[0], max_tilt, max_swing
        )
        return
    n_chunks = min(n, BATCH_CHUNKS)
    for c in numba.prange(n_chunks):
        work = np.empty(WORK_SHAPE)
        for i in range(c * n // n_chunks, (c + 1) * n // n_chunks):
            status[i] = integrate_substeps(X[i], U[i], W[i], P[i], h, n_substeps, work, out[i], max_tilt, max_swing)


class CompiledPlant:
    """One environment stepped by ``step_single``, with its work arrays allocated once."""

    def __init__(self) -> None:
        self._work = np.empty(WORK_SHAPE)
        self._out = np.empty(N_STATE)

    def step(self, x, u, winds, p_array, h: float, n: int) -> tuple[np.ndarray, int]:
        """Advance x by n RK5 steps of h [s]; winds (n, 2, 3) [m/s]. Returns (new state, status)."""
        status = step_single(
            np.ascontiguousarray(x, dtype=np.float64),
            np.ascontiguousarray(u, dtype=np.float64),
            np.ascontiguousarray(winds, dtype=np.float64),
            np.ascontiguousarray(p_array, dtype=np.float64),
            float(h),
            int(n),
            self._work,
            self._out,
        )
        return self._out.copy(), int(status)


def warmup() -> float:
    """Compile (or load from the on-disk cache) every kernel for its float64 signature.

    Returns:
        The seconds it took.
    """
    from ..params import UAVParams

    start = time.perf_counter()
    params = UAVParams()
    p = params.as_array()
    x = np.zeros(N_STATE)
    u = np.array([params.hover_thrust, 0.0, 0.0, 0.0])
    d = np.zeros(6)
    wind = np.zeros(3)
    qdd = np.empty(N_Q)
    accelerations_into(x[:N_Q], x[N_Q:], u, d, p, qdd)
    drag_into(x[:N_Q], x[N_Q:], wind, wind, p, d)
    work = np.empty(WORK_SHAPE)
    out = np.empty(N_STATE)
    rk5_plant_step(x, u, wind, wind, p, 0.002, work, out)
    bounds = (math.radians(60.0), math.radians(75.0))  # the environments pass their bounds
    step_single(x, u, np.zeros((1, 2, 3)), p, 0.002, 1, work, out, *bounds)
    step_batch(
        x[None],
        u[None],
        np.zeros((1, 1, 2, 3)),
        p[None],
        0.002,
        1,
        np.empty((1, N_STATE)),
        np.empty(1, dtype=np.int8),
        *bounds,
    )
    return time.perf_counter() - start
