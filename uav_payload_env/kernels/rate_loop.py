"""Compiled loops of the "rates" and "attitude" action modes: the counterpart of
`actuators.rate_loop_input`.

At every RK5 step the loop reads the state, computes the body torque J k_p (omega_cmd - omega) and
applies its generalized forces W^T tau with the commanded thrust (`actuators.RateLoop`); the
integration is that of `dynamics.integrate_substeps` otherwise, with the same failure checks.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..actuators import (
    LIMIT_THRUST_MAX,
    LIMIT_THRUST_MIN,
    LIMIT_TORQUE_MAX,
    LOOP_ATTITUDE_GAIN,
    LOOP_GAIN,
    LOOP_HOVER_THRUST,
    LOOP_RATE_MAX,
    LOOP_TILT_MAX,
)
from ..params import PARAM_I_XX, PARAM_I_YY, PARAM_I_ZZ
from ..state import N_STATE
from .dynamics import BATCH_CHUNKS, STATUS_NON_FINITE, STATUS_OK, WORK_SHAPE, rk5_plant_step, substep_status

__all__ = ["integrate_rates", "rate_loop_input_into", "step_batch_rates"]

_JIT = dict(cache=True, nogil=True, error_model="numpy")
_CANDIDATE = 8  # the candidate row of the RK5 work array (`dynamics.WORK_SHAPE`)


@numba.njit(**_JIT, inline="always")
def _clip(value, bound):
    return min(max(value, -bound), bound)


@numba.njit(**_JIT, inline="always")
def rate_loop_input_into(x, a, loop, p, lim, u):
    """u (4,) [N, N m] of the rate loop at state x (16,) for the clipped action a (4,); loop the
    `RateLoop.as_array()` packing, p `UAVParams.as_array()`, lim `ActuatorLimits.as_array()`."""
    thrust = loop[LOOP_HOVER_THRUST] * (1.0 + a[0])
    u[0] = -min(max(thrust, lim[LIMIT_THRUST_MIN]), lim[LIMIT_THRUST_MAX])
    sf, cf = math.sin(x[3]), math.cos(x[3])
    st, ct = math.sin(x[4]), math.cos(x[4])
    phid, thetad, psid = x[11], x[12], x[13]
    k_att = loop[LOOP_ATTITUDE_GAIN]
    if k_att > 0.0:  # the attitude mode: Euler-rate commands toward the commanded tilt, as body rates
        phid_cmd = k_att * (a[1] * loop[LOOP_TILT_MAX] - x[3])
        thetad_cmd = k_att * (a[2] * loop[LOOP_TILT_MAX] - x[4])
        psid_cmd = a[3] * loop[LOOP_RATE_MAX + 2]
        w_x = _clip(phid_cmd - st * psid_cmd, loop[LOOP_RATE_MAX])
        w_y = _clip(cf * thetad_cmd + sf * ct * psid_cmd, loop[LOOP_RATE_MAX + 1])
        w_z = _clip(-sf * thetad_cmd + cf * ct * psid_cmd, loop[LOOP_RATE_MAX + 2])
    else:  # the rates mode
        w_x, w_y, w_z = a[1] * loop[LOOP_RATE_MAX], a[2] * loop[LOOP_RATE_MAX + 1], a[3] * loop[LOOP_RATE_MAX + 2]
    # omega = W q_dot (Eq. 7), then tau = J k_p (omega_cmd - omega) per body axis.
    tau_x = p[PARAM_I_XX] * loop[LOOP_GAIN] * (w_x - (phid - st * psid))
    tau_y = p[PARAM_I_YY] * loop[LOOP_GAIN + 1] * (w_y - (cf * thetad + sf * ct * psid))
    tau_z = p[PARAM_I_ZZ] * loop[LOOP_GAIN + 2] * (w_z - (-sf * thetad + cf * ct * psid))
    # (U2, U3, U4) = W^T tau, each within its limit.
    u[1] = _clip(tau_x, lim[LIMIT_TORQUE_MAX])
    u[2] = _clip(cf * tau_y - sf * tau_z, lim[LIMIT_TORQUE_MAX + 1])
    u[3] = _clip(-st * tau_x + sf * ct * tau_y + cf * ct * tau_z, lim[LIMIT_TORQUE_MAX + 2])


@numba.njit(**_JIT)
def integrate_rates(x, a, loop, lim, winds, p, h, n_substeps, work, out, max_tilt, max_swing, u):
    """`dynamics.integrate_substeps` with the rate loop: before each of the n_substeps RK5 steps
    u (4,) receives the loop's inputs at the current state for the clipped action a; at the end it
    holds those of the last step taken. Returns the status of `integrate_substeps`."""
    for j in range(N_STATE):
        out[j] = x[j]
    for j in range(N_STATE):
        if not math.isfinite(out[j]):
            return STATUS_NON_FINITE
    candidate = work[_CANDIDATE]
    for s in range(n_substeps):
        rate_loop_input_into(out, a, loop, p, lim, u)
        rk5_plant_step(out, u, winds[s, 0], winds[s, 1], p, h, work, candidate)
        status = substep_status(candidate, max_tilt, max_swing)
        if status != STATUS_OK:
            return status
        for j in range(N_STATE):
            out[j] = candidate[j]
    return STATUS_OK


@numba.njit(parallel=True, **_JIT)
def step_batch_rates(X, A, loop, lim, W, P, h, n_substeps, out, status, max_tilt, max_swing, U):
    """`dynamics.step_batch` with the rate loop: N environments, the clipped actions A (N, 4), the
    loop's last inputs into U (N, 4) [N, N m]; each row the bits of `integrate_rates`."""
    n = X.shape[0]
    if n == 1:
        status[0] = integrate_rates(X[0], A[0], loop, lim, W[0], P[0], h, n_substeps, np.empty(WORK_SHAPE),
                                    out[0], max_tilt, max_swing, U[0])  # fmt: skip
        return
    n_chunks = min(n, BATCH_CHUNKS)
    for c in numba.prange(n_chunks):
        work = np.empty(WORK_SHAPE)
        for i in range(c * n // n_chunks, (c + 1) * n // n_chunks):
            status[i] = integrate_rates(X[i], A[i], loop, lim, W[i], P[i], h, n_substeps, work, out[i], max_tilt,
                                        max_swing, U[i])  # fmt: skip
