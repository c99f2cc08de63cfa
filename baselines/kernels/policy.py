"""A `BaselinePolicy` step compiled: observation -> observer -> control law -> action.

`policy_observe_rows` recovers the state, the references and the last applied action from the
observations (the inverse of `uav_payload_env.observation.build_observation`) and advances each
row's observer; `policy_act_rows` runs the control law and maps the commands to actions. Both
work on the arrays of the policy, its controller and its observer, gathered in one
`PolicyArrays` (`BaselinePolicy.kernel_arrays()`), so this and the classes' own methods agree.
The `_row` forms are for a caller that steps rows one by one (`agents.held_step`); the rows are
independent, so calling them row by row gives the bits of one pass. They take the parts of a
`PolicyArrays` they read (`split_policy_arrays`): numba increfs every array of a tuple argument
at each call, so a row's call passes no more arrays than it needs.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from uav_payload_env.actuators import LIMIT_THRUST_MAX, LIMIT_THRUST_MIN, LIMIT_TORQUE_MAX
from uav_payload_env.observation import OBS_DIM
from uav_payload_env.state import N_DIST, N_INPUT, N_STATE

from .control_law import ControlLawArrays, clip, control_law_row, control_law_rows
from .observer import ObserverArrays, observer_reset_row, observer_scratch, observer_update_row

__all__ = [
    "MODE_DOBC",
    "MODE_ORACLE",
    "MODE_REFERENCE",
    "PolicyArrays",
    "PolicyState",
    "input_to_action_row",
    "policy_act_rows",
    "policy_command_row",
    "policy_observe_row",
    "policy_observe_rows",
    "policy_observe_selected",
    "policy_predict_rows",
    "split_policy_arrays",
]

# Where the control law's disturbance comes from: none, the observer, or the caller.
MODE_REFERENCE, MODE_DOBC, MODE_ORACLE = 0, 1, 2


class PolicyArrays(NamedTuple):
    """Everything a compiled step needs to run a `BaselinePolicy` on N rows, updated in place:
    the fields of `PolicyState`, `observer.ObserverArrays` and `control_law.ControlLawArrays`."""

    mode: int  # MODE_REFERENCE, MODE_DOBC or MODE_ORACLE
    ctrl_dt: float  # the policy's control period [s]
    policy_fresh: np.ndarray  # (N,) bool: no observation since the row's episode start
    times: np.ndarray  # (N,) the policy's clock [s]
    controller_fresh: np.ndarray  # (N,) bool: the controller not called since its reset
    controller_t: np.ndarray  # (N,) the time of the controller's last call [s]
    controller_u: np.ndarray  # (N, 4) the controller's last command [N, N m]
    needs_init: np.ndarray  # (N,) bool: the observer starts from the next sample
    hover_thrust: float  # [N]
    z: np.ndarray  # the observer's, from here to dp5_c
    x_last: np.ndarray
    F: np.ndarray
    G_x: np.ndarray
    G_u: np.ndarray
    L: np.ndarray
    u_hover: np.ndarray
    sim_dt: float
    max_estimate: float
    dp5_a: np.ndarray
    dp5_b: np.ndarray
    dp5_c: np.ndarray
    obs_scale: np.ndarray  # (36,) `uav_payload_env.observation.OBS_SCALE`
    limits: np.ndarray  # the controller's `ActuatorLimits.as_array()`
    X: np.ndarray  # (N, 16) the observed states
    R: np.ndarray  # (N, 3, 3) the observed references
    D: np.ndarray  # (N, 6) the disturbance the control law uses [N]
    applied: np.ndarray  # (N, 4) the input applied over the last period [N, N m]
    advance: np.ndarray  # (N,) bool: the rows whose observer advanced
    params: np.ndarray  # (1, N_PARAMS) the controller's model
    gains: np.ndarray  # (25,) `control_law.gains_as_array`
    yaw: np.ndarray  # (N,) psi_d [rad]
    U: np.ndarray  # (N, 4) the commands of a compiled step [N, N m]
    attitude: np.ndarray  # (N, 3) the attitude references of the last command [rad]


class PolicyState(NamedTuple):
    """What `policy_observe_row` reads and writes for each row besides the observer (the fields of
    `PolicyArrays` of the same names)."""

    mode: int
    ctrl_dt: float
    policy_fresh: np.ndarray
    times: np.ndarray
    controller_fresh: np.ndarray
    controller_t: np.ndarray
    controller_u: np.ndarray
    needs_init: np.ndarray
    hover_thrust: float
    obs_scale: np.ndarray
    limits: np.ndarray
    X: np.ndarray
    R: np.ndarray
    D: np.ndarray
    applied: np.ndarray
    advance: np.ndarray


@numba.njit(cache=True, nogil=True, inline="always")
def split_policy_arrays(pol):
    """The `PolicyState`, `observer.ObserverArrays` and `control_law.ControlLawArrays` of pol (a
    `PolicyArrays` or the plain tuple of its members)."""
    pol = PolicyArrays(*pol)
    state = PolicyState(
        pol.mode,
        pol.ctrl_dt,
        pol.policy_fresh,
        pol.times,
        pol.controller_fresh,
        pol.controller_t,
        pol.controller_u,
        pol.needs_init,
        pol.hover_thrust,
        pol.obs_scale,
        pol.limits,
        pol.X,
        pol.R,
        pol.D,
        pol.applied,
        pol.advance,
    )
    observer = ObserverArrays(
        pol.z,
        pol.x_last,
        pol.F,
        pol.G_x,
        pol.G_u,
        pol.L,
        pol.u_hover,
        pol.sim_dt,
        pol.max_estimate,
        pol.dp5_a,
        pol.dp5_b,
        pol.dp5_c,
    )
    law = ControlLawArrays(pol.X, pol.D, pol.params, pol.gains, pol.limits, pol.yaw, pol.U, pol.attitude)
    return state, observer, law


@numba.njit(cache=True, nogil=True)
def policy_observe_row(i, obs, start, state, observer, raw, scratch):
    """`policy_observe_rows` for row i alone, from its observation obs (>= 36,) and its episode
    start flag; state a `PolicyState`, observer an `observer.ObserverArrays`, raw (36,) and
    scratch (`observer.ObserverScratch`) scratch. (The bundles' arrays are read as state.X, not
    bound to names: `observer.observer_update_row`.)"""
    if start:
        state.controller_fresh[i] = True
        state.controller_u[i, 0] = state.hover_thrust
        for j in range(1, N_INPUT):
            state.controller_u[i, j] = 0.0
        if state.mode == MODE_DOBC:
            for j in range(N_STATE):
                raw[j] = 0.0
            observer_reset_row(i, raw[:N_STATE], raw[:N_DIST], observer.z, observer.x_last, observer.L)
            state.needs_init[i] = True
        state.times[i] = 0.0
        state.policy_fresh[i] = True
    span = state.limits[LIMIT_THRUST_MAX] - state.limits[LIMIT_THRUST_MIN]
    for j in range(OBS_DIM):
        raw[j] = np.float64(obs[j]) * state.obs_scale[j]
    x = state.X[i]
    for j in range(3):
        x[j] = raw[19 + j]
        x[3 + j] = raw[6 + j]
        x[8 + j] = raw[22 + j]
        x[11 + j] = raw[9 + j]
        state.R[i, 0, j] = raw[j] + x[j]
        state.R[i, 1, j] = raw[3 + j] + raw[22 + j]
        state.R[i, 2, j] = raw[16 + j]
    x[6], x[7] = raw[12], raw[13]
    x[14], x[15] = raw[14], raw[15]
    a0 = clip(raw[25], -1.0, 1.0)
    state.applied[i, 0] = -(state.limits[LIMIT_THRUST_MIN] + 0.5 * (a0 + 1.0) * span)
    for j in range(3):
        state.applied[i, 1 + j] = clip(raw[26 + j], -1.0, 1.0) * state.limits[LIMIT_TORQUE_MAX + j]
    if not state.policy_fresh[i]:
        state.times[i] += state.ctrl_dt
    state.advance[i] = not state.controller_fresh[i]
    if state.mode == MODE_DOBC:
        if state.controller_fresh[i] and state.needs_init[i]:
            for j in range(N_DIST):
                raw[j] = 0.0
            observer_reset_row(i, x, raw[:N_DIST], observer.z, observer.x_last, observer.L)
            state.needs_init[i] = False
        dt_i = state.times[i] - state.controller_t[i] if state.advance[i] else 1.0
        observer_update_row(i, dt_i, state.advance[i], observer, state.X, state.applied, state.D, scratch)
    elif state.mode == MODE_REFERENCE:
        for r in range(N_DIST):
            state.D[i, r] = 0.0
    state.controller_t[i] = state.times[i]
    state.controller_fresh[i] = False
    state.policy_fresh[i] = False


@numba.njit(cache=True, nogil=True)
def policy_observe_selected(rows, obs, starts, pol):
    """`policy_observe_rows` for the row indices `rows` only (obs and starts have all N rows);
    the other rows are left as they are."""
    state, observer, _ = split_policy_arrays(pol)
    raw = np.empty(OBS_DIM)
    scratch = observer_scratch()
    for i in rows:
        policy_observe_row(i, obs[i], starts[i], state, observer, raw, scratch)


@numba.njit(cache=True, nogil=True)
def policy_observe_rows(obs, starts, pol):
    """`baselines.policy.BaselinePolicy.observe` for every row, without the per-call NumPy work:
    restart the rows in `starts`, recover (X, R, last action) from the observations obs (N, >= 36),
    advance each observer over ctrl_dt under the applied input, and leave the disturbance used by
    the control law in pol.D: 0 (MODE_REFERENCE), the observer's estimate (MODE_DOBC), or
    untouched (MODE_ORACLE: the caller's).

    pol: a `PolicyArrays`, or the plain tuple of its members, as Python hands it (here and in the
    other functions that take pol; `uav_payload_env.kernels` says why).
    """
    policy_observe_selected(np.arange(obs.shape[0]), obs, starts, pol)


@numba.njit(cache=True, nogil=True)
def input_to_action_row(u, lim, out):
    """The normalized action (float32 (4,) into out) of the command u (4,) [N, N m], saturated
    first: `uav_payload_env.actuators.input_to_action` then the cast to float32."""
    span = lim[LIMIT_THRUST_MAX] - lim[LIMIT_THRUST_MIN]
    u0 = clip(u[0], -lim[LIMIT_THRUST_MAX], -lim[LIMIT_THRUST_MIN])
    out[0] = np.float32(clip(2.0 * (-u0 - lim[LIMIT_THRUST_MIN]) / span - 1.0, -1.0, 1.0))
    for j in range(3):
        t_max = lim[LIMIT_TORQUE_MAX + j]
        uj = clip(u[1 + j], -t_max, t_max)
        out[1 + j] = np.float32(clip(uj / t_max, -1.0, 1.0))


@numba.njit(cache=True, nogil=True)
def policy_command_row(i, ref, law, controller_u, law_scratch):
    """The control law of `policy_act_rows` for row i alone, tracking the references ref (3, 3):
    law (a `control_law.ControlLawArrays`) receives law.U[i] and law.attitude[i], controller_u
    (N, 4) the same command (the action: `input_to_action_row(law.U[i], ...)`); law_scratch a
    `control_law.ControlLawScratch`."""
    P, yaw, U = law.params, law.yaw, law.U
    p = P[i if P.shape[0] > 1 else 0]
    psi_d = yaw[i if yaw.shape[0] > 1 else 0]
    control_law_row(law.X[i], ref, law.D[i], p, law.gains, law.limits, psi_d, law_scratch, U[i], law.attitude[i])
    for j in range(N_INPUT):
        controller_u[i, j] = U[i, j]


@numba.njit(cache=True, nogil=True, inline="always")
def _act_rows(state, law, R, U, actions):
    """The control law for every row of law tracking R, into U and the controller's last output,
    and U as actions."""
    n = law.X.shape[0]
    law = ControlLawArrays(law.X, law.D, law.params, law.gains, law.limits, law.yaw, U, law.attitude)
    control_law_rows(law, R, 0, n)
    for i in range(n):
        for j in range(N_INPUT):
            state.controller_u[i, j] = U[i, j]
        input_to_action_row(U[i], law.limits, actions[i])


@numba.njit(cache=True, nogil=True)
def policy_act_rows(pol, R, U, actions):
    """The control law for every row, tracking R (N, 3, 3): the commands into U (N, 4) and the
    controller's last output, the attitude references into pol.attitude, and U as normalized
    actions (float32 (N, 4), `uav_payload_env.actuators.input_to_action`)."""
    state, _, law = split_policy_arrays(pol)
    _act_rows(state, law, R, U, actions)


@numba.njit(cache=True, nogil=True)
def policy_predict_rows(obs, starts, pol, U, actions):
    """`policy_observe_rows` then `policy_act_rows` for the observed references, in one call
    (`BaselinePolicy.predict`): U (N, 4) and actions (N, 4) float32 receive the commands."""
    state, observer, law = split_policy_arrays(pol)
    raw = np.empty(OBS_DIM)
    scratch = observer_scratch()
    for i in range(obs.shape[0]):
        policy_observe_row(i, obs[i], starts[i], state, observer, raw, scratch)
    _act_rows(state, law, state.R, U, actions)
