"""One agent step of the SB3 adapter in one compiled call: baseline, residual and environment.

`held_step_batch` does for each of N environments what `agents.vec_env.SB3VectorEnv.step_wait`
does on its general path (one `UAVPayloadVectorEnv.step` and two `BaselinePolicy` calls per
control step) for the k control steps of the agent's held residual, with the same arithmetic in
the same order (tests/test_held_step.py checks the bits):

    for each control step j < k (the row's episode not ended):
        the baseline's command for its observed references shifted by the residual (setpoint /
            accel), the torque residual added and saturated (`agents.residual.combine`);
        the vector env's step of that row (`uav_payload_env.kernels.vector_step.step_rows`);
        reward, return and length; the end of the episode stops the row;
        the baseline's observer on the new observation.

The rows are independent within an agent step, so the parallel loop over rows needs no
synchronisation between the k control steps. What stays in Python (`SB3VectorEnv`): the Dryden
noise of the hold, the wind of a structure the fused sampler does not know, the episode ends
(metrics, resets, the baseline's restart) and the observation extras.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from baselines.kernels.control_law import control_law_scratch
from baselines.kernels.observer import observer_scratch
from baselines.kernels.policy import (
    PolicyArrays,
    input_to_action_row,
    policy_command_row,
    policy_observe_row,
    split_policy_arrays,
)
from uav_payload_env.kernels.dynamics import BATCH_CHUNKS, WORK_SHAPE
from uav_payload_env.kernels.env_step import action_to_input_into
from uav_payload_env.kernels.vector_step import StepSettings, VectorState, step_rows
from uav_payload_env.metrics import RecorderArrays
from uav_payload_env.observation import OBS_DIM
from uav_payload_env.state import N_DIST, N_INPUT
from uav_payload_env.wind.fused import FusedWindArrays, wind_scratch

__all__ = ["RESIDUAL_CODES", "AgentStep", "HeldStepBuffers", "command_rows", "held_step_batch", "held_step_buffers"]

# Residual interface -> the code the kernel takes.
RESIDUAL_CODES = {"torque": 0, "setpoint": 1, "accel": 2}
_TORQUE, _SETPOINT, _ACCEL = 0, 1, 2

_JIT = dict(cache=True, nogil=True, error_model="numpy")


class AgentStep(NamedTuple):
    """The agent's side of one held step."""

    k_repeat: int  # control steps per agent step
    residual_kind: int  # a `RESIDUAL_CODES` value
    residual_scale: np.ndarray  # (d,) the residual interface's scale
    actions: np.ndarray  # (N, d) the agent's actions (float64)
    penalty: np.ndarray  # (N,) the agent's penalty per control step


class HeldStepBuffers(NamedTuple):
    """The arrays a held step writes besides the environment's and the baseline's (`held_step_buffers`)."""

    residuals: np.ndarray  # (N, d) the actions clipped to [-1, 1] (np.clip)
    block: np.ndarray  # (N, k n_substeps, 3) the hold's wind of the unfused time-varying rows
    effort: np.ndarray  # (N,) scratch: a control step's effort increments
    terms: np.ndarray  # (N, 4) scratch: a control step's reward terms
    returns: np.ndarray  # (N,) the episodes' returns, advanced
    lengths: np.ndarray  # (N,) int64 the episodes' lengths, advanced
    term_sums: np.ndarray  # (N, 4) the episodes' reward terms, summed by term, advanced
    end_step: np.ndarray  # (N,) int64 the control step in which the row's episode ended (-1: none)
    terminated: np.ndarray  # (N,) bool
    truncated: np.ndarray  # (N,) bool
    ended: np.ndarray  # (N,) bool: either
    D_prev: np.ndarray  # (N, 6) the baseline's D one control step before the row's last
    D_prev2: np.ndarray  # (N, 6) and two
    bad: np.ndarray  # (N,) bool: a command was not finite (the row stopped there)
    summary: np.ndarray  # (3,) int64: bad rows, ended rows, the largest end_step among those


def held_step_buffers(
    n: int, action_dim: int, block_steps: int, returns: np.ndarray, lengths: np.ndarray, term_sums: np.ndarray
) -> HeldStepBuffers:
    """New buffers for N rows, actions of action_dim entries and a wind block of block_steps
    simulation steps, around the caller's returns (N,), lengths (N,) int64 and reward-term sums
    (N, 4)."""
    return HeldStepBuffers(
        residuals=np.zeros((n, action_dim)),
        block=np.zeros((n, block_steps, 3)),
        effort=np.zeros(n),
        terms=np.zeros((n, 4)),
        returns=returns,
        lengths=lengths,
        term_sums=term_sums,
        end_step=np.zeros(n, dtype=np.int64),
        terminated=np.zeros(n, dtype=bool),
        truncated=np.zeros(n, dtype=bool),
        ended=np.zeros(n, dtype=bool),
        D_prev=np.zeros((n, 6)),
        D_prev2=np.zeros((n, 6)),
        bad=np.zeros(n, dtype=bool),
        summary=np.zeros(3, dtype=np.int64),
    )


@numba.njit(**_JIT, inline="always")
def _command(i, kind, res_scale, res, ref, R_pol, law, controller_u, law_scratch):
    """The baseline's command of row i (law.U[i], law.attitude[i], controller_u[i]) for its
    observed references R_pol[i] shifted by the setpoint or accel residual
    (`agents.residual.ResidualInterface.command`); law the baseline's
    `baselines.kernels.control_law.ControlLawArrays`, ref (3, 3) and law_scratch scratch."""
    for r in range(3):
        for c in range(3):
            ref[r, c] = R_pol[i, r, c]
    if kind == _SETPOINT:
        for c in range(3):
            ref[0, c] += res_scale[c] * res[i, c]
            ref[1, c] += res_scale[3 + c] * res[i, 3 + c]
    elif kind == _ACCEL:
        for c in range(3):
            ref[2, c] += res_scale[c] * res[i, c]
    policy_command_row(i, ref, law, controller_u, law_scratch)


@numba.njit(**_JIT)
def command_rows(rows, kind, res_scale, res, pol):
    """`_command` for the row indices `rows` (the general path computes it for held rows too);
    pol a `PolicyArrays`."""
    state, _, law = split_policy_arrays(pol)
    ref = np.empty((3, 3))
    law_scratch = control_law_scratch()
    for i in rows:
        _command(i, kind, res_scale, res, ref, state.R, law, state.controller_u, law_scratch)


@numba.njit(**_JIT)
def _held_rows(first, stop, agent, settings, env, recorder, wind, pol, buffers, obs, total):
    """`held_step_batch` for rows first..stop-1 (one thread's block)."""
    work = np.empty(WORK_SHAPE)
    ref = np.empty((3, 3))
    u_sum = np.empty(N_INPUT)
    act = np.empty((1, N_INPUT), dtype=np.float32)
    act64 = np.empty(N_INPUT)
    raw = np.empty(OBS_DIM)
    observer_work = observer_scratch()
    law_scratch = control_law_scratch()
    scratch = wind_scratch(settings.n_substeps)
    state, observer, law = split_policy_arrays(pol)
    kind, res_scale, res = agent.residual_kind, agent.residual_scale, buffers.residuals
    n_substeps, env_lim, D, terms = settings.n_substeps, settings.limits, pol.D, buffers.terms
    R_pol, U_pol, controller_u = state.R, law.U, state.controller_u
    W, winds, block, A, U = env.substep_winds, env.winds, buffers.block, env.actions, env.inputs
    end_step, terminated, truncated = buffers.end_step, buffers.terminated, buffers.truncated
    D_prev, D_prev2 = buffers.D_prev, buffers.D_prev2
    for i in range(first, stop):
        end_step[i] = -1
        terminated[i] = False
        truncated[i] = False
        buffers.bad[i] = False
        for r in range(N_DIST):
            D_prev[i, r] = D[i, r]
            D_prev2[i, r] = D[i, r]
        for j in range(agent.k_repeat):
            for r in range(N_DIST):
                D_prev2[i, r] = D_prev[i, r]
                D_prev[i, r] = D[i, r]
            _command(i, kind, res_scale, res, ref, R_pol, law, controller_u, law_scratch)
            if kind == _TORQUE:  # agents.residual.combine, with the environment's limits
                for c in range(N_INPUT):
                    u_sum[c] = U_pol[i, c] + res_scale[c] * res[i, c]
                input_to_action_row(u_sum, env_lim, act[0])
            else:
                input_to_action_row(U_pol[i], law.limits, act[0])
            for c in range(N_INPUT):
                act64[c] = np.float64(act[0, c])
            # The environment's step.
            if not action_to_input_into(act64, env_lim, A[i], U[i]):
                buffers.bad[i] = True
                break
            e = 0.0
            for c in range(N_INPUT):
                e += (A[i, c] - settings.hover_action[c]) ** 2
            buffers.effort[i] = e * settings.ctrl_dt
            if not env.invariant[i] and not env.fused[i]:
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
            step_rows(i, i + 1, settings, env, recorder, wind, obs, terms, buffers.effort, work, scratch)
            reward = terms[i, 0] + terms[i, 1] + terms[i, 2] + terms[i, 3]
            total[i] += reward - agent.penalty[i]
            buffers.returns[i] += reward
            buffers.lengths[i] += 1
            for c in range(4):
                buffers.term_sums[i, c] += terms[i, c]
            if env.reasons[i] != 0:
                terminated[i] = True
            elif settings.max_steps > 0 and env.ctrl_step[i] >= settings.max_steps:
                truncated[i] = True
            if terminated[i] or truncated[i]:
                end_step[i] = j
                break
            policy_observe_row(i, obs[i], False, state, observer, raw, observer_work)


@numba.njit(**_JIT)
def held_step_batch(agent, settings, env, recorder, wind, pol, buffers, obs, total):
    """One agent step (agent.k_repeat control steps) of N environments, in place.

    Args:
        agent: an `AgentStep`.
        settings, env, recorder, wind: the vector env's, as `kernels.vector_step.vector_step_batch`
            takes them, except that env.substep_winds is scratch and the unfused time-varying rows
            take their winds from buffers.block (steps sim_step + 1 ...).
        pol: the baseline's `baselines.kernels.policy.PolicyArrays` (`BaselinePolicy.kernel_arrays()`).
        buffers: a `HeldStepBuffers`, filled (residuals, returns, lengths, the flags, D_prev and
            D_prev2, summary).
        obs: (N, 36) float32, receives the observations; total: (N,), the agent's rewards, advanced.

    Each bundle may also come as the plain tuple of its members, as Python hands them
    (`uav_payload_env.kernels`).

    Returns:
        -1 when an action is not finite (nothing else is read or written: the caller raises), else
        0.
    """
    return _held_step(
        AgentStep(*agent),
        StepSettings(*settings),
        VectorState(*env),
        RecorderArrays(*recorder),
        FusedWindArrays(*wind),
        PolicyArrays(*pol),
        HeldStepBuffers(*buffers),
        obs,
        total,
    )


@numba.njit(parallel=True, **_JIT)
def _held_step(agent, settings, env, recorder, wind, pol, buffers, obs, total):
    """`held_step_batch` on its named tuples (the parallel loop takes them as arguments, as in
    `kernels.vector_step`)."""
    actions, res = agent.actions, buffers.residuals
    n = env.states.shape[0]
    for i in range(n):  # np.all(np.isfinite(actions)) first, so a bad action changes nothing
        for c in range(actions.shape[1]):
            if not math.isfinite(actions[i, c]):
                return -1
    for i in range(n):
        for c in range(actions.shape[1]):
            res[i, c] = min(max(actions[i, c], -1.0), 1.0)  # np.clip of a finite value
    n_chunks = min(n, BATCH_CHUNKS)
    for chunk in numba.prange(n_chunks):
        first, stop = chunk * n // n_chunks, (chunk + 1) * n // n_chunks
        _held_rows(first, stop, agent, settings, env, recorder, wind, pol, buffers, obs, total)
    n_bad, n_ended, last_end = 0, 0, -1
    for i in range(n):
        buffers.ended[i] = buffers.terminated[i] or buffers.truncated[i]
        n_bad += buffers.bad[i]
        if buffers.ended[i]:
            n_ended += 1
            last_end = max(last_end, buffers.end_step[i])
    buffers.summary[0], buffers.summary[1], buffers.summary[2] = n_bad, n_ended, last_end
    return 0
