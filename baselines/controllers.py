"""Tracking controllers of Section 3: partial feedback linearization with tanh-saturated PD.

Both controllers follow Eqs. 20-30:

1. Active coordinates q_a = (z, phi, theta, psi) are feedback-linearized (Eqs. 22-24): the inputs
   are computed from the full nonlinear model so that q_a_ddot = eta_a, with
   eta_a = q_a_ddot_d + K_P1 tanh(K_P2 e_a) + K_D1 tanh(K_D2 e_a_dot)   (Eq. 25).
   Because M(q) has no coupling between the attitude block and the rest, this splits into
   - attitude: (U2, U3, U4) = M_rot(q) eta_rot + h_rot(q, q_dot), exact;
   - thrust: the five equations of x, y, z, alpha, beta are solved for (x_ddot, y_ddot,
     alpha_ddot, beta_ddot, U1) with z_ddot = eta_z, which is Eq. 22 with the Schur complement of
     the passive block written as one 5 x 5 solve.
2. Passive x and y (Eqs. 26-28): eta_p = x_ddot_d + K_P3 tanh(K_P4 e_p) + K_D3 tanh(K_D4 e_p_dot),
   virtual inputs u_x = (m eta_x - d_x) / U1, u_y = (m eta_y - d_y) / U1, attitude references
   phi_d = asin(u_x s_psi - u_y c_psi), theta_d = asin((u_x c_psi + u_y s_psi) / c_phi_d).
   The reference acceleration feed-forward in eta_p is our addition (Eq. 28 has none).

`ReferenceController` uses d = 0 everywhere (the paper's "Reference" case); `DOBCController`
("Observed") feeds the observer's d_hat into Eqs. 26-27 (d_x = d_hat_v,i + d_hat_p,i: the
payload's drag reaches the UAV through the rod in steady state) and into the feedback
linearization of the active channels (E(q) d_hat in the generalized forces).

Guard rails: U1 is saturated away from zero before it divides (Eqs. 26-27), the arcsin arguments
are clipped to the sine of the tilt limit (Eqs. 29-30), and the commands are saturated at the
actuator limits. Gains and their justification: docs/paper_notes.md, Section 3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from uav_payload_env import dynamics as dyn
from uav_payload_env.actuators import ActuatorLimits
from uav_payload_env.params import UAVParams

from .observer import DisturbanceObserver

__all__ = ["ActuatorLimits", "ControllerGains", "DOBCController", "ReferenceController"]


def _arr(values) -> np.ndarray:
    a = np.array(values, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class ControllerGains:
    """Gains of Eqs. 25 and 28: eta = K1 tanh(K2 e) + K3 tanh(K4 e_dot) per channel.

    The small-signal PD gains are K1 K2 and K3 K4; K1 and K3 bound the commanded acceleration.
    Active channels (z, phi, theta, psi): z at omega_n = 2.5 rad/s, zeta = 1 (kp 6.25, kd 5, each
    term bounded at 6 m/s^2); attitude at omega_n = 12 rad/s, zeta = 0.9 (kp 144, kd 21.6), fast
    against the position loop. Passive (x, y): omega_n = 1.0 rad/s, zeta = 1 (kp 1, kd 2), well
    below the payload swing mode sqrt(g (m + m_p) / (m l)) = 2.4 rad/s so the position loop does
    not excite it, with each term bounded at 3 m/s^2 (about 17 deg of tilt).
    """

    kp1_active: tuple = (6.0, 60.0, 60.0, 30.0)
    kp2_active: tuple = (6.25 / 6.0, 144.0 / 60.0, 144.0 / 60.0, 36.0 / 30.0)
    kd1_active: tuple = (6.0, 60.0, 60.0, 30.0)
    kd2_active: tuple = (5.0 / 6.0, 21.6 / 60.0, 21.6 / 60.0, 12.0 / 30.0)
    kp3_passive: tuple = (3.0, 3.0)
    kp4_passive: tuple = (1.0 / 3.0, 1.0 / 3.0)
    kd3_passive: tuple = (3.0, 3.0)
    kd4_passive: tuple = (2.0 / 3.0, 2.0 / 3.0)
    max_tilt: float = math.radians(35.0)

    def __post_init__(self) -> None:
        for name in ("kp1_active", "kp2_active", "kd1_active", "kd2_active"):
            self._check(name, 4)
        for name in ("kp3_passive", "kp4_passive", "kd3_passive", "kd4_passive"):
            self._check(name, 2)
        if not (0 < self.max_tilt < math.pi / 2):
            raise ValueError(f"max_tilt must be in (0, pi/2) rad, got {self.max_tilt!r}")

    def _check(self, name: str, n: int) -> None:
        values = tuple(float(v) for v in getattr(self, name))
        if len(values) != n or not all(0 < v < math.inf for v in values):
            raise ValueError(f"ControllerGains.{name} must be {n} positive finite numbers, got {getattr(self, name)!r}")
        object.__setattr__(self, name, values)


def _pd(k1, k2, k3, k4, e, e_dot):
    """K1 tanh(K2 e) + K3 tanh(K4 e_dot) (Eqs. 25 and 28)."""
    return np.asarray(k1) * np.tanh(np.asarray(k2) * e) + np.asarray(k3) * np.tanh(np.asarray(k4) * e_dot)


# Rows/columns of the translational-payload block (x, y, z, alpha, beta) and of the attitude block.
_TP = np.array([0, 1, 2, 6, 7])
_ROT = np.array([3, 4, 5])


@dataclass
class _Memory:
    t: float | None = None
    u: np.ndarray = field(default_factory=lambda: np.zeros(4))


class ReferenceController:
    """The paper's "Reference" controller: Section 3 without disturbance compensation.

    Call it as ``u = controller(t, x, reference)`` with x the 16-state (Eq. 14) and reference the
    (3, 3) array (position, velocity, acceleration) of r_d(t); u = (U1, U2, U3, U4) in N and N m.

    Args:
        params: the model the controller assumes (the nominal one: it is not told about domain
            randomization).
        gains: Eqs. 25 and 28.
        limits: actuator limits; the output is saturated at them.
        yaw_reference: psi_d [rad].
    """

    uses_observer = False

    def __init__(
        self,
        params: UAVParams | None = None,
        gains: ControllerGains | None = None,
        limits: ActuatorLimits | None = None,
        yaw_reference: float = 0.0,
    ) -> None:
        self.params = params or UAVParams()
        self.gains = gains or ControllerGains()
        self.limits = limits or ActuatorLimits()
        self.yaw_reference = float(yaw_reference)
        self._mem = _Memory()
        self.last_attitude_reference = np.zeros(3)

    def reset(self, x0: np.ndarray | None = None) -> None:
        """Forget the previous episode."""
        self._mem = _Memory(u=np.array([self.params.hover_thrust, 0.0, 0.0, 0.0]))

    def disturbance_estimate(self, t: float, x: np.ndarray) -> np.ndarray:
        """The d used by the control law; zero for the Reference controller."""
        return np.zeros(6)

    def __call__(
        self,
        t: float,
        x: np.ndarray,
        reference: np.ndarray,
        applied_input: np.ndarray | None = None,
    ) -> np.ndarray:
        """Compute u at time t.

        Args:
            t: time [s].
            x: state (16,).
            reference: (3, 3): desired position, velocity, acceleration [m, m/s, m/s^2].
            applied_input: the input actually applied since the previous call, if it differs from
                this controller's last output (for example when a residual policy adds to it);
                only the observer-based controller uses it.
        """
        x = np.asarray(x, dtype=float)
        reference = np.asarray(reference, dtype=float)
        if x.shape != (16,) or reference.shape != (3, 3):
            raise ValueError(f"need x shape (16,) and reference shape (3, 3), got {x.shape} and {reference.shape}")
        d_hat = self._estimate(t, x, applied_input)
        u = self.control_law(x, reference, d_hat)
        self._mem.t = float(t)
        self._mem.u = u
        return u

    def _estimate(self, t, x, applied_input) -> np.ndarray:
        return np.zeros(6)

    def control_law(self, x: np.ndarray, reference: np.ndarray, d_hat: np.ndarray) -> np.ndarray:
        """Eqs. 22-30 for the state x, reference (3, 3) and disturbance estimate d_hat (6,)."""
        p, k = self.params, self.gains
        q, qd = x[:8], x[8:]
        pos_d, vel_d, acc_d = reference
        M = dyn.mass_matrix(q, p)
        h = dyn.bias_vector(q, qd, p)
        Q_d = dyn.generalized_forces(q, np.zeros(4), d_hat, p)  # E(q) d_hat

        # z channel (Eq. 25) and its exact linearization: unknowns (x_dd, y_dd, a_dd, b_dd, U1).
        eta_z = acc_d[2] + _pd(
            k.kp1_active[0],
            k.kp2_active[0],
            k.kd1_active[0],
            k.kd2_active[0],
            pos_d[2] - q[2],
            vel_d[2] - qd[2],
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
        U1 = min(max(U1, -self.limits.thrust_max), -self.limits.thrust_min)

        # Passive x, y (Eqs. 26-28), then the attitude references (Eqs. 29-30).
        eta_xy = acc_d[:2] + _pd(
            k.kp3_passive,
            k.kp4_passive,
            k.kd3_passive,
            k.kd4_passive,
            pos_d[:2] - q[:2],
            vel_d[:2] - qd[:2],
        )
        d_xy = d_hat[0:2] + d_hat[3:5]
        u_x, u_y = (p.m * eta_xy - d_xy) / U1
        psi = q[5]
        s_max = math.sin(k.max_tilt)
        sp_, cp_ = math.sin(psi), math.cos(psi)
        phi_d = math.asin(min(max(u_x * sp_ - u_y * cp_, -s_max), s_max))
        theta_d = math.asin(min(max((u_x * cp_ + u_y * sp_) / math.cos(phi_d), -s_max), s_max))
        att_d = np.array([phi_d, theta_d, self.yaw_reference])
        self.last_attitude_reference = att_d

        # Attitude channels (Eq. 25, attitude-reference rates taken as zero) and exact linearization.
        e_att = att_d - q[3:6]
        e_att[2] = math.remainder(e_att[2], 2 * math.pi)
        eta_rot = _pd(k.kp1_active[1:], k.kp2_active[1:], k.kd1_active[1:], k.kd2_active[1:], e_att, -qd[3:6])
        torques = M[np.ix_(_ROT, _ROT)] @ eta_rot + h[_ROT] - Q_d[_ROT]
        return self.limits.saturate(np.array([U1, *torques]))


class DOBCController(ReferenceController):
    """The paper's "Observed" case: Section 3 with the disturbance observer of Section 2.4.

    The observer is advanced at every call from the previous sample to x under the input applied in
    between (the controller's own last output unless `applied_input` says otherwise) and its
    estimate enters Eqs. 26-27 and the active-channel linearization.

    Args:
        observer: a `DisturbanceObserver`; default: the paper's gain (Eq. 32) on the nominal model.
        Other arguments as `ReferenceController`.
    """

    uses_observer = True

    def __init__(
        self,
        params: UAVParams | None = None,
        gains: ControllerGains | None = None,
        limits: ActuatorLimits | None = None,
        yaw_reference: float = 0.0,
        observer: DisturbanceObserver | None = None,
        sim_dt: float = 0.002,
    ) -> None:
        super().__init__(params, gains, limits, yaw_reference)
        self.observer = observer or DisturbanceObserver(self.params, sim_dt=sim_dt)

    def reset(self, x0: np.ndarray | None = None) -> None:
        super().reset(x0)
        self.observer.reset(np.zeros(16) if x0 is None else x0)
        self._needs_init = x0 is None

    def _estimate(self, t, x, applied_input) -> np.ndarray:
        if self._mem.t is None:
            if getattr(self, "_needs_init", False):
                self.observer.reset(x)
            return self.observer.d_hat
        u_applied = self._mem.u if applied_input is None else np.asarray(applied_input, dtype=float)
        return self.observer.update(x, u_applied, t - self._mem.t)

    @property
    def d_hat(self) -> np.ndarray:
        """The observer's current estimate (d_v, d_p) [N]."""
        return self.observer.d_hat
