"""What two changes of the numerics (not bit for bit) would buy the agent step, timed in one
process against the shipped kernels, in turns.

    python tools/numerics_variants.py [--rounds 7] [--calls 400]   # about 20 s; one numba thread

Issue 15's PPO target (train.py's default configuration at 0.8 of PPO's speed on a trivial env)
needs the compiled agent step about a third cheaper (`tools/ppo_budget.py`). No change that keeps
the bits closes that (README "Speed"); these are the two cheaper numerics that leave the
mathematics as it is and change results at round-off only:

1. Plant: the sines and cosines of the five angles at the RK5 stages 2-6 from those at the step's
   start by the angle-addition formulas, with Taylor series of sin d and 1 - cos d (|d| < 0.05 rad,
   truncation below 1e-19; else libm), instead of five `sincos` per stage. Timed: `step_batch`
   (16 envs x 25 RK5 steps, the physics of one agent step) and the variant, and the variant
   without the guard (the series for any increment: wrong for fast rotations, a bound only).
2. Observer: its RK5 over the n_sub = 5 substeps of a control step is affine in (z, forcing,
   forcing rate) for a linear observer, z_T = A z + B f + C f_rate, so the same map (to round-off)
   is three 6 x 6 products with A, B, C computed once by the RK5 itself on unit vectors. Timed:
   `baselines.batched._observer_update_rows` on 16 rows, 5 times (one agent step's updates), and
   the variant.

Each round times both kernels of a pair in blocks of `calls`, alternating; printed per pair: the
median over the rounds of ms per agent step, their ratio (median of the rounds' ratios), and the
largest difference of the results (relative to the largest entry).
"""

from __future__ import annotations

import argparse
import math
import time

import numba
import numpy as np

from baselines.batched import BatchedObserver, _observer_rk5, _observer_update_rows
from uav_payload_env.integrators import DP5_A, DP5_B, DP5_C
from uav_payload_env.kernels.dynamics import (
    WORK_SHAPE,
    _accelerations_trig,
    _drag_trig,
    _state_derivative,
    _substep_status,
    step_batch,
)
from uav_payload_env.params import UAVParams
from uav_payload_env.state import N_DIST, N_INPUT, N_Q, N_STATE

_JIT = dict(cache=False, nogil=True, error_model="numpy")
_NEAR = 0.05  # rad: the largest stage increment of an angle taken by the series


@numba.njit(**_JIT, inline="always")
def _sin_cos_near(s0, c0, d):
    d2 = d * d
    sd = d * (
        1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0) * (1.0 - d2 * (1.0 / 42.0) * (1.0 - d2 * (1.0 / 72.0))))
    )
    cd = d2 * 0.5 * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0) * (1.0 - d2 * (1.0 / 56.0))))  # 1 - cos d
    return s0 * (1.0 - cd) + c0 * sd, c0 * (1.0 - cd) - s0 * sd


@numba.njit(**_JIT, inline="always")
def _derivative_near(xs, x, trig, u, wind_uav, wind_payload, p, drag, k, guard):
    near = True
    if guard:  # a compile-time constant in each variant
        for a in range(3, 8):
            near = near and abs(xs[a] - x[a]) < _NEAR
    if near:
        sf, cf = _sin_cos_near(trig[0], trig[1], xs[3] - x[3])
        st, ct = _sin_cos_near(trig[2], trig[3], xs[4] - x[4])
        sp, cp = _sin_cos_near(trig[4], trig[5], xs[5] - x[5])
        sa, ca = _sin_cos_near(trig[6], trig[7], xs[6] - x[6])
        sb, cb = _sin_cos_near(trig[8], trig[9], xs[7] - x[7])
    else:
        sf, cf, st, ct = math.sin(xs[3]), math.cos(xs[3]), math.sin(xs[4]), math.cos(xs[4])
        sp, cp, sa, ca = math.sin(xs[5]), math.cos(xs[5]), math.sin(xs[6]), math.cos(xs[6])
        sb, cb = math.sin(xs[7]), math.cos(xs[7])
    qd = xs[N_Q:]
    _drag_trig(qd, wind_uav, wind_payload, p, sa, ca, sb, cb, drag)
    for j in range(N_Q):
        k[j] = xs[N_Q + j]
    _accelerations_trig(qd, u, drag, p, sf, cf, st, ct, sp, cp, sa, ca, sb, cb, k, N_Q)


def _plant_variant(guard: bool):
    """`step_batch` (one thread, no bounds) with the stage trigonometry of item 1; guard=False
    takes the series for any increment (wrong for fast rotations: a bound on the saving only)."""

    @numba.njit(**_JIT)
    def step_batch_near(X, U, W, P, h, n_substeps, out, status):
        work = np.empty(WORK_SHAPE)
        trig = np.empty(10)
        cand = np.empty(N_STATE)
        for i in range(X.shape[0]):
            x = out[i]
            x[:] = X[i]
            status[i] = 0
            for s in range(n_substeps):
                for a in range(5):
                    trig[2 * a], trig[2 * a + 1] = math.sin(x[3 + a]), math.cos(x[3 + a])
                _state_derivative(x, U[i], W[i, s, 0], W[i, s, 1], P[i], work[7], work[0])
                for st in range(1, 6):
                    for j in range(N_STATE):
                        acc = 0.0
                        for q in range(st):
                            acc += DP5_A[st, q] * work[q, j]
                        work[6, j] = x[j] + h * acc
                    _derivative_near(work[6], x, trig, U[i], W[i, s, 0], W[i, s, 1], P[i], work[7], work[st], guard)
                for j in range(N_STATE):
                    acc = 0.0
                    for q in range(6):
                        acc += DP5_B[q] * work[q, j]
                    cand[j] = x[j] + h * acc
                status[i] = _substep_status(cand, math.inf, math.inf)
                if status[i] != 0:
                    break
                x[:] = cand

    return step_batch_near


def _propagator(F: np.ndarray, n_sub: int, step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) with the RK5 over n_sub steps of `step` = A z + B forcing + C forcing_rate."""
    maps = []
    for which in range(3):
        M = np.empty((N_DIST, N_DIST))
        for j in range(N_DIST):
            unit = tuple(1.0 if r == j else 0.0 for r in range(N_DIST))
            zero = (0.0,) * N_DIST
            z, f, r = (unit if which == 0 else zero), (unit if which == 1 else zero), (unit if which == 2 else zero)
            for s in range(n_sub):
                z = _observer_rk5(z, F, f, r, DP5_A, DP5_B, DP5_C, s * step, step)
            M[:, j] = z
        maps.append(M)
    return maps[0], maps[1], maps[2]


@numba.njit(**_JIT)
def observer_rows_exact(z, x_last, X_new, U, dt, G_x, G_u, L, u_hover, A, B, C, D):
    """`_observer_update_rows` for active rows of one control step, with item 2's propagator (the
    estimate's clip and the non-finite restart as there)."""
    forcing = np.empty(N_DIST)
    rate = np.empty(N_DIST)
    slope = np.empty(N_STATE)
    zn = np.empty(N_DIST)
    for i in range(z.shape[0]):
        for j in range(N_STATE):
            slope[j] = (X_new[i, j] - x_last[i, j]) / dt[i]
        for r in range(N_DIST):
            acc = 0.0
            acc_rate = 0.0
            for j in range(N_STATE):
                acc += G_x[r, j] * x_last[i, j]
                acc_rate += G_x[r, j] * slope[j]
            for j in range(N_INPUT):
                acc += G_u[r, j] * (U[i, j] - u_hover[j])
            forcing[r] = acc
            rate[r] = acc_rate
        for r in range(N_DIST):
            acc = 0.0
            for j in range(N_DIST):
                acc += A[r, j] * z[i, j] + B[r, j] * forcing[j] + C[r, j] * rate[j]
            zn[r] = acc
        for j in range(N_STATE):
            x_last[i, j] = X_new[i, j]
        for r in range(N_DIST):
            acc = zn[r]
            for j in range(N_STATE):
                acc += L[r, j] * x_last[i, j]
            d = min(max(acc, -100.0), 100.0) if math.isfinite(acc) else 0.0
            D[i, r] = d
            for j in range(N_STATE):
                d -= L[r, j] * x_last[i, j]
            z[i, r] = d


def _turns(pair, rounds: int, calls: int) -> tuple[float, float, float]:
    """Median ms per call of each of the two callables (blocks of `calls`, in turns) and the
    median ratio second / first over the rounds."""
    times = [[], []]
    for _ in range(rounds):
        for which in (0, 1):
            start = time.perf_counter()
            for _ in range(calls):
                pair[which]()
            times[which].append((time.perf_counter() - start) / calls * 1e3)
    a, b = np.array(times[0]), np.array(times[1])
    return float(np.median(a)), float(np.median(b)), float(np.median(b / a))


def main() -> None:
    cli = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    cli.add_argument("--rounds", type=int, default=7)
    cli.add_argument("--calls", type=int, default=400)
    opts = cli.parse_args()
    numba.set_num_threads(1)
    rng = np.random.default_rng(0)
    n, substeps, h = 16, 25, 0.002
    params = UAVParams()
    X = np.zeros((n, N_STATE))
    X[:, 3:8] = rng.normal(0.0, 0.2, (n, 5))  # tilted and swinging, turning at up to a few rad/s
    X[:, 11:16] = rng.normal(0.0, 1.0, (n, 5))
    U = np.tile([params.hover_thrust, 0.05, -0.05, 0.01], (n, 1))
    W = rng.normal(0.0, 3.0, (n, substeps, 2, 3))
    P = np.tile(params.as_array(), (n, 1))
    out_a, out_b = np.empty_like(X), np.empty_like(X)
    status = np.empty(n, dtype=np.int8)

    def plant_shipped():
        step_batch(X, U, W, P, h, substeps, out_a, status)

    guarded, unguarded = _plant_variant(True), _plant_variant(False)

    def plant_near():
        guarded(X, U, W, P, h, substeps, out_b, status)

    def plant_unguarded():
        unguarded(X, U, W, P, h, substeps, out_b, status)

    plant_shipped(), plant_unguarded()
    unguarded_diff = float(np.max(np.abs(out_a - out_b)) / np.max(np.abs(out_a)))
    plant_near()
    plant_diff = float(np.max(np.abs(out_a - out_b)) / np.max(np.abs(out_a)))

    obs = BatchedObserver(n)
    X_new = X * 0.01
    Ua = np.tile(obs.u_hover, (n, 1)) + rng.normal(0.0, 0.1, (n, 4))
    dt = np.full(n, 0.01)
    active = np.ones(n, dtype=bool)
    A, B, C = _propagator(obs.F, 5, 0.002)
    state_a = [rng.normal(0.0, 1.0, (n, N_DIST)), np.zeros((n, N_STATE))]
    state_b = [state_a[0].copy(), state_a[1].copy()]
    D_a, D_b = np.empty((n, N_DIST)), np.empty((n, N_DIST))

    def observer_shipped():
        z, x_last = state_a[0].copy(), state_a[1].copy()
        for _ in range(5):
            _observer_update_rows(z, x_last, X_new, Ua, dt, active, obs.F, obs.G_x, obs.G_u, obs.L, obs.u_hover,
                                  obs.sim_dt, obs.max_estimate, DP5_A, DP5_B, DP5_C, D_a, 0, n)  # fmt: skip

    def observer_exact():
        z, x_last = state_b[0].copy(), state_b[1].copy()
        for _ in range(5):
            observer_rows_exact(z, x_last, X_new, Ua, dt, obs.G_x, obs.G_u, obs.L, obs.u_hover, A, B, C, D_b)

    observer_shipped(), observer_exact()
    obs_diff = float(np.max(np.abs(D_a - D_b)) / np.max(np.abs(D_a)))

    print(f"one numba thread; medians of {opts.rounds} rounds of {opts.calls} calls each, in turns")
    for label, pair, diff in (
        ("plant, 16 envs x 25 RK5 steps: sincos / angle addition", (plant_shipped, plant_near), plant_diff),
        ("  the same without the guard (a bound only)", (plant_shipped, plant_unguarded), unguarded_diff),
        ("observer, 16 rows x 5 updates: RK5 / exact propagator", (observer_shipped, observer_exact), obs_diff),
    ):
        a, b, ratio = _turns(pair, opts.rounds, opts.calls)
        print(f"  {label:58s} {a:.3f} / {b:.3f} ms  (variant / shipped {ratio:.2f}; saves {a - b:+.3f} ms;"
              f" results differ by {diff:.1e} of the largest)")  # fmt: skip


if __name__ == "__main__":
    main()
