"""The disturbance observer of Eqs. 17-18 compiled, row by row (described in `baselines.observer`).

Between two samples the state is held to first order and the observer state is integrated with
Dormand-Prince RK5 on 6-tuples, the stages in registers (tests/test_observer_bits.py checks the
bits against the plain loop form).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from uav_payload_env.state import N_DIST, N_INPUT, N_STATE

from .control_law import clip

__all__ = [
    "ObserverArrays",
    "ObserverScratch",
    "observer_estimates",
    "observer_reset_row",
    "observer_scratch",
    "observer_update_kernel",
    "observer_update_row",
    "observer_update_rows",
]


class ObserverArrays(NamedTuple):
    """N observers' state and model, as `BatchedObserver.kernel_arrays()` gives them."""

    z: np.ndarray  # (N, 6) internal states, updated
    x_last: np.ndarray  # (N, 16) last state samples, updated
    F: np.ndarray  # (6, 6) z_dot = F z + G_x x + G_u (u - u*) (Eq. 17 regrouped)
    G_x: np.ndarray  # (6, 16)
    G_u: np.ndarray  # (6, 4)
    L: np.ndarray  # (6, 16) observer gain: d_hat = z + L x (Eq. 18)
    u_hover: np.ndarray  # (4,) u* [N, N m]
    sim_dt: float  # integration step [s]
    max_estimate: float  # bound on |d_hat| per component [N]
    dp5_a: np.ndarray  # (6, 5) the Dormand-Prince tableau (`integrators.DP5_A`, _B, _C)
    dp5_b: np.ndarray  # (6,)
    dp5_c: np.ndarray  # (6,)


class ObserverScratch(NamedTuple):
    """Scratch arrays of `observer_update_row` (`observer_scratch`)."""

    forcing: np.ndarray  # (6,) G_x x_old + G_u (u - u*)
    forcing_rate: np.ndarray  # (6,) G_x slope
    slope: np.ndarray  # (16,) the first-order hold's slope


@numba.njit(cache=True, nogil=True)
def observer_scratch():
    """A new `ObserverScratch`."""
    return ObserverScratch(np.empty(N_DIST), np.empty(N_DIST), np.empty(N_STATE))


_ZERO6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@numba.njit(cache=True, nogil=True, inline="always")
def _axpy6(y, a, x):
    """y + a x for 6-tuples y and x and a scalar a, entry by entry: one product and one sum per
    entry, as a loop's `acc += a * x[r]`."""
    return (y[0] + a * x[0], y[1] + a * x[1], y[2] + a * x[2], y[3] + a * x[3], y[4] + a * x[4], y[5] + a * x[5])


@numba.njit(cache=True, nogil=True, inline="always")
def _column6(y, F, j, x):
    """y + F[:, j] x for a 6-tuple y, column j of the 6 x 6 array F and a scalar x."""
    return (
        y[0] + F[0, j] * x, y[1] + F[1, j] * x, y[2] + F[2, j] * x,
        y[3] + F[3, j] * x, y[4] + F[4, j] * x, y[5] + F[5, j] * x,
    )  # fmt: skip


@numba.njit(cache=True, nogil=True, inline="always")
def _observer_rate(zs, F, forcing, forcing_rate, t):
    """dz/dt = F zs + forcing + forcing_rate t (6-tuples), each entry summed as
    `acc = forcing[r] + forcing_rate[r] t; acc += F[r, j] zs[j]` for j = 0..5."""
    acc = (
        forcing[0] + forcing_rate[0] * t, forcing[1] + forcing_rate[1] * t, forcing[2] + forcing_rate[2] * t,
        forcing[3] + forcing_rate[3] * t, forcing[4] + forcing_rate[4] * t, forcing[5] + forcing_rate[5] * t,
    )  # fmt: skip
    acc = _column6(acc, F, 0, zs[0])
    acc = _column6(acc, F, 1, zs[1])
    acc = _column6(acc, F, 2, zs[2])
    acc = _column6(acc, F, 3, zs[3])
    acc = _column6(acc, F, 4, zs[4])
    return _column6(acc, F, 5, zs[5])


@numba.njit(cache=True, nogil=True, inline="always")
def _observer_rk5(z, F, forcing, forcing_rate, a, b, c, t0, h):
    """One Dormand-Prince RK5 step of h [s] from z at t0 (`integrators.rk5_step`'s sums in its
    order, every sum started from 0.0), on 6-tuples: the stages stay in registers (the loops over
    (6, 6) scratch arrays they replace were slower, for loads and stores LLVM could not prove
    independent), with the same bits (tests/test_observer_bits.py)."""
    k0 = _observer_rate(_axpy6(z, h, _ZERO6), F, forcing, forcing_rate, t0 + c[0] * h)
    s1 = _axpy6(_ZERO6, a[1, 0], k0)
    k1 = _observer_rate(_axpy6(z, h, s1), F, forcing, forcing_rate, t0 + c[1] * h)
    s2 = _axpy6(_axpy6(_ZERO6, a[2, 0], k0), a[2, 1], k1)
    k2 = _observer_rate(_axpy6(z, h, s2), F, forcing, forcing_rate, t0 + c[2] * h)
    s3 = _axpy6(_ZERO6, a[3, 0], k0)
    s3 = _axpy6(_axpy6(s3, a[3, 1], k1), a[3, 2], k2)
    k3 = _observer_rate(_axpy6(z, h, s3), F, forcing, forcing_rate, t0 + c[3] * h)
    s4 = _axpy6(_axpy6(_ZERO6, a[4, 0], k0), a[4, 1], k1)
    s4 = _axpy6(_axpy6(s4, a[4, 2], k2), a[4, 3], k3)
    k4 = _observer_rate(_axpy6(z, h, s4), F, forcing, forcing_rate, t0 + c[4] * h)
    s5 = _axpy6(_axpy6(_ZERO6, a[5, 0], k0), a[5, 1], k1)
    s5 = _axpy6(_axpy6(_axpy6(s5, a[5, 2], k2), a[5, 3], k3), a[5, 4], k4)
    k5 = _observer_rate(_axpy6(z, h, s5), F, forcing, forcing_rate, t0 + c[5] * h)
    acc = _axpy6(_axpy6(_axpy6(_ZERO6, b[0], k0), b[1], k1), b[2], k2)
    acc = _axpy6(_axpy6(_axpy6(acc, b[3], k3), b[4], k4), b[5], k5)
    return _axpy6(z, h, acc)


@numba.njit(cache=True, nogil=True, inline="always")
def _row6(a, i):
    """Row i of the (N, 6) array a as a 6-tuple."""
    return (a[i, 0], a[i, 1], a[i, 2], a[i, 3], a[i, 4], a[i, 5])


@numba.njit(cache=True, nogil=True, inline="always")
def _set_row6(a, i, values):
    """Row i of the (N, 6) array a set to the 6-tuple values."""
    a[i, 0], a[i, 1], a[i, 2], a[i, 3], a[i, 4], a[i, 5] = values


@numba.njit(cache=True, nogil=True)
def observer_update_row(i, dt_i, active_i, observer, X_new, U, D, scratch):
    """The observer update of row i (Eqs. 17-18 over one sample period dt_i [s]) if active_i; D[i]
    gets the row's estimate either way.

    observer: an `ObserverArrays`, its z and x_last rows updated when active_i; X_new (N, 16) the
    new samples, U (N, 4) the inputs held since the last ones, D (N, 6) the estimates [N]; scratch
    an `ObserverScratch`. Between the samples the state is x_old + slope t (first-order hold), so
    G_x x(t) = G_x x_old + (G_x slope) t. (The observer's arrays are read as observer.z, not bound
    to names: a bound member costs an incref per call, `uav_payload_env.kernels`.)
    """
    forcing, forcing_rate, slope = scratch
    if active_i:
        n_sub = max(1, round(dt_i / observer.sim_dt))
        step = dt_i / n_sub
        for j in range(N_STATE):  # the slope, once per entry (the same quotient for every r)
            slope[j] = (X_new[i, j] - observer.x_last[i, j]) / dt_i
        for r in range(N_DIST):
            acc = 0.0
            rate = 0.0
            for j in range(N_STATE):
                acc += observer.G_x[r, j] * observer.x_last[i, j]
                rate += observer.G_x[r, j] * slope[j]
            for j in range(N_INPUT):
                acc += observer.G_u[r, j] * (U[i, j] - observer.u_hover[j])
            forcing[r] = acc
            forcing_rate[r] = rate
        f = (forcing[0], forcing[1], forcing[2], forcing[3], forcing[4], forcing[5])
        f_rate = (forcing_rate[0], forcing_rate[1], forcing_rate[2], forcing_rate[3], forcing_rate[4], forcing_rate[5])
        zt = _row6(observer.z, i)
        for s in range(n_sub):
            zt = _observer_rk5(
                zt, observer.F, f, f_rate, observer.dp5_a, observer.dp5_b, observer.dp5_c, s * step, step
            )
        _set_row6(observer.z, i, zt)
        for j in range(N_STATE):
            observer.x_last[i, j] = X_new[i, j]
    finite = True
    for r in range(N_DIST):
        acc = observer.z[i, r]
        for j in range(N_STATE):
            acc += observer.L[r, j] * observer.x_last[i, j]
        D[i, r] = acc
        finite = finite and math.isfinite(acc)
    if active_i:
        for r in range(N_DIST):
            # Non-finite estimates restart from 0; the clip keeps z consistent (Eq. 18).
            d = clip(D[i, r] if finite else 0.0, -observer.max_estimate, observer.max_estimate)
            D[i, r] = d
            acc = d
            for j in range(N_STATE):
                acc -= observer.L[r, j] * observer.x_last[i, j]
            observer.z[i, r] = acc


@numba.njit(cache=True, nogil=True)
def observer_update_rows(observer, X_new, U, dt, active, D, first, stop):
    """`observer_update_row` for rows first..stop-1 (dt (N,) [s], active (N,) bool), with the
    scratch arrays allocated once for the block; observer an `ObserverArrays` or the plain tuple
    of its members."""
    observer = ObserverArrays(*observer)
    scratch = observer_scratch()
    for i in range(first, stop):
        observer_update_row(i, dt[i], active[i], observer, X_new, U, D, scratch)


@numba.njit(parallel=True, cache=True)
def observer_update_kernel(observer, X_new, U, dt, active, D, n_chunks):
    """`observer_update_rows` over n_chunks blocks of rows, one per thread (as
    `control_law.control_law_kernel`)."""
    n = observer.z.shape[0]
    for chunk in numba.prange(n_chunks):
        observer_update_rows(observer, X_new, U, dt, active, D, chunk * n // n_chunks, (chunk + 1) * n // n_chunks)


@numba.njit(cache=True, nogil=True)
def observer_reset_row(i, X, d0, z, x_last, L):
    """Restart observer row i from the sample X (16,) with the estimate d0 (6,): z = d0 - L x."""
    for j in range(N_STATE):
        x_last[i, j] = X[j]
    for r in range(N_DIST):
        acc = 0.0
        for j in range(N_STATE):
            acc += L[r, j] * X[j]
        z[i, r] = d0[r] - acc


@numba.njit(cache=True, nogil=True)
def observer_estimates(z, x_last, L, D):
    """D = z + L x_last row by row (Eq. 18), in the summation order of `observer_update_row`."""
    for i in range(z.shape[0]):
        for r in range(N_DIST):
            acc = z[i, r]
            for j in range(N_STATE):
                acc += L[r, j] * x_last[i, j]
            D[i, r] = acc
