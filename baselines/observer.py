"""Linear disturbance observer of Section 2.4 (Eqs. 16-19, Yang et al. 2010).

    z_dot = -L B_d (z + L x) - L (A x + B_u u)      (Eq. 17)
    d_hat = z + L x                                   (Eq. 18)

Convention: x and u are deviations from the hover point at which (A, B_u, B_d) were computed
(`uav_payload_env.linearize`): x is the full state itself (A's columns for x, y, z and psi are zero,
so the hover point may be at any position; the linearization assumes psi near 0) and u is
(U1 - U1*, U2, U3, U4) with U1* = -(m + m_p) g.

The observer is a digital estimator: it is given the sampled state at each control instant and the
input that was applied since the previous one (held constant). Between two samples it is integrated
with the plant's method and step, RK5 at `sim_dt`, with the state interpolated linearly between the
samples (first-order hold). When the control period equals `sim_dt` this is one RK5 step per sample.

The integration is the compiled kernel `baselines.kernels.observer`; `DisturbanceObserver` is the
one-environment view of `baselines.batched.BatchedObserver`. The readable NumPy version the kernel
is tested against is tests/reference_controllers.py.
"""

from __future__ import annotations

import numpy as np

from uav_payload_env.linearize import linearize
from uav_payload_env.params import UAVParams

from .batched import BatchedObserver
from .gains import PAPER_L, design_gain

__all__ = ["PAPER_EIGENVALUES", "PAPER_L", "DisturbanceObserver", "design_gain", "error_dynamics_eigenvalues"]

# Eigenvalues of -L B_d reported in Section 4 for the gain of Eq. 32.
PAPER_EIGENVALUES = np.array([-1.51 + 6.27j, -1.51 - 6.27j, -6.14 + 9.90j, -6.14 - 9.90j, -7.52, -4.62])


def error_dynamics_eigenvalues(L: np.ndarray, params: UAVParams | None = None) -> np.ndarray:
    """Eigenvalues of -L B_d, the estimation-error dynamics e_d_dot = -L B_d e_d (Eq. 19).

    Sorted by real part, then imaginary part.
    """
    _, _, B_d = linearize(params or UAVParams())
    eig = np.linalg.eigvals(-np.asarray(L, dtype=float) @ B_d)
    return eig[np.lexsort((eig.imag, eig.real))]


class DisturbanceObserver:
    """Eqs. 17-18 integrated with RK5 at `sim_dt` between state samples, for one environment.

    A `BatchedObserver` with one environment (`batched`), seen through (16,) and (6,) arrays.

    Args: as `BatchedObserver` (params, L default `PAPER_L` of Eq. 32, sim_dt [s],
    max_estimate [N]), without n_envs.
    """

    def __init__(
        self,
        params: UAVParams | None = None,
        L: np.ndarray | None = None,
        sim_dt: float = 0.002,
        max_estimate: float = 100.0,
    ) -> None:
        self.batched = BatchedObserver(1, params, L, sim_dt, max_estimate)
        b = self.batched
        self.params, self.L, self.sim_dt, self.max_estimate = b.params, b.L, b.sim_dt, b.max_estimate
        self.A, self.B_u, self.B_d = b.A, b.B_u, b.B_d
        self.F, self.G_x, self.G_u, self.u_hover = b.F, b.G_x, b.G_u, b.u_hover

    @property
    def z(self) -> np.ndarray:
        """The observer's internal state z (6,) of Eq. 17 [N]."""
        return self.batched.z[0].copy()

    def reset(self, x0: np.ndarray, d_hat0: np.ndarray | None = None) -> None:
        """Start from the sampled state x0 (16,) with the estimate d_hat0 (6,) (default 0)."""
        self.batched.reset(np.asarray(x0, dtype=float)[None], d_hat0=d_hat0)

    @property
    def d_hat(self) -> np.ndarray:
        """Current estimate (d_v, d_p) [N], shape (6,) (Eq. 18)."""
        return self.batched.d_hat[0]

    def update(self, x_new: np.ndarray, u_applied: np.ndarray, dt: float) -> np.ndarray:
        """Advance from the previous sample to x_new (16,), taken dt later, under the held input
        u_applied (4,) (absolute, not a deviation).

        Returns:
            d_hat at the new sample, shape (6,).
        """
        x_new = np.asarray(x_new, dtype=float)
        u_applied = np.asarray(u_applied, dtype=float)
        return self.batched.update(x_new[None], u_applied[None], dt)[0]
