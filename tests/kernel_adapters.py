"""Compiled kernels that take named tuples, called with the tuples' members as separate arrays.

A few bit-for-bit tests pass the arrays one by one; these adapters only pack them into the
kernels' named tuples and call the package's kernels.
"""

from baselines.kernels.observer import ObserverArrays, ObserverScratch, observer_update_row
from uav_payload_env.wind.fused import FusedWindArrays, WindScratch, wind_substeps_row


def observer_update_row_arrays(
    i, dt_i, active_i, z, x_last, X_new, U, F, G_x, G_u, L, u_hover, sim_dt, max_estimate, a, b, c, D, forcing,
    forcing_rate, slope,
):  # fmt: skip
    """`baselines.kernels.observer.observer_update_row` on the observer's arrays and scratch."""
    observer = ObserverArrays(z, x_last, F, G_x, G_u, L, u_hover, sim_dt, max_estimate, a, b, c)
    observer_update_row(i, dt_i, active_i, observer, X_new, U, D, ObserverScratch(forcing, forcing_rate, slope))


def wind_substeps_row_arrays(
    i, step, n_substeps, W, winds, order, steady, g_amp, g_on, g_dur, g_dir, g_dt, d_state, Phi, noise_factor, C,
    d_mean, noise, cursor, part, new, total,
):  # fmt: skip
    """`uav_payload_env.wind.fused.wind_substeps_row` on the fused wind's arrays and scratch."""
    wind = FusedWindArrays(
        order, steady, g_amp, g_on, g_dur, g_dir, g_dt, d_state, Phi, noise_factor, C, d_mean, noise, cursor
    )
    wind_substeps_row(i, step, n_substeps, W, winds, wind, WindScratch(part, new, total))
