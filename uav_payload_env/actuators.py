"""Actuator limits and the one mapping between normalized actions and physical inputs.

An agent acts in [-1, 1]^4; the plant takes u = (U1, U2, U3, U4) in N and N m (Eqs. 12-13):

    U1 = -(T_min + (a_1 + 1) / 2 (T_max - T_min))      collective thrust along body k (up is U1 < 0)
    U_i = a_i tau_max,i                                 i = 2, 3, 4 (generalized forces, Eqs. 12d-f)

`action_to_input` and `input_to_action` are exact inverses on the box.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "LIMIT_THRUST_MAX",
    "LIMIT_THRUST_MIN",
    "LIMIT_TORQUE_MAX",
    "N_LIMITS",
    "ActuatorLimits",
    "action_to_input",
    "input_to_action",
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
