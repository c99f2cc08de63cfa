"""The native vector env's whole step in one compiled call, for its common case.

`vector_step_batch` does, for each of N environments, what `UAVPayloadVectorEnv.step` does in
NumPy on its general path, with the same arithmetic in the same order (so the same bits): the
wind held over the substeps (time-invariant winds) or taken from the sampled block, the RK5
integration (`dynamics._integrate`, as `step_batch`), the reference and its preview from the
shared reference grid, observation, drag, termination and reward terms (`env_step.post_step_into`),
and one sample of the episode metrics (the arithmetic of `metrics.EpisodeRecorder.add`).

The common case is every environment on the shared grid with the preview inside it and none
held (`step(..., active=...)`); the environments that reset in this step are skipped (`skip`:
the vector env resets them after the call). The time-varying winds whose structure
`wind.fused` knows are sampled here too, and the step's info arrays are filled. The vector env
checks the case and otherwise takes its general path; tests/test_vector_env.py checks both paths
against the single env.
"""

from __future__ import annotations

import numba
import numpy as np

from ..wind.fused import wind_substeps_row
from .dynamics import _BATCH_CHUNKS, WORK_SHAPE, _integrate
from .env_step import action_to_input_into, post_step_into, preview_into

__all__ = ["step_rows", "vector_step_batch"]

_JIT = dict(cache=True, nogil=True, error_model="numpy")


@numba.njit(**_JIT, inline="always")
def _maximum(a, b):
    """np.maximum for two floats (a NaN in either gives NaN)."""
    if a != a or b != b:
        return a + b
    return a if a >= b else b


@numba.njit(**_JIT)
def step_rows(
    first, stop, X, U, A, W, winds, invariant, P, h, n_substeps, max_tilt, max_swing, work, ctrl_step, sim_step,
    grid, preview_steps, ctrl_dt, durations, R, hover_action, weights, bounds, scale, OBS, DIST, TERMS, reasons,
    errors, status, effort, t0, last_t, last_norm, count, sums, max_norm, max_swing_rec, effort_sum,
    fused, order, steady, g_amp, g_on, g_dur, g_dir, g_dt, d_state, Phi, noise_factor, C, d_mean, noise, cursor,
    part, new, total,
):  # fmt: skip
    """One control step of environments first..stop-1 (rows of the arrays of `vector_step_batch`,
    with U, A and effort already set), in place; work is a `WORK_SHAPE` scratch, and so are part
    (1, n_substeps, 3), new (5,) and total (n_substeps, 3). One call per block of rows (the vector env's chunks;
    `agents.held_step` calls it for one row at a time): a call per row cost 1.1x the time at
    N = 1024."""
    for i in range(first, stop):
        if invariant[i]:  # the same field at every substep
            for s in range(W.shape[1]):
                for p in range(2):
                    for c in range(3):
                        W[i, s, p, c] = winds[i, p, c]
        elif fused[i]:  # sampled here (`wind.fused`); the other rows arrive filled
            wind_substeps_row(i, sim_step[i], n_substeps, W, winds, order, steady, g_amp, g_on, g_dur, g_dir, g_dt,
                              d_state, Phi, noise_factor, C, d_mean, noise, cursor, part, new, total)  # fmt: skip
        status[i] = _integrate(X[i], U[i], W[i], P[i], h, n_substeps, work, X[i], max_tilt, max_swing)
        sim_step[i] += n_substeps
        ctrl_step[i] += 1
        k = ctrl_step[i]
        for r in range(3):
            for c in range(3):
                R[i, r, c] = grid[k, r, c]
        reasons[i], errors[i] = post_step_into(
            X[i], R[i], A[i], hover_action, winds[i], P[i], weights, bounds, status[i], scale, OBS[i], DIST[i], TERMS[i]
        )
        preview_into(OBS[i], X[i], grid, k, preview_steps, k * ctrl_dt / durations[i])
        # One sample of the episode metrics (EpisodeRecorder.add, Eqs. 33-35).
        t = k * ctrl_dt
        dt = t - last_t[i]
        n_new = errors[i]
        n_old = last_norm[i]
        sums[i, 0] += dt * (n_new + n_old) / 2.0
        sums[i, 1] += dt * (n_new * n_new + n_old * n_old) / 2.0  # numpy squares by multiplying
        sums[i, 2] += dt * ((t - t0[i]) * n_new + (last_t[i] - t0[i]) * n_old) / 2.0
        last_t[i] = t
        last_norm[i] = n_new
        max_norm[i] = _maximum(max_norm[i], n_new)
        swing = _maximum(abs(X[i, 6]), abs(X[i, 7]))
        max_swing_rec[i] = _maximum(max_swing_rec[i], swing)
        effort_sum[i] += effort[i]
        count[i] += 1


@numba.njit(parallel=True, **_JIT)
def vector_step_batch(
    actions, lim, X, U, A, W, winds, invariant, P, h, n_substeps, max_tilt, max_swing, ctrl_step, sim_step, grid, preview_steps,
    ctrl_dt, durations, R, hover_action, weights, bounds, scale, OBS, DIST, TERMS, reasons, errors, status, effort,
    t0, last_t, last_norm, count, sums, max_norm, max_swing_rec, effort_sum, skip,
    fused, order, steady, g_amp, g_on, g_dur, g_dir, g_dt, d_state, Phi, noise_factor, C, d_mean, noise, cursor,
    max_steps, time_out, state_out, ref_out, dist_out, wind_out, input_out, error_out, reward_out, code_out,
    terminated, truncated,
):  # fmt: skip
    """One control step of N environments on the shared reference grid, in place, but for the
    `skip` rows (the environments the vector env resets after this step).

    Args:
        actions (N, 4) the finite actions; lim `ActuatorLimits.as_array()`.
        X (N, 16) states, updated; U (N, 4) receives the inputs [N, N m] and A (N, 4) the clipped
        actions (the new last actions); W (N, n_substeps, 2, 3) the substep winds: the rows that are not
        `invariant` hold theirs on entry, the invariant rows get `winds` at every substep;
        winds (N, 2, 3) the wind at the UAV and the payload after the step (the time-varying
        rows: already advanced); invariant (N,) bool; P (N, 9) parameters; h [s], n_substeps; max_tilt, max_swing [rad];
        ctrl_step, sim_step (N,) int64, advanced; grid (K, 3, 3) the shared reference grid, with
        ctrl_step + 1 + max(preview_steps) < K for every row; preview_steps (n_preview,) int64;
        ctrl_dt [s]; durations (N,) [s].
        Outputs as `post_step_batch`: R (N, 3, 3) references, OBS (N, 36) float32 (all
        entries), DIST (N, 6), TERMS (N, 4), reasons (N,) int64, errors (N,); status (N,) int8
        of the integration.
        effort (N,) receives the control-effort increments ||a - a_hover||^2 ctrl_dt [s]; the
        `EpisodeRecorder` arrays t0, last_t, last_norm, count, sums (N, 3), max_norm,
        max_swing, effort, advanced by one sample.
        skip (N,) bool: rows left as they are (their action ignored, no sample recorded), with
        reward terms 0, reward 0, code 0, neither terminated nor truncated, and the infos of
        their current arrays; the caller resets them.
        fused (N,) bool: the time-varying rows whose wind is sampled here, from the arrays of
        `wind.fused.FusedWind.arrays()` (order ... cursor); the other time-varying rows hold
        theirs in W on entry.
        max_steps: the time limit in control steps (0: none). The step's infos, each (N,):
        time_out [s], state_out (N, 16), ref_out (N, 3, 3), dist_out (N, 6), wind_out (N, 2, 3),
        input_out (N, 4), error_out (copies of the arrays above after the step),
        reward_out (the sum of the reward terms, in order), code_out (the reason codes),
        terminated and truncated (bool).
    """
    n = X.shape[0]
    n_chunks = min(n, _BATCH_CHUNKS)
    for chunk in numba.prange(n_chunks):
        work = np.empty(WORK_SHAPE)
        part, new, total = np.empty((1, n_substeps, 3)), np.empty(5), np.empty((n_substeps, 3))
        first, stop = chunk * n // n_chunks, (chunk + 1) * n // n_chunks
        for i in range(first, stop):
            if skip[i]:
                continue
            # As the general path: np.clip, actuators.action_to_input, the effort's sum in order.
            action_to_input_into(actions[i], lim, A[i], U[i])
            e = 0.0
            for c in range(4):
                e += (A[i, c] - hover_action[c]) ** 2
            effort[i] = e * ctrl_dt
        start = first
        for i in range(first, stop + 1):  # step_rows on each run of rows not skipped
            if i < stop and not skip[i]:
                continue
            if start < i:
                step_rows(
                    start, i, X, U, A, W, winds, invariant, P, h, n_substeps, max_tilt, max_swing, work, ctrl_step,
                    sim_step, grid, preview_steps, ctrl_dt, durations, R, hover_action, weights, bounds, scale, OBS,
                    DIST, TERMS, reasons, errors, status, effort, t0, last_t, last_norm, count, sums, max_norm,
                    max_swing_rec, effort_sum, fused, order, steady, g_amp, g_on, g_dur, g_dir, g_dt, d_state, Phi,
                    noise_factor, C, d_mean, noise, cursor, part, new, total,
                )  # fmt: skip
            start = i + 1
        for i in range(first, stop):  # the infos, as the general path copies them
            time_out[i] = ctrl_step[i] * ctrl_dt
            for c in range(X.shape[1]):
                state_out[i, c] = X[i, c]
            for r in range(3):
                for c in range(3):
                    ref_out[i, r, c] = R[i, r, c]
            for c in range(DIST.shape[1]):
                dist_out[i, c] = DIST[i, c]
            for p in range(2):
                for c in range(3):
                    wind_out[i, p, c] = winds[i, p, c]
            for c in range(U.shape[1]):
                input_out[i, c] = U[i, c]
            error_out[i] = errors[i]
            if skip[i]:
                for c in range(TERMS.shape[1]):
                    TERMS[i, c] = 0.0
                reward_out[i] = 0.0
                code_out[i] = 0
                terminated[i] = False
                truncated[i] = False
                continue
            reward_out[i] = TERMS[i, 0] + TERMS[i, 1] + TERMS[i, 2] + TERMS[i, 3]  # np.sum's order
            code_out[i] = reasons[i]
            terminated[i] = reasons[i] != 0
            truncated[i] = not terminated[i] and max_steps > 0 and ctrl_step[i] >= max_steps
