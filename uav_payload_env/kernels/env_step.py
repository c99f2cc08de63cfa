"""Compiled per-step glue shared by the single and the vector environment.

Each function here is the compiled counterpart of readable NumPy code elsewhere, and
tests/test_compiled.py checks that they agree: `action_to_input_into` of
`actuators.action_to_input` (with the clip to [-1, 1]), and `post_step_into` of
`observation.build_observation` (entries 0-28), `wind.drag.disturbance_forces`, and the
termination and reward rules written out in the `UAVPayloadEnv` docstring, and `preview_into`
of `observation.fill_preview` on a reference grid.
"""

from __future__ import annotations

import math

import numba

from ..actuators import LIMIT_THRUST_MAX, LIMIT_THRUST_MIN, LIMIT_TORQUE_MAX
from ..observation import OBS_BOUND
from .dynamics import STATUS_NON_FINITE, STATUS_SWING, STATUS_TILT, drag_into

__all__ = [
    "BOUND_POSITION_ERROR",
    "BOUND_SWING",
    "BOUND_TILT",
    "N_BOUNDS",
    "REASON_CODES",
    "REWARD_TERMS",
    "WEIGHT_POSITION_SCALE",
    "action_to_input_into",
    "post_step_batch",
    "post_step_into",
    "preview_into",
]

_JIT = dict(cache=True, nogil=True, error_model="numpy")

# Index = code returned by the kernels; values are TerminationReason member names.
REASON_CODES = ("NONE", "TILT", "PAYLOAD_SWING", "POSITION_ERROR", "NON_FINITE")
_REASON_NONE, _REASON_TILT, _REASON_SWING, _REASON_POSITION_ERROR, _REASON_NON_FINITE = range(len(REASON_CODES))

# The reward terms in the order of `terms` (and of `info["reward_terms"]`); the weights array the
# kernels read (`RewardWeights.as_array()`) has the weight of each term at the term's index.
REWARD_TERMS = ("tracking", "swing", "effort", "termination")
_TERM_TRACKING, _TERM_SWING, _TERM_EFFORT, _TERM_TERMINATION = range(len(REWARD_TERMS))
# After the term weights: the position scale sigma [m] of the bounded reward (0: the tracking reward).
WEIGHT_POSITION_SCALE = len(REWARD_TERMS)

# Entries of the termination bounds array (max_tilt [rad], max_swing [rad], max_position_error [m]).
BOUND_TILT = 0
BOUND_SWING = 1
BOUND_POSITION_ERROR = 2
N_BOUNDS = 3


@numba.njit(**_JIT)
def action_to_input_into(action, lim, a_out, u_out) -> bool:
    """Clip the action to [-1, 1] into a_out and map it to u_out; False if it is not finite."""
    for i in range(4):
        if not math.isfinite(action[i]):
            return False
    for i in range(4):
        a_out[i] = min(max(action[i], -1.0), 1.0)
    thrust_min = lim[LIMIT_THRUST_MIN]
    u_out[0] = -(thrust_min + 0.5 * (a_out[0] + 1.0) * (lim[LIMIT_THRUST_MAX] - thrust_min))
    for i in range(1, 4):
        u_out[i] = a_out[i] * lim[LIMIT_TORQUE_MAX + i - 1]
    return True


@numba.njit(**_JIT, inline="always")
def _put(obs, i, value, scale):
    obs[i] = min(max(value / scale[i], -OBS_BOUND), OBS_BOUND)


@numba.njit(**_JIT, inline="always")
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


@numba.njit(**_JIT, inline="always")
def post_step_into(x, ref, last_action, hover_action, wind, p, weights, bounds, status, scale, obs, dist, terms):
    """Observation, drag, termination and reward after a step, for one environment.

    Args:
        x (16,), ref (3, 3), last_action (4,), hover_action (4,), wind (2, 3) at the UAV and the
        payload, p (N_PARAMS,) (`UAVParams.as_array`), weights (5,) (`RewardWeights.as_array`:
        the weights in the order of REWARD_TERMS, then the position scale), bounds (N_BOUNDS,) at BOUND_TILT, BOUND_SWING,
        BOUND_POSITION_ERROR [rad, rad, m], status: of the integration (``kernels.dynamics.step_single``,
        which checks the tilt and swing bounds at every substep).
        Outputs: obs (36,) float32 (entries 0-28 here; the preview 29-35 by
        `observation.fill_preview`), dist (6,), terms (4,) reward terms.

    Returns:
        (reason code, position error norm [m]).
    """
    _observation(x, ref, last_action, scale, obs)
    drag_into(x[:8], x[8:], wind[0], wind[1], p, dist)
    error = math.sqrt((ref[0, 0] - x[0]) ** 2 + (ref[0, 1] - x[1]) ** 2 + (ref[0, 2] - x[2]) ** 2)
    max_error = bounds[BOUND_POSITION_ERROR]
    reason = _REASON_NONE
    if status == STATUS_NON_FINITE:
        reason = _REASON_NON_FINITE
    elif status == STATUS_TILT:
        reason = _REASON_TILT
    elif status == STATUS_SWING:
        reason = _REASON_SWING
    elif error > max_error:
        reason = _REASON_POSITION_ERROR
    effort = 0.0
    for i in range(4):
        effort += (last_action[i] - hover_action[i]) ** 2
    scale = weights[WEIGHT_POSITION_SCALE]
    if scale > 0.0:  # the bounded reward: positive, 1 at zero error (`config.RewardWeights`)
        terms[_TERM_TRACKING] = weights[_TERM_TRACKING] * (1.0 - math.tanh(min(error, max_error) / scale))
    else:
        terms[_TERM_TRACKING] = -weights[_TERM_TRACKING] * min(error, max_error)
    terms[_TERM_SWING] = -weights[_TERM_SWING] * min(x[6] ** 2 + x[7] ** 2, 2.0 * bounds[BOUND_SWING] ** 2)
    terms[_TERM_EFFORT] = -weights[_TERM_EFFORT] * effort
    terms[_TERM_TERMINATION] = -weights[_TERM_TERMINATION] if reason != _REASON_NONE else 0.0
    return reason, error


@numba.njit(**_JIT, inline="always")
def preview_into(obs, position, grid, k, preview_steps, progress):
    """The preview entries 29-35 of obs (float32 (36,)) as `observation.fill_preview`, from the
    reference grid (K, 3, 3): r_d at steps k + preview_steps (all < K) minus position (3,) [m],
    then progress = t / duration clipped to [0, OBS_BOUND]."""
    for j in range(preview_steps.shape[0]):
        for c in range(3):
            obs[29 + 3 * j + c] = min(max(grid[k + preview_steps[j], 0, c] - position[c], -OBS_BOUND), OBS_BOUND)
    obs[35] = min(max(progress, 0.0), OBS_BOUND)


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
