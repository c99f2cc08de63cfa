"""Tracking controllers of Section 3 for one environment: partial feedback linearization with
tanh-saturated PD (Eqs. 20-30), without (`ReferenceController`) and with (`DOBCController`) the
disturbance observer of Section 2.4.

The law is computed by the compiled kernel `baselines.kernels.control_law`; the classes here are
the one-environment views of `BatchedReferenceController` and `BatchedDOBCController`. The
readable NumPy version of Eqs. 20-30 the kernel is tested against is tests/reference_controllers.py.
Gains and their justification: docs/paper_notes.md, Section 3.
"""

from __future__ import annotations

import numpy as np

from uav_payload_env.actuators import ActuatorLimits
from uav_payload_env.params import UAVParams

from .batched import BatchedDOBCController, BatchedReferenceController
from .gains import ControllerGains
from .observer import DisturbanceObserver

__all__ = ["ActuatorLimits", "ControllerGains", "DOBCController", "ReferenceController"]


class ReferenceController:
    """The paper's "Reference" controller: Section 3 without disturbance compensation (d = 0).

    The law (Eqs. 20-30):

    1. Active coordinates q_a = (z, phi, theta, psi) are feedback-linearized (Eqs. 22-24): the
       inputs are computed from the full nonlinear model so that q_a_ddot = eta_a, with
       eta_a = q_a_ddot_d + K_P1 tanh(K_P2 e_a) + K_D1 tanh(K_D2 e_a_dot)   (Eq. 25).
       Because M(q) has no coupling between the attitude block and the rest, this splits into
       - attitude: (U2, U3, U4) = M_rot(q) eta_rot + h_rot(q, q_dot), exact;
       - thrust: the five equations of x, y, z, alpha, beta are solved for (x_ddot, y_ddot,
         alpha_ddot, beta_ddot, U1) with z_ddot = eta_z, which is Eq. 22 with the Schur
         complement of the passive block written as one 5 x 5 solve.
    2. Passive x and y (Eqs. 26-28): eta_p = x_ddot_d + K_P3 tanh(K_P4 e_p) + K_D3 tanh(K_D4 e_p_dot),
       virtual inputs u_x = (m eta_x - d_x) / U1, u_y = (m eta_y - d_y) / U1, attitude references
       phi_d = asin(u_x s_psi - u_y c_psi), theta_d = asin((u_x c_psi + u_y s_psi) / c_phi_d).
       The reference acceleration feed-forward in eta_p is our addition (Eq. 28 has none).

    Guard rails: U1 is saturated away from zero before it divides (Eqs. 26-27), the arcsin
    arguments are clipped to the sine of the tilt limit (Eqs. 29-30), and the commands are
    saturated at the actuator limits.

    Call it as ``u = controller(t, x, reference)`` with x the 16-state (Eq. 14) and reference the
    (3, 3) array (position, velocity, acceleration) of r_d(t); u = (U1, U2, U3, U4) in N and N m.
    A `BatchedReferenceController` with one environment (`batched`); construction resets it.

    Args:
        params: the model the controller assumes (the nominal one: it is not told about domain
            randomization).
        gains: Eqs. 25 and 28.
        limits: actuator limits; the output is saturated at them.
        yaw_reference: psi_d [rad].
    """

    def __init__(
        self,
        params: UAVParams | None = None,
        gains: ControllerGains | None = None,
        limits: ActuatorLimits | None = None,
        yaw_reference: float = 0.0,
    ) -> None:
        self._init_batched(BatchedReferenceController(1, params, gains, limits, float(yaw_reference)))

    def _init_batched(self, batched: BatchedReferenceController) -> None:
        self.batched = batched
        self.params, self.gains, self.limits = batched.params, batched.gains, batched.limits
        self.yaw_reference = float(batched.yaw_reference[0])

    @property
    def last_attitude_reference(self) -> np.ndarray:
        """(phi_d, theta_d, psi_d) of Eqs. 29-30 at the last command [rad], shape (3,)."""
        return self.batched.last_attitude_reference[0].copy()

    def reset(self, x0: np.ndarray | None = None) -> None:
        """Forget the previous episode; x0 (16,) is the initial state if known."""
        self.batched.reset(None if x0 is None else np.asarray(x0, dtype=float)[None])

    def disturbance_estimate(self, t: float, x: np.ndarray) -> np.ndarray:
        """The d (6,) [N] that enters the control law; zero for the Reference controller."""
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
        x, reference = self._check(x, reference)
        applied = None if applied_input is None else np.asarray(applied_input, dtype=float)[None]
        return self.batched(float(t), x[None], reference[None], applied_input=applied)[0]

    def control_law(self, x: np.ndarray, reference: np.ndarray, d_hat: np.ndarray) -> np.ndarray:
        """Eqs. 22-30 for the state x, reference (3, 3) and disturbance estimate d_hat (6,)."""
        x, reference = self._check(x, reference)
        d_hat = np.asarray(d_hat, dtype=float)
        return self.batched.control_law(x[None], reference[None], d_hat[None])[0]

    @staticmethod
    def _check(x, reference) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=float)
        reference = np.asarray(reference, dtype=float)
        if x.shape != (16,) or reference.shape != (3, 3):
            raise ValueError(f"need x shape (16,) and reference shape (3, 3), got {x.shape} and {reference.shape}")
        return x, reference


class DOBCController(ReferenceController):
    """The paper's "Observed" case: Section 3 with the disturbance observer of Section 2.4.

    The observer's d_hat enters Eqs. 26-27 (d_x = d_hat_v,i + d_hat_p,i: the payload's drag
    reaches the UAV through the rod in steady state) and the feedback linearization of the active
    channels (E(q) d_hat in the generalized forces). The observer is advanced at every call from
    the previous sample to x under the input applied in between (the controller's own last output
    unless `applied_input` says otherwise). Without an x0 at `reset` (or before any reset) the
    observer starts from the first sample. A `BatchedDOBCController` with one environment
    (`batched`).

    Args:
        observer: a `DisturbanceObserver`; default: the paper's gain (Eq. 32) on the nominal model.
        Other arguments as `ReferenceController`.
    """

    def __init__(
        self,
        params: UAVParams | None = None,
        gains: ControllerGains | None = None,
        limits: ActuatorLimits | None = None,
        yaw_reference: float = 0.0,
        observer: DisturbanceObserver | None = None,
        sim_dt: float = 0.002,
    ) -> None:
        params = params or UAVParams()
        self.observer = observer or DisturbanceObserver(params, sim_dt=sim_dt)
        self._init_batched(
            BatchedDOBCController(1, params, gains, limits, float(yaw_reference), observer=self.observer.batched)
        )

    def disturbance_estimate(self, t: float, x: np.ndarray) -> np.ndarray:
        """The observer's current estimate (d_v, d_p) (6,) [N], the d of the last command."""
        return self.d_hat

    @property
    def d_hat(self) -> np.ndarray:
        """The observer's current estimate (d_v, d_p) [N], shape (6,)."""
        return self.observer.d_hat
