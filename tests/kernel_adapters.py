"""Compiled kernels that take named tuples, called with the tuples' members as separate arrays.

A few bit-for-bit tests pass the arrays one by one; these adapters only pack them into the
kernels' named tuples and call the package's kernels.
"""

from baselines.kernels.observer import ObserverArrays, ObserverScratch, observer_update_row


def observer_update_row_arrays(
    i, dt_i, active_i, z, x_last, X_new, U, F, G_x, G_u, L, u_hover, sim_dt, max_estimate, a, b, c, D, forcing,
    forcing_rate, slope,
):  # fmt: skip
    """`baselines.kernels.observer.observer_update_row` on the observer's arrays and scratch."""
    observer = ObserverArrays(z, x_last, F, G_x, G_u, L, u_hover, sim_dt, max_estimate, a, b, c)
    observer_update_row(i, dt_i, active_i, observer, X_new, U, D, ObserverScratch(forcing, forcing_rate, slope))
