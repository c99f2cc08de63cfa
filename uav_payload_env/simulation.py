"""Closed-loop simulation of the nonlinear model: plant step with wind drag, and a reference loop.

The plant is Eq. 14 with the disturbance d = drag (Eq. 31, sign corrected) re-evaluated at every
RK5 stage from the stage velocities; the control input and the wind velocities are held over each
integration step. ``simulate`` is the loop the paper describes (Section 4), on the readable NumPy
path; the environments step the compiled equivalent (``uav_payload_env.kernels.dynamics``), which the
tests show equal to ``plant_step`` to round-off.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .dynamics import payload_position, state_derivative
from .integrators import rk5_step
from .params import UAVParams
from .wind.drag import disturbance_forces

__all__ = ["SimulationResult", "plant_step", "simulate"]


def plant_step(
    x: np.ndarray,
    u: np.ndarray,
    wind_uav: np.ndarray,
    wind_payload: np.ndarray,
    params: UAVParams,
    h: float,
) -> np.ndarray:
    """One RK5 step of Eq. 14 with drag from the held wind velocities; returns x(t + h)."""

    def f(t, xs):
        d = disturbance_forces(xs[:8], xs[8:], wind_uav, wind_payload, params)
        return state_derivative(t, xs, u, d, params)

    return rk5_step(f, 0.0, x, h)


@dataclass
class SimulationResult:
    """Samples at the control instants t_k = k ctrl_dt.

    Attributes:
        t: times (n,) [s].
        x: states (n, 16).
        u: inputs applied from t_k on (n, 4) [N, N m].
        reference: r_d and its derivatives (n, 3, 3).
        d: drag disturbance (d_v, d_p) at t_k (n, 6) [N].
        d_hat: the controller's disturbance estimate at t_k (n, 6) [N] (zeros without observer).
        wind: wind velocity at the UAV (n, 3) [m/s].
        payload: payload position (n, 3) [m].
        status: "completed" or the reason the run stopped early.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    reference: np.ndarray
    d: np.ndarray
    d_hat: np.ndarray
    wind: np.ndarray
    payload: np.ndarray
    status: str

    @property
    def position_error(self) -> np.ndarray:
        """e = r_d - r (n, 3) [m], the error of Eqs. 33-35."""
        return self.reference[:, 0, :] - self.x[:, :3]


def simulate(
    controller: Callable[[float, np.ndarray, np.ndarray], np.ndarray],
    trajectory,
    wind,
    params: UAVParams | None = None,
    t_final: float | None = None,
    sim_dt: float = 0.002,
    ctrl_dt: float = 0.002,
    x0: np.ndarray | None = None,
    seed: int = 0,
    max_swing: float = np.radians(80.0),
) -> SimulationResult:
    """Fly `controller` along `trajectory` in `wind` with RK5 at sim_dt, control held for ctrl_dt.

    Args:
        controller: u = controller(t, x, reference) with reference the (3, 3) trajectory sample;
            if it has a ``reset(x0)`` method it is called first, and a ``d_hat`` attribute is logged.
        trajectory: object with ``evaluate(t) -> (3, 3)`` and ``duration``.
        wind: a WindModel (``reset(rng, dt)``, ``sample(t, positions)``).
        params: the plant's parameters (default: the paper's).
        t_final: simulated time [s]; default the trajectory's duration.
        sim_dt: integration step [s]; ctrl_dt must be a whole multiple of it.
        x0: initial state (16,), default rest at the trajectory's start.
        seed: seed of the generator handed to the wind model.
        max_swing: the run stops at the first RK5 step where |alpha| or |beta| exceeds it
            (coordinate singularity at 90 deg); the state past it is not logged.
    """
    params = params or UAVParams()
    t_final = trajectory.duration if t_final is None else float(t_final)
    substeps = round(ctrl_dt / sim_dt)
    if substeps < 1 or abs(substeps * sim_dt - ctrl_dt) > 1e-12 * max(1.0, ctrl_dt):
        raise ValueError(f"ctrl_dt={ctrl_dt} must be a whole multiple of sim_dt={sim_dt}")
    n = round(t_final / ctrl_dt)
    if x0 is None:
        x0 = np.zeros(16)
        x0[:3] = trajectory.evaluate(0.0)[0]
    x = np.array(x0, dtype=float)
    if hasattr(controller, "reset"):
        controller.reset(x)
    wind.reset(np.random.default_rng(seed), sim_dt)
    log = {k: [] for k in ("t", "x", "u", "reference", "d", "d_hat", "wind", "payload")}
    status = "completed"
    step = 0
    for k in range(n + 1):
        t = k * ctrl_dt
        ref = trajectory.evaluate(t)
        u = np.asarray(controller(t, x, ref), dtype=float)
        r_p = payload_position(x[:8], params)
        w = wind.sample(step * sim_dt, np.stack([x[:3], r_p]))
        log["t"].append(t)
        log["x"].append(x.copy())
        log["u"].append(u)
        log["reference"].append(ref)
        log["d"].append(disturbance_forces(x[:8], x[8:], w[0], w[1], params))
        log["d_hat"].append(np.array(getattr(controller, "d_hat", np.zeros(6)), dtype=float))
        log["wind"].append(w[0])
        log["payload"].append(r_p)
        if k == n:
            break
        for j in range(substeps):
            if j:
                w = wind.sample(step * sim_dt, np.stack([x[:3], payload_position(x[:8], params)]))
            x = plant_step(x, u, w[0], w[1], params, sim_dt)
            step += 1
            # Checked at every substep, so no state past the bound is integrated from.
            if not np.all(np.isfinite(x)):
                status = "non-finite state"
                break
            if max(abs(x[6]), abs(x[7])) > max_swing:
                status = "payload swing limit"
                break
        if status != "completed":
            break
    arrays = {k: np.array(v) for k, v in log.items()}
    return SimulationResult(**arrays, status=status)
