"""Readable NumPy versions of the control law (Eqs. 20-30) and the observer (Eqs. 17-18).

The package computes both with the compiled kernels of `baselines.batched`; these are the plain
transcriptions of the equations they are checked against, as tests/symbolic_reference.py is for
the model. The control law is written with the model's own M(q), h(q, q_dot) and E(q)
(`uav_payload_env.dynamics`), the thrust channel as one 5 x 5 `numpy.linalg.solve`, and the
observer with `uav_payload_env.integrators.rk5_step` on z_dot of Eq. 17.
"""

from __future__ import annotations

import math

import numpy as np

from baselines.gains import PAPER_L, ControllerGains
from uav_payload_env import dynamics as dyn
from uav_payload_env.actuators import ActuatorLimits
from uav_payload_env.integrators import rk5_step
from uav_payload_env.linearize import linearize
from uav_payload_env.params import UAVParams

# Rows/columns of the translational-payload block (x, y, z, alpha, beta) and of the attitude block.
_TP = np.array([0, 1, 2, 6, 7])
_ROT = np.array([3, 4, 5])


def _pd(k1, k2, k3, k4, e, e_dot):
    """K1 tanh(K2 e) + K3 tanh(K4 e_dot) (Eqs. 25 and 28)."""
    return np.asarray(k1) * np.tanh(np.asarray(k2) * e) + np.asarray(k3) * np.tanh(np.asarray(k4) * e_dot)


def control_law(x, reference, d_hat, params, gains, limits, yaw_reference=0.0):
    """Eqs. 22-30 for the state x (16,), reference (3, 3) and estimate d_hat (6,).

    Returns:
        (u, attitude_reference): (U1, U2, U3, U4) (4,) [N, N m] saturated at the limits, and
        (phi_d, theta_d, psi_d) (3,) [rad].
    """
    p, k = params, gains
    x = np.asarray(x, dtype=float)
    q, qd = x[:8], x[8:]
    pos_d, vel_d, acc_d = np.asarray(reference, dtype=float)
    d_hat = np.asarray(d_hat, dtype=float)
    M = dyn.mass_matrix(q, p)
    h = dyn.bias_vector(q, qd, p)
    Q_d = dyn.generalized_forces(q, np.zeros(4), d_hat, p)  # E(q) d_hat

    # z channel (Eq. 25) and its exact linearization: unknowns (x_dd, y_dd, a_dd, b_dd, U1).
    eta_z = acc_d[2] + _pd(
        k.kp1_active[0], k.kp2_active[0], k.kd1_active[0], k.kd2_active[0], pos_d[2] - q[2], vel_d[2] - qd[2]
    )
    b = dyn.thrust_direction(q)
    M_tp = M[np.ix_(_TP, _TP)]
    system = np.zeros((5, 5))
    system[:, [0, 1, 3, 4]] = M_tp[:, [0, 1, 3, 4]]
    system[:3, 2] = -b  # thrust enters the x, y, z rows
    rhs = Q_d[_TP] - h[_TP] - M_tp[:, 2] * eta_z
    try:
        U1 = float(np.linalg.solve(system, rhs)[2])
    except np.linalg.LinAlgError:
        U1 = p.hover_thrust
    if not math.isfinite(U1):
        U1 = p.hover_thrust
    U1 = min(max(U1, -limits.thrust_max), -limits.thrust_min)

    # Passive x, y (Eqs. 26-28), then the attitude references (Eqs. 29-30).
    eta_xy = acc_d[:2] + _pd(
        k.kp3_passive, k.kp4_passive, k.kd3_passive, k.kd4_passive, pos_d[:2] - q[:2], vel_d[:2] - qd[:2]
    )
    d_xy = d_hat[0:2] + d_hat[3:5]
    u_x, u_y = (p.m * eta_xy - d_xy) / U1
    psi = q[5]
    s_max = math.sin(k.max_tilt)
    sp_, cp_ = math.sin(psi), math.cos(psi)
    phi_d = math.asin(min(max(u_x * sp_ - u_y * cp_, -s_max), s_max))
    theta_d = math.asin(min(max((u_x * cp_ + u_y * sp_) / math.cos(phi_d), -s_max), s_max))
    att_d = np.array([phi_d, theta_d, yaw_reference])

    # Attitude channels (Eq. 25, attitude-reference rates taken as zero) and exact linearization.
    e_att = att_d - q[3:6]
    e_att[2] = math.remainder(e_att[2], 2 * math.pi)
    eta_rot = _pd(k.kp1_active[1:], k.kp2_active[1:], k.kd1_active[1:], k.kd2_active[1:], e_att, -qd[3:6])
    torques = M[np.ix_(_ROT, _ROT)] @ eta_rot + h[_ROT] - Q_d[_ROT]
    return limits.saturate(np.array([U1, *torques])), att_d


class Observer:
    """Eqs. 17-18 integrated with RK5 at sim_dt between samples, state held first-order between them.

    Same arguments and methods as `baselines.observer.DisturbanceObserver`.
    """

    def __init__(self, params=None, L=None, sim_dt=0.002, max_estimate=100.0):
        self.params = params or UAVParams()
        self.L = np.array(PAPER_L if L is None else L, dtype=float)
        self.sim_dt, self.max_estimate = float(sim_dt), float(max_estimate)
        A, B_u, B_d = linearize(self.params)
        self.A, self.B_u, self.B_d = A, B_u, B_d
        self.u_hover = np.array([self.params.hover_thrust, 0.0, 0.0, 0.0])
        self.z = np.zeros(6)
        self._x = np.zeros(16)

    def reset(self, x0, d_hat0=None):
        self._x = np.array(x0, dtype=float)
        d0 = np.zeros(6) if d_hat0 is None else np.asarray(d_hat0, dtype=float)
        self.z = d0 - self.L @ self._x  # so that d_hat(0) = z + L x0 = d_hat0 (Eq. 18)

    @property
    def d_hat(self):
        return self.z + self.L @ self._x  # Eq. 18

    def derivative(self, z, x, u):
        """z_dot = -L B_d (z + L x) - L (A x + B_u (u - u*)) (Eq. 17)."""
        L = self.L
        return -L @ self.B_d @ (z + L @ x) - L @ (self.A @ x + self.B_u @ (np.asarray(u, dtype=float) - self.u_hover))

    def update(self, x_new, u_applied, dt):
        x_new = np.asarray(x_new, dtype=float)
        n = max(1, round(dt / self.sim_dt))
        h = dt / n
        x_old = self._x
        slope = (x_new - x_old) / dt
        z = self.z
        for k in range(n):
            z = rk5_step(lambda t, zz: self.derivative(zz, x_old + slope * t, u_applied), k * h, z, h)
        self._x = x_new.copy()
        d_hat = z + self.L @ x_new
        if not np.all(np.isfinite(d_hat)):
            d_hat = np.zeros(6)  # a non-finite estimate restarts from 0
        clipped = np.clip(d_hat, -self.max_estimate, self.max_estimate)
        self.z = clipped - self.L @ x_new  # keeps Eq. 18 consistent with the clipped estimate
        return clipped


class Controller:
    """The Reference controller (observer None) or the DOBC controller, one environment.

    Constructed reset. At each call the observer is advanced from the previous sample under the
    input applied in between (the last output unless applied_input is given); the first call
    after a reset uses the initial estimate, from the first sample when reset had no x0.
    """

    def __init__(self, params=None, gains=None, limits=None, yaw_reference=0.0, observer=None):
        self.params = params or UAVParams()
        self.gains = gains or ControllerGains()
        self.limits = limits or ActuatorLimits()
        self.yaw_reference = float(yaw_reference)
        self.observer = observer
        self.last_attitude_reference = np.zeros(3)
        self.reset()

    def reset(self, x0=None):
        self._t = None
        self._u = np.array([self.params.hover_thrust, 0.0, 0.0, 0.0])
        self._start_from_first_sample = x0 is None
        if self.observer is not None:
            self.observer.reset(np.zeros(16) if x0 is None else x0)

    @property
    def d_hat(self):
        return np.zeros(6) if self.observer is None else self.observer.d_hat

    def __call__(self, t, x, reference, applied_input=None):
        if self.observer is not None:
            if self._t is None:
                if self._start_from_first_sample:
                    self.observer.reset(x)
            else:
                u_applied = self._u if applied_input is None else applied_input
                self.observer.update(x, u_applied, t - self._t)
        u, self.last_attitude_reference = control_law(
            x, reference, self.d_hat, self.params, self.gains, self.limits, self.yaw_reference
        )
        self._t, self._u = t, u
        return u
