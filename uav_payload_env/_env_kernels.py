"""Compiled per-step glue shared by the single and the vector environment.

Each function here is a compiled copy of a readable NumPy function elsewhere, and the tests check
they agree: `action_to_input_into` (`actuators.action_to_input`), `observation_into`
(`observation.build_observation`), the drag of `wind.drag`, and the termination and reward rules
written out in the `UAVPayloadEnv` docstring.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ._compiled import STATUS_NON_FINITE, STATUS_SWING, STATUS_TILT, drag_into
from .observation import OBS_BOUND, OBS_SCALE

__all__ = [
    "REASON_CODES",
    "action_to_input_into",
    "limits_array",
    "post_step_batch",
    "post_step_into",
]

_JIT = dict(cache=True, nogil=True, error_model="numpy")

# Index = code returned by the kernels; values are TerminationReason member names.
REASON_CODES = ("NONE", "TILT", "PAYLOAD_SWING", "POSITION_ERROR", "NON_FINITE")
_SCALE = np.array(OBS_SCALE)


def limits_array(limits) -> np.ndarray:
    """(thrust_min, thrust_max, torque_max x 3) for the kernels."""
    return np.array([limits.thrust_min, limits.thrust_max, *limits.torque_max], dtype=np.float64)


@numba.njit(**_JIT)
def action_to_input_into(action, lim, a_out, u_out) -> bool:
    """Clip the action to [-1, 1] into a_out and map it to u_out; False if it is not finite."""
    for i in range(4):
        if not math.isfinite(action[i]):
            return False
    for i in range(4):
        a_out[i] = min(max(action[i], -1.0), 1.0)
    u_out[0] = -(lim[0] + 0.5 * (a_out[0] + 1.0) * (lim[1] - lim[0]))
    for i in range(1, 4):
        u_out[i] = a_out[i] * lim[1 + i]
    return True


@numba.njit(**_JIT, inline="always")
def _put(obs, i, value, scale):
    obs[i] = min(max(value / scale[i], -OBS_BOUND), OBS_BOUND)


@numba.njit(**_JIT)
def _observation(x, ref, last_action, scale, obs):
    for i in range(3):
        _put(obs, i, ref[0, i] - x[i], scale)
        _put(obs, 3 + i, ref[1, i] - x[8 + i], scale)
        _put(obs, 6 + i, x[3 + i], scale)
        _put(obs, 9 + i, x[11 + i], scale)
        _put(obs, 16 + i, ref[2, i], scale)
        _put(obs, 19 + i, x[i], scale)
        _put(obs, 22 + i, x[8 + i], scale)
    for i in range(2):
        _put(obs, 12 + i, x[6 + i], scale)
        _put(obs, 14 + i, x[14 + i], scale)
    for i in range(4):
        _put(obs, 25 + i, last_action[i], scale)


@numba.njit(**_JIT)
def post_step_into(x, ref, last_action, hover_action, wind, p, weights, bounds, status, scale, obs, dist, terms):
    """Observation, drag, termination and reward after a step, for one environment.

    Args:
        x (16,), ref (3, 3), last_action (4,), hover_action (4,), wind (2, 3) at the UAV and the
        payload, p (9,), weights (tracking, swing, effort, termination), bounds (max_tilt,
        max_swing, max_position_error), status: of the integration (``_compiled.step_single``,
        which checks the tilt and swing bounds at every substep).
        Outputs: obs (36,) float32 (entries 0-28 here; the preview 29-35 by
        `observation.fill_preview`), dist (6,), terms (4,) reward terms.

    Returns:
        (reason code, position error norm [m]).
    """
    _observation(x, ref, last_action, scale, obs)
    drag_into(x[:8], x[8:], wind[0], wind[1], p, dist)
    error = math.sqrt((ref[0, 0] - x[0]) ** 2 + (ref[0, 1] - x[1]) ** 2 + (ref[0, 2] - x[2]) ** 2)
    reason = 0
    if status == STATUS_NON_FINITE:
        reason = 4
    elif status == STATUS_TILT:
        reason = 1
    elif status == STATUS_SWING:
        reason = 2
    elif error > bounds[2]:
        reason = 3
    effort = 0.0
    for i in range(4):
        effort += (last_action[i] - hover_action[i]) ** 2
    terms[0] = -weights[0] * min(error, bounds[2])
    terms[1] = -weights[1] * min(x[6] ** 2 + x[7] ** 2, 2.0 * bounds[1] ** 2)
    terms[2] = -weights[2] * effort
    terms[3] = -weights[3] if reason != 0 else 0.0
    return reason, error


@numba.njit(parallel=False, **_JIT)
def post_step_batch(X, R, A, hover_action, W, P, weights, bounds, status, scale, OBS, DIST, TERMS, reasons, errors):
    """`post_step_into` for each row (N environments)."""
    for i in range(X.shape[0]):
        reasons[i], errors[i] = post_step_into(
            X[i],
            R[i],
            A[i],
            hover_action,
            W[i],
            P[i],
            weights,
            bounds,
            status[i],
            scale,
            OBS[i],
            DIST[i],
            TERMS[i],
        )
