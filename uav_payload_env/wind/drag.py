"""Quadratic wind drag on the UAV and on the payload (Eq. 31, sign corrected)."""

from __future__ import annotations

import numpy as np

from ..dynamics import payload_velocity
from ..params import UAVParams

__all__ = ["drag_force", "disturbance_forces"]


def drag_force(c_d: float, wind: np.ndarray, body_velocity: np.ndarray) -> np.ndarray:
    """Quadratic drag on one body, d = C_d |w - r_dot| (w - r_dot)  [N].

    Eq. 31 prints v = r_dot + u_inf and d = C_d |v| v, which pushes a body moving through still air
    forward (and agrees with this form only when r_dot = 0). The drag of a body moving at r_dot in
    air moving at w depends on the air velocity relative to the body, w - r_dot, and points along it.

    Args:
        c_d: drag coefficient [kg/m] (= 0.5 rho C_D A).
        wind: air velocity at the body, inertial frame, shape (..., 3) [m/s].
        body_velocity: inertial velocity of the body, shape (..., 3) [m/s].

    Returns:
        Drag force in the inertial frame, shape (..., 3) [N].
    """
    relative_air = np.asarray(wind, dtype=float) - np.asarray(body_velocity, dtype=float)
    speed = np.linalg.norm(relative_air, axis=-1, keepdims=True)
    return c_d * speed * relative_air


def disturbance_forces(
    q: np.ndarray,
    qd: np.ndarray,
    wind_uav: np.ndarray,
    wind_payload: np.ndarray,
    params: UAVParams,
) -> np.ndarray:
    """Disturbance vector d = (d_v, d_p) of Eq. 13 produced by wind drag, shape (6,) [N].

    The UAV drag uses the UAV's velocity r_dot; the payload drag uses the payload's own inertial
    velocity, the time derivative of Eq. 3.
    """
    d = np.empty(6)
    d[:3] = drag_force(params.C_d_v, wind_uav, qd[:3])
    d[3:] = drag_force(params.C_d_p, wind_payload, payload_velocity(q, qd, params))
    return d
