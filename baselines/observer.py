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
"""

from __future__ import annotations

import numpy as np

from uav_payload_env.integrators import rk5_step
from uav_payload_env.linearize import linearize
from uav_payload_env.params import UAVParams
from uav_payload_env.state import N_DIST, N_STATE

__all__ = ["PAPER_L", "DisturbanceObserver", "error_dynamics_eigenvalues", "design_gain"]

# Eq. 32: only the velocity columns (x_dot, y_dot, z_dot, alpha_dot, beta_dot) are non-zero.
PAPER_L = np.zeros((N_DIST, N_STATE))
PAPER_L[:, [8, 9, 10, 14, 15]] = np.array(
    [
        [15.0, 7.0, 3.0, 3.0, 1.0],
        [10.0, 15.0, 20.0, 5.0, 2.0],
        [-7.0, 12.0, 10.0, -2.0, 3.0],
        [5.0, 3.0, -6.0, 8.0, 10.0],
        [-6.0, -10.0, 3.0, -10.0, 13.0],
        [5.0, -20.0, 5.0, 8.0, -2.0],
    ]
)
PAPER_L.setflags(write=False)

# Eigenvalues of -L B_d reported in Section 4 for the gain of Eq. 32.
PAPER_EIGENVALUES = np.array([-1.51 + 6.27j, -1.51 - 6.27j, -6.14 + 9.90j, -6.14 - 9.90j, -7.52, -4.62])


def error_dynamics_eigenvalues(L: np.ndarray, params: UAVParams | None = None) -> np.ndarray:
    """Eigenvalues of -L B_d, the estimation-error dynamics e_d_dot = -L B_d e_d (Eq. 19).

    Sorted by real part, then imaginary part.
    """
    _, _, B_d = linearize(params or UAVParams())
    eig = np.linalg.eigvals(-np.asarray(L, dtype=float) @ B_d)
    return eig[np.lexsort((eig.imag, eig.real))]


def design_gain(params: UAVParams | None = None, bandwidth: float | np.ndarray = 8.0) -> np.ndarray:
    """Observer gain L = Lambda pinv(B_d) for chosen error-decay rates [rad/s].

    B_d has rank 5 (d_v,k and d_p,k both reach only z_ddot, through 1/(m + m_p)), so -L B_d =
    -Lambda P with P the projector onto the observable disturbance directions: each observable
    error component decays at its rate in `bandwidth` and the split of the vertical force between
    UAV and payload is not observable (eigenvalue 0, estimated half and half). With a scalar
    bandwidth all five non-zero eigenvalues equal -bandwidth.

    Args:
        params: physical parameters (default: the paper's).
        bandwidth: decay rate(s) > 0, scalar or shape (6,) per disturbance component.

    Returns:
        L, shape (6, 16), non-zero only in the velocity columns.
    """
    lam = np.broadcast_to(np.asarray(bandwidth, dtype=float), (N_DIST,))
    if not np.all(np.isfinite(lam)) or np.any(lam <= 0):
        raise ValueError(f"bandwidth must be positive and finite, got {bandwidth!r}")
    _, _, B_d = linearize(params or UAVParams())
    return np.diag(lam) @ np.linalg.pinv(B_d)


class DisturbanceObserver:
    """Eqs. 17-18 integrated with RK5 at `sim_dt` between state samples.

    Args:
        params: physical parameters of the model the observer assumes.
        L: observer gain (6, 16); default `PAPER_L` (Eq. 32).
        sim_dt: integration step [s] (the plant's, 2 ms in the paper).
        max_estimate: bound on |d_hat| per component [N]; the estimate is clipped to it and the
            internal state is kept consistent, so a wild transient cannot wind the observer up.
    """

    def __init__(
        self,
        params: UAVParams | None = None,
        L: np.ndarray | None = None,
        sim_dt: float = 0.002,
        max_estimate: float = 100.0,
    ) -> None:
        self.params = params or UAVParams()
        self.L = np.array(PAPER_L if L is None else L, dtype=float)
        if self.L.shape != (N_DIST, N_STATE) or not np.all(np.isfinite(self.L)):
            raise ValueError(f"L must be a finite array of shape (6, 16), got shape {self.L.shape}")
        if not (np.isfinite(sim_dt) and sim_dt > 0):
            raise ValueError(f"sim_dt must be positive, got {sim_dt!r}")
        if not (np.isfinite(max_estimate) and max_estimate > 0):
            raise ValueError(f"max_estimate must be positive, got {max_estimate!r}")
        self.sim_dt = float(sim_dt)
        self.max_estimate = float(max_estimate)
        A, B_u, B_d = linearize(self.params)
        self.A, self.B_u, self.B_d = A, B_u, B_d
        self.u_hover = np.array([self.params.hover_thrust, 0.0, 0.0, 0.0])
        # z_dot = F z + G_x x + G_u (u - u*), the terms of Eq. 17 regrouped.
        self.F = -self.L @ B_d
        self.G_x = -self.L @ B_d @ self.L - self.L @ A
        self.G_u = -self.L @ B_u
        self.z = np.zeros(N_DIST)
        self._x = np.zeros(N_STATE)

    def reset(self, x0: np.ndarray, d_hat0: np.ndarray | None = None) -> None:
        """Start from the sampled state x0 with the estimate d_hat0 (default 0)."""
        self._x = np.array(x0, dtype=float)
        d0 = np.zeros(N_DIST) if d_hat0 is None else np.asarray(d_hat0, dtype=float)
        self.z = d0 - self.L @ self._x  # so that d_hat(0) = z + L x0 = d_hat0 (Eq. 18)

    @property
    def d_hat(self) -> np.ndarray:
        """Current estimate (d_v, d_p) [N], shape (6,) (Eq. 18)."""
        return self.z + self.L @ self._x

    def derivative(self, z: np.ndarray, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """z_dot of Eq. 17 for the state x and the applied input u (absolute, not deviation)."""
        return self.F @ z + self.G_x @ x + self.G_u @ (np.asarray(u, dtype=float) - self.u_hover)

    def update(self, x_new: np.ndarray, u_applied: np.ndarray, dt: float) -> np.ndarray:
        """Advance from the previous sample to x_new, taken dt later, under the held input u_applied.

        Returns:
            d_hat at the new sample, shape (6,).
        """
        x_new = np.asarray(x_new, dtype=float)
        n = max(1, round(dt / self.sim_dt))
        h = dt / n
        x_old = self._x
        slope = (x_new - x_old) / dt
        z = self.z
        for k in range(n):
            t0 = k * h
            z = rk5_step(lambda t, zz: self.derivative(zz, x_old + slope * t, u_applied), t0, z, h)
        self._x = x_new.copy()
        d_hat = z + self.L @ x_new
        if not np.all(np.isfinite(d_hat)):
            d_hat = np.zeros(N_DIST)
        clipped = np.clip(d_hat, -self.max_estimate, self.max_estimate)
        self.z = clipped - self.L @ x_new
        return clipped
