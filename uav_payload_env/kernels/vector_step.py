"""The native vector env's whole step in one compiled call, for its common case.

`vector_step_batch` does, for each of N environments, what `UAVPayloadVectorEnv.step` does in
NumPy on its general path, with the same arithmetic in the same order (so the same bits): the
wind held over the substeps or sampled (`wind.fused`), the RK5 integration, the reference and its
preview from the shared reference grid, observation, drag, termination and reward terms
(`env_step.post_step_into`), one sample of the episode metrics (`metrics.EpisodeRecorder.add`)
and the step's info arrays. The common case is every environment on the shared grid with the
preview inside it and none held; the environments that reset in this step are skipped. The vector
env checks the case and otherwise takes its general path; tests/test_vector_env.py checks both
paths against the single env.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from ..metrics import RecorderArrays
from ..wind.fused import FusedWindArrays, wind_scratch, wind_substeps_row
from .dynamics import BATCH_CHUNKS, WORK_SHAPE, integrate_substeps
from .env_step import action_to_input_into, post_step_into, preview_into
from .rate_loop import integrate_rates

__all__ = ["StepOutputs", "StepSettings", "VectorState", "step_rows", "vector_step_batch"]

_JIT = dict(cache=True, nogil=True, error_model="numpy")


class StepSettings(NamedTuple):
    """What every environment of a vector env step shares (`UAVPayloadVectorEnv.kernel_settings()`)."""

    limits: np.ndarray  # `ActuatorLimits.as_array()`
    sim_dt: float  # the RK5 step h [s]
    n_substeps: int  # RK5 steps per control step
    max_tilt: float  # [rad]
    max_swing: float  # [rad]
    grid: np.ndarray  # (K, 3, 3) the shared reference grid
    preview_steps: np.ndarray  # (n_preview,) int64
    ctrl_dt: float  # [s]
    hover_action: np.ndarray  # (4,)
    weights: np.ndarray  # (5,) `RewardWeights.as_array()`
    bounds: np.ndarray  # (N_BOUNDS,) termination bounds (`env_step.BOUND_*`)
    obs_scale: np.ndarray  # (36,) `observation.OBS_SCALE`
    max_steps: int  # the time limit in control steps (0: none)
    rate_loop: np.ndarray  # `EnvConfig.rate_loop_array`: (N_LOOP,) in the rates action mode, (0,) otherwise


class VectorState(NamedTuple):
    """The vector env's per-environment arrays that a step reads and advances, one row per
    environment (`UAVPayloadVectorEnv.kernel_arrays()`)."""

    states: np.ndarray  # (N, 16)
    inputs: np.ndarray  # (N, 4) the last inputs [N, N m]
    actions: np.ndarray  # (N, 4) the last clipped actions
    substep_winds: np.ndarray  # (N, n_substeps, 2, 3) the winds of the step's substeps [m/s]
    winds: np.ndarray  # (N, 2, 3) the wind at the UAV and the payload now [m/s]
    invariant: np.ndarray  # (N,) bool: the wind is the same at every substep
    fused: np.ndarray  # (N,) bool: the time-varying winds sampled in the compiled step
    params: np.ndarray  # (N, N_PARAMS) `UAVParams.as_array()` rows
    ctrl_step: np.ndarray  # (N,) int64
    sim_step: np.ndarray  # (N,) int64
    durations: np.ndarray  # (N,) mission durations [s]
    references: np.ndarray  # (N, 3, 3)
    disturbances: np.ndarray  # (N, 6) the drag (d_v, d_p) [N]
    reasons: np.ndarray  # (N,) int64 termination codes
    errors: np.ndarray  # (N,) position error norms [m]
    status: np.ndarray  # (N,) int8 of the integration


class StepOutputs(NamedTuple):
    """What a step returns, one row per environment (new arrays each step: the caller's)."""

    obs: np.ndarray  # (N, 36) float32
    terms: np.ndarray  # (N, 4) reward terms
    effort: np.ndarray  # (N,) control-effort increments ||a - a_hover||^2 ctrl_dt [s]
    time: np.ndarray  # (N,) [s]; this and the next six: copies of the state after the step
    state: np.ndarray  # (N, 16)
    reference: np.ndarray  # (N, 3, 3)
    disturbance: np.ndarray  # (N, 6)
    wind: np.ndarray  # (N, 2, 3)
    input: np.ndarray  # (N, 4)
    position_error: np.ndarray  # (N,)
    rewards: np.ndarray  # (N,) the sum of the reward terms, in order
    termination_code: np.ndarray  # (N,) int64
    terminated: np.ndarray  # (N,) bool
    truncated: np.ndarray  # (N,) bool


@numba.njit(**_JIT, inline="always")
def _maximum(a, b):
    """np.maximum for two floats (a NaN in either gives NaN)."""
    if a != a or b != b:
        return a + b
    return a if a >= b else b


@numba.njit(**_JIT)
def step_rows(first, stop, settings, env, recorder, wind, obs, terms, effort, work, scratch):
    """One control step of environments first..stop-1, in place (with env.inputs, env.actions
    and effort already set): settings a `StepSettings`, env a `VectorState`, recorder a
    `metrics.RecorderArrays` advanced by one sample, wind the `wind.fused.FusedWindArrays` of the
    fused rows (the other time-varying rows arrive with their substep winds filled); obs (N, 36)
    float32 and terms (N, 4) receive the observations and reward terms; work (`WORK_SHAPE`) and
    scratch (`wind.fused.WindScratch`) are scratch. One call per block of rows (the vector env's
    chunks; `agents.held_step` calls it for one row at a time): a call per row cost 1.1x the
    time at N = 1024. The bundles' arrays are read as env.states, not bound to names: a bound
    member costs an incref per call (`uav_payload_env.kernels`)."""
    n_substeps, ctrl_dt = settings.n_substeps, settings.ctrl_dt
    for i in range(first, stop):
        if env.invariant[i]:  # the same field at every substep
            for s in range(env.substep_winds.shape[1]):
                for p in range(2):
                    for c in range(3):
                        env.substep_winds[i, s, p, c] = env.winds[i, p, c]
        elif env.fused[i]:  # sampled here (`wind.fused`); the other rows arrive filled
            wind_substeps_row(i, env.sim_step[i], n_substeps, env.substep_winds, env.winds, wind, scratch)
        if settings.rate_loop.shape[0] == 0:
            env.status[i] = integrate_substeps(
                env.states[i],
                env.inputs[i],
                env.substep_winds[i],
                env.params[i],
                settings.sim_dt,
                n_substeps,
                work,
                env.states[i],
                settings.max_tilt,
                settings.max_swing,
            )
        else:  # the rates action mode: the loop sets the inputs at every RK5 step
            env.status[i] = integrate_rates(
                env.states[i],
                env.actions[i],
                settings.rate_loop,
                settings.limits,
                env.substep_winds[i],
                env.params[i],
                settings.sim_dt,
                n_substeps,
                work,
                env.states[i],
                settings.max_tilt,
                settings.max_swing,
                env.inputs[i],
            )
        env.sim_step[i] += n_substeps
        env.ctrl_step[i] += 1
        k = env.ctrl_step[i]
        for r in range(3):
            for c in range(3):
                env.references[i, r, c] = settings.grid[k, r, c]
        env.reasons[i], env.errors[i] = post_step_into(
            env.states[i],
            env.references[i],
            env.actions[i],
            settings.hover_action,
            env.winds[i],
            env.params[i],
            settings.weights,
            settings.bounds,
            env.status[i],
            settings.obs_scale,
            obs[i],
            env.disturbances[i],
            terms[i],
        )
        preview_into(obs[i], env.states[i], settings.grid, k, settings.preview_steps, k * ctrl_dt / env.durations[i])
        # One sample of the episode metrics (EpisodeRecorder.add, Eqs. 33-35).
        t = k * ctrl_dt
        dt = t - recorder.last_t[i]
        n_new = env.errors[i]
        n_old = recorder.last_norm[i]
        t0 = recorder.t0[i]
        recorder.sums[i, 0] += dt * (n_new + n_old) / 2.0
        recorder.sums[i, 1] += dt * (n_new * n_new + n_old * n_old) / 2.0  # numpy squares by multiplying
        recorder.sums[i, 2] += dt * ((t - t0) * n_new + (recorder.last_t[i] - t0) * n_old) / 2.0
        recorder.last_t[i] = t
        recorder.last_norm[i] = n_new
        recorder.max_norm[i] = _maximum(recorder.max_norm[i], n_new)
        swing = _maximum(abs(env.states[i, 6]), abs(env.states[i, 7]))
        recorder.max_swing[i] = _maximum(recorder.max_swing[i], swing)
        recorder.effort[i] += effort[i]
        recorder.count[i] += 1


@numba.njit(**_JIT)
def _step_chunk(first, stop, actions, skip, settings, env, recorder, wind, out):
    """`vector_step_batch` for rows first..stop-1 (one thread's block)."""
    work = np.empty(WORK_SHAPE)
    scratch = wind_scratch(settings.n_substeps)
    A, U = env.actions, env.inputs
    for i in range(first, stop):
        if skip[i]:
            continue
        # As the general path: np.clip, actuators.action_to_input, the effort's sum in order.
        action_to_input_into(actions[i], settings.limits, A[i], U[i])
        e = 0.0
        for c in range(4):
            e += (A[i, c] - settings.hover_action[c]) ** 2
        out.effort[i] = e * settings.ctrl_dt
    start = first
    for i in range(first, stop + 1):  # step_rows on each run of rows not skipped
        if i < stop and not skip[i]:
            continue
        if start < i:
            step_rows(start, i, settings, env, recorder, wind, out.obs, out.terms, out.effort, work, scratch)
        start = i + 1
    X, R, winds, terms = env.states, env.references, env.winds, out.terms
    for i in range(first, stop):  # the infos, as the general path copies them
        out.time[i] = env.ctrl_step[i] * settings.ctrl_dt
        for c in range(X.shape[1]):
            out.state[i, c] = X[i, c]
        for r in range(3):
            for c in range(3):
                out.reference[i, r, c] = R[i, r, c]
        for c in range(env.disturbances.shape[1]):
            out.disturbance[i, c] = env.disturbances[i, c]
        for p in range(2):
            for c in range(3):
                out.wind[i, p, c] = winds[i, p, c]
        for c in range(U.shape[1]):
            out.input[i, c] = U[i, c]
        out.position_error[i] = env.errors[i]
        if skip[i]:
            for c in range(terms.shape[1]):
                terms[i, c] = 0.0
            out.rewards[i] = 0.0
            out.termination_code[i] = 0
            out.terminated[i] = False
            out.truncated[i] = False
            continue
        out.rewards[i] = terms[i, 0] + terms[i, 1] + terms[i, 2] + terms[i, 3]  # np.sum's order
        out.termination_code[i] = env.reasons[i]
        out.terminated[i] = env.reasons[i] != 0
        out.truncated[i] = not out.terminated[i] and settings.max_steps > 0 and env.ctrl_step[i] >= settings.max_steps


@numba.njit(**_JIT)
def vector_step_batch(actions, skip, settings, env, recorder, wind, out):
    """One control step of N environments on the shared reference grid, in place, but for the
    `skip` rows (the environments the vector env resets after this step).

    Args:
        actions: (N, 4) the finite actions; skip: (N,) bool, the rows left as they are (their
            action ignored, no sample recorded), with reward terms 0, reward 0, code 0, neither
            terminated nor truncated, and the infos of their current arrays.
        settings: a `StepSettings`, with ctrl_step + 1 + max(preview_steps) < K (the grid's
            length) for every row.
        env: a `VectorState`, advanced; inputs and actions receive the inputs [N, N m] and the
            clipped actions, the invariant rows get `winds` at every substep, the fused rows are
            sampled here, the other time-varying rows hold their substep winds on entry (and
            their `winds` already advanced).
        recorder: the `metrics.RecorderArrays` of the episode metrics, advanced by one sample.
        wind: the `wind.fused.FusedWindArrays` of the fused rows.
        out: a `StepOutputs`, filled.

    Each bundle may also come as the plain tuple of its members, as Python hands them (the
    dispatcher types a named tuple by its field names at every call: `uav_payload_env.kernels`).
    """
    settings, env, recorder = StepSettings(*settings), VectorState(*env), RecorderArrays(*recorder)
    wind, out = FusedWindArrays(*wind), StepOutputs(*out)
    if env.states.shape[0] == 1:  # no thread launch (as `dynamics.step_batch`)
        _step_chunk(0, 1, actions, skip, settings, env, recorder, wind, out)
    else:
        _vector_step(actions, skip, settings, env, recorder, wind, out)


@numba.njit(parallel=True, **_JIT)
def _vector_step(actions, skip, settings, env, recorder, wind, out):
    """`vector_step_batch` on its named tuples, one block of rows per thread (the parallel loop
    takes its named tuples as arguments: numba's parfors do not find a named tuple's class when it
    is built in the same function)."""
    n = env.states.shape[0]
    n_chunks = min(n, BATCH_CHUNKS)
    for chunk in numba.prange(n_chunks):
        first, stop = chunk * n // n_chunks, (chunk + 1) * n // n_chunks
        _step_chunk(first, stop, actions, skip, settings, env, recorder, wind, out)
