"""Actuator limits and the one mapping between normalized actions and physical inputs.

An agent acts in [-1, 1]^4; the plant takes u = (U1, U2, U3, U4) in N and N m (Eqs. 12-13):

    U1 = -(T_min + (a_1 + 1) / 2 (T_max - T_min))      collective thrust along body k (up is U1 < 0)
    U_i = a_i tau_max,i                                 i = 2, 3, 4 (generalized forces, Eqs. 12d-f)

`action_to_input` and `input_to_action` are exact inverses on the box. In the "rates" action mode
the action commands collective thrust and body rates instead, in the "attitude" mode thrust,
roll, pitch and yaw rate, and the loops of `RateLoop` turn them into u at every RK5 step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "LIMIT_THRUST_MAX",
    "LIMIT_THRUST_MIN",
    "LIMIT_TORQUE_MAX",
    "LOOP_ATTITUDE_GAIN",
    "LOOP_GAIN",
    "LOOP_HOVER_THRUST",
    "LOOP_RATE_MAX",
    "LOOP_TILT_MAX",
    "N_LIMITS",
    "N_LOOP",
    "ActuatorLimits",
    "RateLoop",
    "action_to_input",
    "input_to_action",
    "rate_loop_input",
]

# Entries of `ActuatorLimits.as_array()`, the limits every compiled kernel reads: the bound on
# |U_{i+2}| is at LIMIT_TORQUE_MAX + i (i = 0, 1, 2 for U2, U3, U4).
LIMIT_THRUST_MAX = 0
LIMIT_THRUST_MIN = 1
LIMIT_TORQUE_MAX = 2
N_LIMITS = 5


@dataclass(frozen=True)
class ActuatorLimits:
    """What a 2 kg quadrotor with four ~12 N rotors on 0.25 m arms can deliver.

    Attributes:
        thrust_max: largest collective thrust |U1| [N] (48 N: thrust-to-weight 2.0 with the
            0.4 kg payload, hover at 23.5 N is 49 % of it).
        thrust_min: smallest collective thrust |U1| [N] (rotors at idle; keeps U1 away from 0).
        torque_max: bound on |U2|, |U3|, |U4| [N m] (roll and pitch: 2 N m, about 4 N of
            differential thrust on 0.25 m arms; yaw: 0.5 N m of rotor drag torque).
    """

    thrust_max: float = 48.0
    thrust_min: float = 0.5
    torque_max: tuple[float, float, float] = (2.0, 2.0, 0.5)

    def __post_init__(self) -> None:
        values = (self.thrust_min, self.thrust_max)
        if not all(isinstance(v, (int, float, np.number)) and math.isfinite(v) for v in values) or not (
            0 < self.thrust_min < self.thrust_max
        ):
            raise ValueError(
                "ActuatorLimits needs 0 < thrust_min < thrust_max < inf, "
                f"got thrust_min={self.thrust_min!r}, thrust_max={self.thrust_max!r}"
            )
        try:
            torque = tuple(float(v) for v in self.torque_max)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"ActuatorLimits.torque_max must be three numbers, got {self.torque_max!r}") from exc
        if len(torque) != 3 or not all(0 < v < math.inf for v in torque):
            raise ValueError(f"ActuatorLimits.torque_max must be three positive numbers, got {self.torque_max!r}")
        object.__setattr__(self, "thrust_min", float(self.thrust_min))
        object.__setattr__(self, "thrust_max", float(self.thrust_max))
        object.__setattr__(self, "torque_max", torque)

    @property
    def lower(self) -> np.ndarray:
        """Lower bounds of (U1, U2, U3, U4)."""
        return np.array([-self.thrust_max, -self.torque_max[0], -self.torque_max[1], -self.torque_max[2]])

    @property
    def upper(self) -> np.ndarray:
        """Upper bounds of (U1, U2, U3, U4)."""
        return np.array([-self.thrust_min, *self.torque_max])

    def saturate(self, u: np.ndarray) -> np.ndarray:
        """Clip (U1, U2, U3, U4) to the limits; shape (4,) or (n, 4)."""
        return np.clip(u, self.lower, self.upper)

    def as_array(self) -> np.ndarray:
        """The limits packed for compiled kernels, shape (N_LIMITS,): thrust_max at
        LIMIT_THRUST_MAX, thrust_min at LIMIT_THRUST_MIN, torque_max from LIMIT_TORQUE_MAX on
        (the order of the fields) [N, N, N m x 3]."""
        packed = np.empty(N_LIMITS, dtype=np.float64)
        packed[LIMIT_THRUST_MAX] = self.thrust_max
        packed[LIMIT_THRUST_MIN] = self.thrust_min
        packed[LIMIT_TORQUE_MAX : LIMIT_TORQUE_MAX + 3] = self.torque_max
        return packed

    def to_dict(self) -> dict:
        return {
            "thrust_max": self.thrust_max,
            "thrust_min": self.thrust_min,
            "torque_max": list(self.torque_max),
        }


def action_to_input(action: np.ndarray, limits: ActuatorLimits) -> np.ndarray:
    """Map a normalized action in [-1, 1]^4 (clipped first) to u = (U1, U2, U3, U4) [N, N m].

    Works on shape (4,) or (n, 4).
    """
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    u = np.empty_like(a)
    span = limits.thrust_max - limits.thrust_min
    u[..., 0] = -(limits.thrust_min + 0.5 * (a[..., 0] + 1.0) * span)
    u[..., 1:] = a[..., 1:] * np.asarray(limits.torque_max)
    return u


def input_to_action(u: np.ndarray, limits: ActuatorLimits) -> np.ndarray:
    """Inverse of `action_to_input`: physical u (saturated first) to the action in [-1, 1]^4."""
    u = limits.saturate(np.asarray(u, dtype=np.float64))
    a = np.empty_like(u)
    span = limits.thrust_max - limits.thrust_min
    a[..., 0] = 2.0 * (-u[..., 0] - limits.thrust_min) / span - 1.0
    a[..., 1:] = u[..., 1:] / np.asarray(limits.torque_max)
    return np.clip(a, -1.0, 1.0)


# The inner loops of the "rates" and "attitude" action modes, packed for the kernels
# (`RateLoop.as_array()`): the rate-loop gains k_p [1/s] at LOOP_GAIN .. +3, the body-rate limits
# [rad/s] at LOOP_RATE_MAX .. +3, the nominal hover thrust (m + m_p) g [N] at LOOP_HOVER_THRUST, the
# attitude gain k_a [1/s] at LOOP_ATTITUDE_GAIN (0 in the rates mode: the mode's flag) and the
# tilt at |a| = 1 [rad] at LOOP_TILT_MAX.
LOOP_GAIN = 0
LOOP_RATE_MAX = 3
LOOP_HOVER_THRUST = 6
LOOP_ATTITUDE_GAIN = 7
LOOP_TILT_MAX = 8
N_LOOP = 9


@dataclass(frozen=True)
class RateLoop:
    """The inner loops of the "rates" and "attitude" action modes, as a flight controller closes
    them (PX4's rate and attitude controllers, Betaflight's acro and angle modes).

    Both modes command the collective thrust T = T_hover (1 + a_1), clipped to the actuator limits
    (a_1 = 0: the nominal hover thrust). The rates mode commands the body rates omega_cmd = (a_2,
    a_3, a_4) rate_limits. The attitude mode commands the roll and pitch angles (a_2, a_3)
    tilt_limit and the yaw rate a_4 rate_limits[2]: an outer loop turns them into Euler-rate
    commands k_a (phi_cmd - phi), k_a (theta_cmd - theta), psi_dot_cmd, and those into body rates
    omega_cmd = W (Euler rates), each within rate_limits. At every RK5 step (the 2 ms simulation
    rate) the rate loop turns omega_cmd into the paper's inputs: the body torque tau = J k_p
    (omega_cmd - omega), with omega = W(phi, theta) (phi_dot, theta_dot, psi_dot) the body rates,
    and the generalized forces (U2, U3, U4) = W^T tau on the Euler angles (docs/model.md), each
    clipped to the torque limits. Each body rate is a first-order lag of bandwidth k_p while the
    torque does not saturate (the default 20 rad/s: 50 ms); the attitude loop is four times slower
    (k_a = 5 1/s by default), so the commanded tilt is reached without overshoot past it.

    Attributes:
        gain: k_p per body axis (x, y, z) [1/s], in (0, 250] (k_p h < 2 at the 2 ms step).
        rate_limits: the body rates at |a| = 1 per axis [rad/s], in (0, 20].
        attitude_gain: k_a [1/s], in (0, 50]: the attitude mode's outer loop.
        tilt_limit: the roll and pitch commanded at |a| = 1 [rad], in (0, 1.2] (default 50 deg,
            below the environments' 60 deg termination).
    """

    gain: tuple[float, float, float] = (20.0, 20.0, 20.0)
    rate_limits: tuple[float, float, float] = (4.0, 4.0, 2.0)
    attitude_gain: float = 5.0
    tilt_limit: float = math.radians(50.0)

    def __post_init__(self) -> None:
        for name, upper in (("gain", 250.0), ("rate_limits", 20.0)):
            value = getattr(self, name)
            try:
                values = tuple(float(v) for v in np.broadcast_to(np.asarray(value, dtype=np.float64), (3,)))
            except (TypeError, ValueError):
                raise ValueError(f"RateLoop.{name} must be a number or three numbers, got {value!r}") from None
            if isinstance(value, bool) or not all(0.0 < v <= upper for v in values):
                raise ValueError(f"RateLoop.{name} must lie in (0, {upper:g}], got {value!r}")
            object.__setattr__(self, name, values)
        for name, upper in (("attitude_gain", 50.0), ("tilt_limit", 1.2)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 < value <= upper:
                raise ValueError(f"RateLoop.{name} must be a number in (0, {upper:g}], got {value!r}")
            object.__setattr__(self, name, float(value))

    def as_array(self, hover_thrust: float, attitude: bool = False) -> np.ndarray:
        """The loop packed for the kernels, with the nominal hover thrust [N] (> 0), for the
        attitude mode or the rates mode, shape (N_LOOP,)."""
        packed = np.empty(N_LOOP)
        packed[LOOP_GAIN : LOOP_GAIN + 3] = self.gain
        packed[LOOP_RATE_MAX : LOOP_RATE_MAX + 3] = self.rate_limits
        packed[LOOP_HOVER_THRUST] = hover_thrust
        packed[LOOP_ATTITUDE_GAIN] = self.attitude_gain if attitude else 0.0
        packed[LOOP_TILT_MAX] = self.tilt_limit
        return packed

    def to_dict(self) -> dict:
        return {"gain": list(self.gain), "rate_limits": list(self.rate_limits), "attitude_gain": self.attitude_gain,
                "tilt_limit": self.tilt_limit}  # fmt: skip


def rate_loop_input(state: np.ndarray, action: np.ndarray, loop: RateLoop, hover_thrust: float, inertia,
                    limits: ActuatorLimits, attitude: bool = False) -> np.ndarray:  # fmt: skip
    """The paper's inputs u = (U1, U2, U3, U4) [N, N m] that the loop applies at `state` (16,)
    for the action (4,) (clipped to [-1, 1] first), in the rates or the attitude mode: the readable
    form of the compiled loop (`kernels.rate_loop`). inertia: (I_xx, I_yy, I_zz) [kg m^2];
    hover_thrust [N]."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    phi, theta = state[3], state[4]
    euler_rates = state[11:14]
    sf, cf, st, ct = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
    W = np.array([[1.0, 0.0, -st], [0.0, cf, sf * ct], [0.0, -sf, cf * ct]])  # omega = W q_dot (Eq. 7)
    rate_limits = np.asarray(loop.rate_limits)
    if attitude:
        euler_cmd = np.array([loop.attitude_gain * (a[1] * loop.tilt_limit - phi),
                              loop.attitude_gain * (a[2] * loop.tilt_limit - theta), a[3] * rate_limits[2]])  # fmt: skip
        omega_cmd = np.clip(W @ euler_cmd, -rate_limits, rate_limits)
    else:
        omega_cmd = a[1:] * rate_limits
    tau = np.asarray(inertia) * np.asarray(loop.gain) * (omega_cmd - W @ euler_rates)
    thrust = min(max(hover_thrust * (1.0 + a[0]), limits.thrust_min), limits.thrust_max)
    return limits.saturate(np.concatenate([[-thrust], W.T @ tau]))
