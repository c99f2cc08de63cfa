"""The observer update of `baselines.batched` against its plain loop form, bit for bit.

`_observer_update_row` integrates Eqs. 17-18 with RK5 on 6-tuples (the stages in registers). Its
loop form below is the straightforward code: the stages in a (6, 6) array, each stage sum and
each product with F summed in index order from 0.0, the slope of the first-order hold divided
inside the sum. The tuple code promises the same operations in the same order, so the same bits:
equality of the outputs (z, the last state, the estimates) here, their signs of zero and NaN
included, not a tolerance. (The readable NumPy observer of tests/reference_controllers.py checks
the equations themselves, to 1e-12.)

What equality of the outputs cannot see: the sign of zero of a stage state. Each stage derivative
starts from forcing + forcing_rate t, and the forcing is a sum started from 0.0, never -0.0, so a
stage state's -0.0 or 0.0 gives the same derivative; dropping the 0.0 start of a stage sum, or
the z + h 0.0 of the first stage, changes no output, while swapping two terms of a sum, two
columns of F, or the slope's division for a product with 1 / dt fails here.
"""

import math

import numba
import numpy as np
import pytest
from kernel_adapters import observer_update_row_arrays as _observer_update_row

from baselines.kernels.control_law import clip as _clip
from uav_payload_env.integrators import DP5_A, DP5_B, DP5_C
from uav_payload_env.state import N_DIST, N_INPUT, N_STATE


@numba.njit
def _loop_update_row(i, dt_i, active_i, z, x_last, X_new, U, F, G_x, G_u, L, u_hover, sim_dt, max_estimate, a, b, c, D):
    stages, zs, forcing, forcing_rate = np.empty((6, N_DIST)), np.empty(N_DIST), np.empty(N_DIST), np.empty(N_DIST)
    if active_i:
        n_sub = max(1, round(dt_i / sim_dt))
        step = dt_i / n_sub
        for r in range(N_DIST):
            acc = 0.0
            rate = 0.0
            for j in range(N_STATE):
                acc += G_x[r, j] * x_last[i, j]
                rate += G_x[r, j] * ((X_new[i, j] - x_last[i, j]) / dt_i)
            for j in range(N_INPUT):
                acc += G_u[r, j] * (U[i, j] - u_hover[j])
            forcing[r] = acc
            forcing_rate[r] = rate
        for s in range(n_sub):
            t0 = s * step
            for stage in range(6):
                for r in range(N_DIST):
                    acc = 0.0
                    for j in range(stage):
                        acc += a[stage, j] * stages[j, r]
                    zs[r] = z[i, r] + step * acc
                t = t0 + c[stage] * step
                for r in range(N_DIST):
                    acc = forcing[r] + forcing_rate[r] * t
                    for j in range(N_DIST):
                        acc += F[r, j] * zs[j]
                    stages[stage, r] = acc
            for r in range(N_DIST):
                acc = 0.0
                for j in range(6):
                    acc += b[j] * stages[j, r]
                z[i, r] += step * acc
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
            d = _clip(D[i, r] if finite else 0.0, -max_estimate, max_estimate)
            D[i, r] = d
            acc = d
            for j in range(N_STATE):
                acc -= L[r, j] * x_last[i, j]
            z[i, r] = acc


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b))


@pytest.mark.parametrize("seed", range(4))
def test_observer_update_has_the_bits_of_its_loop_form(seed):
    rng = np.random.default_rng(seed)
    n = 3
    for trial in range(250):
        scale = 10.0 ** rng.integers(-3, 3)
        z = rng.normal(size=(n, N_DIST)) * scale
        x_last, X_new = rng.normal(size=(n, N_STATE)), rng.normal(size=(n, N_STATE))
        U = rng.normal(size=(n, N_INPUT))
        if trial % 25 == 0:
            X_new[1, 3] = np.nan  # a non-finite estimate: restarts from 0
        if trial % 31 == 0:
            X_new[2, 5] = np.inf
        if trial % 13 == 0:
            z[0, 2] = -0.0
        F = rng.normal(size=(N_DIST, N_DIST)) * 30.0
        G_x, G_u, L = (
            rng.normal(size=(N_DIST, N_STATE)),
            rng.normal(size=(N_DIST, N_INPUT)),
            rng.normal(size=(N_DIST, N_STATE)),
        )
        u_hover = rng.normal(size=N_INPUT)
        dt = (0.01, 0.02, 0.002, 0.0123)[trial % 4]  # 5, 10, 1 and 6 substeps of 2 ms
        max_estimate = (3.0, 1e9)[trial % 2]  # the clip active, and not
        results = []
        for update, scratch in (
            (_loop_update_row, ()),
            (_observer_update_row, (np.empty(N_DIST), np.empty(N_DIST), np.empty(N_STATE))),
        ):
            zz, xx, D = z.copy(), x_last.copy(), np.empty((n, N_DIST))
            for i in range(n):
                active = i != 2 or trial % 3 != 0
                update(i, dt, active, zz, xx, X_new, U, F, G_x, G_u, L, u_hover, 0.002, max_estimate, DP5_A, DP5_B,
                       DP5_C, D, *scratch)  # fmt: skip
            results.append((zz, xx, D))
        for got, want in zip(results[1], results[0], strict=True):
            assert _same_bits(got, want), (seed, trial)
