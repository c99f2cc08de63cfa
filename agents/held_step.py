"""One agent step of the SB3 adapter in one compiled call: baseline, residual and environment.

`held_step_batch` does for each of N environments what `agents.vec_env.SB3VectorEnv.step_wait`
does on its general path with one `UAVPayloadVectorEnv.step` and two `BaselinePolicy` calls per
control step, for the k = action_repeat control steps of the agent's held residual:

    for each control step j < k (the row's episode not ended):
        references = the baseline's observed references, shifted by the residual (setpoint /
                     accel), and its control law (`baselines.batched.policy_command_row`);
        the torque residual added to the command and saturated (`agents.residual.combine`);
        the vector env's step of that row (`uav_payload_env.kernels.vector_step.step_rows`), its
        wind computed there (`uav_payload_env.wind.fused`) or taken from the hold's block;
        reward, return and length; the end of the episode (termination or time limit) stops the row;
        the baseline's observer on the new observation (`baselines.batched.policy_observe_row`).

with the same arithmetic in the same order, so the same bits (tests/test_held_step.py checks the
adapter with the fused step against its general path). The rows are independent within an agent
step, so the parallel loop over rows needs no synchronisation between the k control steps.

What stays in Python (`SB3VectorEnv`): the Dryden noise of the hold drawn from each row's
generator (`wind.fused`; the winds themselves are computed in the compiled steps, except for a
wind structure the fused sampler does not know, sampled by one call of the batched wind sampler
for k control steps), the episode ends (metrics, resets, the baseline's restart) and the
observation extras.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from baselines.kernels.control_law import control_law_scratch
from baselines.kernels.observer import observer_scratch
from baselines.kernels.policy import input_to_action_row, policy_command_row, policy_observe_row
from uav_payload_env.kernels.dynamics import _BATCH_CHUNKS, WORK_SHAPE
from uav_payload_env.kernels.env_step import action_to_input_into
from uav_payload_env.kernels.vector_step import step_rows
from uav_payload_env.observation import OBS_DIM
from uav_payload_env.state import N_DIST, N_INPUT

__all__ = ["RESIDUAL_CODES", "command_rows", "held_step_batch"]

# Residual interface -> the code the kernel takes.
RESIDUAL_CODES = {"torque": 0, "setpoint": 1, "accel": 2}
_TORQUE, _SETPOINT, _ACCEL = 0, 1, 2


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _command(i, kind, res_scale, res, ref, pol, law_scratch):
    """The baseline's command of row i (pol.U[i], pol.attitude[i], pol.controller_u[i]) for its
    observed references shifted by the setpoint or accel residual
    (`agents.residual.ResidualInterface.command`); ref (3, 3) and law_scratch
    (`baselines.kernels.control_law.ControlLawScratch`) are scratch."""
    for r in range(3):
        for c in range(3):
            ref[r, c] = pol.R[i, r, c]
    if kind == _SETPOINT:
        for c in range(3):
            ref[0, c] += res_scale[c] * res[i, c]
            ref[1, c] += res_scale[3 + c] * res[i, 3 + c]
    elif kind == _ACCEL:
        for c in range(3):
            ref[2, c] += res_scale[c] * res[i, c]
    policy_command_row(i, ref, pol, law_scratch)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def command_rows(rows, kind, res_scale, res, pol):
    """`_command` for the row indices `rows` (the general path computes it for held rows too)."""
    ref = np.empty((3, 3))
    law_scratch = control_law_scratch()
    for i in rows:
        _command(i, kind, res_scale, res, ref, pol, law_scratch)


@numba.njit(parallel=True, cache=True, nogil=True, error_model="numpy")
def held_step_batch(
    k_repeat, kind, res_scale, actions, res, penalty, max_steps,
    X, U, A, W, block, winds, invariant, P, h, n_substeps, max_tilt, max_swing, ctrl_step, sim_step, grid,
    preview_steps, ctrl_dt, durations, R_env, hover_action, weights, bounds, obs_scale, OBS, DIST, TERMS, reasons,
    errors, status, effort, t0, last_t, last_norm, count, sums, max_norm, max_swing_rec, effort_sum, env_lim,
    pol,
    fused, order, steady, g_amp, g_on, g_dur, g_dir, g_dt, d_state, Phi, noise_factor, C, d_mean, noise, cursor,
    total, returns, lengths, end_step, terminated, truncated, ended, D_prev, D_prev2, bad, summary,
):  # fmt: skip
    """One agent step (k_repeat control steps) of N environments, in place.

    Args:
        k_repeat: control steps per agent step; kind: `RESIDUAL_CODES` value; res_scale (d,)
            the interface's scale; actions (N, d) the agent's actions; res (N, d) receives them
            clipped to [-1, 1] (np.clip), the residuals; penalty (N,) the agent's per-control-step
            penalty; max_steps: the time limit in control steps (0: none).
        The vector env's arrays, as `kernels.vector_step.vector_step_batch` takes them, except
        W (N, n_substeps, 2, 3) scratch for the substep winds and block (N, k_repeat n_substeps, 3)
        the hold's wind of the time-varying rows that are not fused (steps sim_step + 1 ...);
        env_lim its limits; fused ... cursor the fused winds (`vector_step_batch`'s).
        The baseline's arrays, as `baselines.batched.policy_observe_rows` and `policy_act_rows`
        take them (X_pol, R_pol, D: its last observation's state, references and disturbance).
        Outputs: total (N,) the agent's reward, returns (N,) and lengths (N,) advanced,
        end_step (N,) the control step in which the row's episode ended (-1: it did not),
        terminated, truncated, ended (N,) bool (ended: either), D_prev and D_prev2 (N, 6): D one
        and two control steps before the row's last (for the d_hat-rate extra), bad (N,) True
        where a command was not finite (the row stopped there); summary (3,) int64: the number of
        bad rows, the number of ended rows and the largest end_step among those.

    Returns:
        -1 when an action is not finite (nothing else is read or written: the caller raises), else
        0.
    """
    n = X.shape[0]
    D = pol.D
    for i in range(n):  # np.all(np.isfinite(actions)) first, so a bad action changes nothing
        for c in range(actions.shape[1]):
            if not math.isfinite(actions[i, c]):
                return -1
    for i in range(n):
        for c in range(actions.shape[1]):
            res[i, c] = min(max(actions[i, c], -1.0), 1.0)  # np.clip of a finite value
    n_chunks = min(n, _BATCH_CHUNKS)
    for chunk in numba.prange(n_chunks):
        work = np.empty(WORK_SHAPE)
        ref = np.empty((3, 3))
        u_sum = np.empty(N_INPUT)
        act = np.empty((1, N_INPUT), dtype=np.float32)
        act64 = np.empty(N_INPUT)
        raw = np.empty(OBS_DIM)
        observer = observer_scratch()
        law_scratch = control_law_scratch()
        part, new, wind_sum = np.empty((1, n_substeps, 3)), np.empty(5), np.empty((n_substeps, 3))
        for i in range(chunk * n // n_chunks, (chunk + 1) * n // n_chunks):
            end_step[i] = -1
            terminated[i] = False
            truncated[i] = False
            bad[i] = False
            for r in range(N_DIST):
                D_prev[i, r] = D[i, r]
                D_prev2[i, r] = D[i, r]
            for j in range(k_repeat):
                for r in range(N_DIST):
                    D_prev2[i, r] = D_prev[i, r]
                    D_prev[i, r] = D[i, r]
                _command(i, kind, res_scale, res, ref, pol, law_scratch)
                if kind == _TORQUE:  # agents.residual.combine, with the environment's limits
                    for c in range(N_INPUT):
                        u_sum[c] = pol.U[i, c] + res_scale[c] * res[i, c]
                    input_to_action_row(u_sum, env_lim, act[0])
                else:
                    input_to_action_row(pol.U[i], pol.limits, act[0])
                for c in range(N_INPUT):
                    act64[c] = np.float64(act[0, c])
                # The environment's step.
                if not action_to_input_into(act64, env_lim, A[i], U[i]):
                    bad[i] = True
                    break
                e = 0.0
                for c in range(N_INPUT):
                    e += (A[i, c] - hover_action[c]) ** 2
                effort[i] = e * ctrl_dt
                if not invariant[i] and not fused[i]:
                    base = j * n_substeps
                    for p in range(2):
                        for c in range(3):
                            W[i, 0, p, c] = winds[i, p, c]
                    for s in range(1, n_substeps):
                        for p in range(2):
                            for c in range(3):
                                W[i, s, p, c] = block[i, base + s - 1, c]
                    for p in range(2):
                        for c in range(3):
                            winds[i, p, c] = block[i, base + n_substeps - 1, c]
                step_rows(
                    i, i + 1, X, U, A, W, winds, invariant, P, h, n_substeps, max_tilt, max_swing, work, ctrl_step,
                    sim_step, grid, preview_steps, ctrl_dt, durations, R_env, hover_action, weights, bounds,
                    obs_scale, OBS, DIST, TERMS, reasons, errors, status, effort, t0, last_t, last_norm, count, sums,
                    max_norm, max_swing_rec, effort_sum, fused, order, steady, g_amp, g_on, g_dur, g_dir, g_dt,
                    d_state, Phi, noise_factor, C, d_mean, noise, cursor, part, new, wind_sum,
                )  # fmt: skip
                reward = TERMS[i, 0] + TERMS[i, 1] + TERMS[i, 2] + TERMS[i, 3]
                total[i] += reward - penalty[i]
                returns[i] += reward
                lengths[i] += 1
                if reasons[i] != 0:
                    terminated[i] = True
                elif max_steps > 0 and ctrl_step[i] >= max_steps:
                    truncated[i] = True
                if terminated[i] or truncated[i]:
                    end_step[i] = j
                    break
                policy_observe_row(i, OBS[i], False, pol, raw, observer)
    n_bad, n_ended, last_end = 0, 0, -1
    for i in range(n):
        ended[i] = terminated[i] or truncated[i]
        n_bad += bad[i]
        if ended[i]:
            n_ended += 1
            last_end = max(last_end, end_step[i])
    summary[0], summary[1], summary[2] = n_bad, n_ended, last_end
    return 0
