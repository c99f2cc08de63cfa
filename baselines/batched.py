"""The baselines of Section 3 for N environments at once: the batched controllers and observer.

`control_law_batch` is the law of Eqs. 22-30 (described in `baselines.controllers`) applied to each
row of (N, 16) states, `BatchedObserver` is N observers of Eqs. 17-18 (described in
`baselines.observer`), and `BatchedReferenceController` / `BatchedDOBCController` are N
controllers with per-environment reset, so an autoresetting vector environment can reset some
environments while the others keep their observer state. The one-environment
`ReferenceController`, `DOBCController` and `DisturbanceObserver` are these with N = 1. The
compiled arithmetic is in `baselines.kernels`; tests/test_batched.py checks these classes against
the readable NumPy version of the equations in tests/reference_controllers.py.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from uav_payload_env.actuators import N_LIMITS, ActuatorLimits
from uav_payload_env.integrators import DP5_A, DP5_B, DP5_C
from uav_payload_env.linearize import linearize
from uav_payload_env.params import N_PARAMS, UAVParams
from uav_payload_env.state import N_DIST, N_INPUT, N_STATE
from uav_payload_env.vector_env import AUTO_THREADS_MIN_ENVS

from .gains import PAPER_L, ControllerGains
from .kernels.control_law import (
    N_GAIN_ENTRIES,
    ControlLawArrays,
    control_law_kernel,
    control_law_rows,
    gains_as_array,
)
from .kernels.observer import (
    ObserverArrays,
    observer_estimates,
    observer_reset_row,
    observer_update_kernel,
    observer_update_rows,
)

__all__ = [
    "N_GAIN_ENTRIES",
    "BatchedDOBCController",
    "BatchedObserver",
    "BatchedOracleController",
    "BatchedReferenceController",
    "ControllerArrays",
    "control_law_batch",
    "gains_as_array",
]


# ---------------------------------------------------------------------------------------------
# Argument checking.


def _float_array(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    return np.ascontiguousarray(a)


def _per_env(name: str, value, n: int, tail: tuple[int, ...] = ()) -> np.ndarray:
    """value of shape tail (shared) or (n, *tail), as a C-contiguous (1 or n, *tail) array."""
    a = np.asarray(value, dtype=np.float64)
    if a.shape == tail:
        return np.ascontiguousarray(a.reshape((1, *tail)))
    if a.shape == (n, *tail):
        return np.ascontiguousarray(a)
    raise ValueError(f"{name} must have shape {tail} or {(n, *tail)}, got {a.shape}")


def _mask(mask, n: int) -> np.ndarray:
    if mask is None:
        return np.ones(n, dtype=bool)
    m = np.asarray(mask)
    if m.shape != (n,) or m.dtype != np.bool_:
        raise ValueError(f"mask must be a boolean array of shape ({n},), got {m.dtype} {m.shape}")
    return m


def _run_rows(rows, kernel, n: int, *args) -> None:
    """rows(*args, 0, n) in this thread when one block would do, so a call pays no thread-pool
    dispatch; else kernel(*args, n_chunks) with one block of rows per numba thread, none empty.
    Both run the same row code, so the results do not depend on the choice.

    One block: N = 1, one numba thread, or fewer rows than the vector env's threshold for threads
    (`uav_payload_env.vector_env.AUTO_THREADS_MIN_ENVS`): on a busy 2-core machine, waking the
    thread pool at every step made a batch of 16 DOBC commands take milliseconds (the residual
    training adapter stepped at 1,052 env steps/s with it, N = 16), as it did for the plant."""
    n_chunks = 1 if n < AUTO_THREADS_MIN_ENVS else min(n, numba.get_num_threads())
    if n_chunks == 1:
        rows(*args, 0, n)
    else:
        kernel(*args, n_chunks)


def _n_envs(n_envs) -> int:
    if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
        raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}")
    return int(n_envs)


def control_law_batch(
    X: np.ndarray,
    R: np.ndarray,
    D_hat: np.ndarray,
    params: np.ndarray,
    gains_array: np.ndarray,
    limits_array: np.ndarray,
    yaw_reference: float | np.ndarray = 0.0,
    attitude_reference_out: np.ndarray | None = None,
) -> np.ndarray:
    """The control law (Eqs. 22-30) for N states at once.

    Args:
        X: states (N, 16) (Eq. 14).
        R: references (N, 3, 3): desired position, velocity, acceleration per row [m, m/s, m/s^2].
        D_hat: disturbance estimates (d_v, d_p) (N, 6) [N]; zeros for the Reference controller.
        params: `UAVParams.as_array()`, shape (N_PARAMS,) shared or (N, N_PARAMS) per environment.
        gains_array: `gains_as_array(gains)`, shape (25,).
        limits_array: `ActuatorLimits.as_array()`, shape (N_LIMITS,).
        yaw_reference: psi_d [rad], scalar or shape (N,).
        attitude_reference_out: optional float64 (N, 3) array that receives
            (phi_d, theta_d, psi_d) of Eqs. 29-30 [rad].

    Returns:
        U (N, 4): (U1, U2, U3, U4) [N, N m], saturated at the limits.
    """
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != N_STATE:
        raise ValueError(f"X must have shape (N, {N_STATE}), got {X.shape}")
    n = X.shape[0]
    X = np.ascontiguousarray(X)
    R = _float_array("R", R, (n, 3, 3))
    D_hat = _float_array("D_hat", D_hat, (n, N_DIST))
    P = _per_env("params", params, n, (N_PARAMS,))
    k = _float_array("gains_array", gains_array, (N_GAIN_ENTRIES,))
    lim = _float_array("limits_array", limits_array, (N_LIMITS,))
    yaw = _per_env("yaw_reference", yaw_reference, n).reshape(-1)
    if attitude_reference_out is None:
        att = np.empty((n, 3))
    else:
        att = attitude_reference_out
        if (
            not isinstance(att, np.ndarray)
            or att.shape != (n, 3)
            or att.dtype != np.float64
            or not att.flags.c_contiguous
            or not att.flags.writeable
        ):
            raise ValueError(
                f"attitude_reference_out must be a writeable C-contiguous float64 array of shape "
                f"({n}, 3), got {getattr(att, 'dtype', type(att))} {np.shape(att)}"
            )
    U = np.empty((n, N_INPUT))
    _run_rows(control_law_rows, control_law_kernel, n, ControlLawArrays(X, D_hat, P, k, lim, yaw, U, att), R)
    return U


# ---------------------------------------------------------------------------------------------
# Observer and controllers.


class BatchedObserver:
    """N disturbance observers (Eqs. 17-18, integrated as `baselines.observer` describes).

    Each environment has its own internal state z (N, 6) and last sample x (N, 16); all share
    params, L, sim_dt and max_estimate.

    Args:
        n_envs: N.
        params: physical parameters of the model the observers assume (the nominal one).
        L: observer gain (6, 16); default `PAPER_L` (Eq. 32).
        sim_dt: integration step [s] (the plant's, 2 ms in the paper).
        max_estimate: bound on |d_hat| per component [N]; the estimate is clipped to it and the
            internal state is kept consistent, so a wild transient cannot wind the observer up.
    """

    def __init__(
        self,
        n_envs: int,
        params: UAVParams | None = None,
        L: np.ndarray | None = None,
        sim_dt: float = 0.002,
        max_estimate: float = 100.0,
    ) -> None:
        self.n_envs = _n_envs(n_envs)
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
        self.z = np.zeros((self.n_envs, N_DIST))
        self._x = np.zeros((self.n_envs, N_STATE))

    @property
    def last_state(self) -> np.ndarray:
        """The latest state samples (N, 16) (read-only view)."""
        view = self._x.view()
        view.setflags(write=False)
        return view

    def kernel_arrays(self) -> ObserverArrays:
        """The observers' state (updated in place by the kernels) and model, for a compiled caller."""
        return ObserverArrays(
            z=self.z,
            x_last=self._x,
            F=self.F,
            G_x=self.G_x,
            G_u=self.G_u,
            L=self.L,
            u_hover=self.u_hover,
            sim_dt=self.sim_dt,
            max_estimate=self.max_estimate,
            dp5_a=DP5_A,
            dp5_b=DP5_B,
            dp5_c=DP5_C,
        )

    @property
    def d_hat(self) -> np.ndarray:
        """Current estimates (d_v, d_p) [N], shape (N, 6) (Eq. 18)."""
        D = np.empty((self.n_envs, N_DIST))
        observer_estimates(self.z, self._x, self.L, D)  # the update kernel's summation order
        return D

    def reset(self, X0: np.ndarray, mask: np.ndarray | None = None, d_hat0: np.ndarray | None = None) -> None:
        """Restart the environments in mask from the samples X0 with the estimates d_hat0.

        Args:
            X0: states (N, 16); rows outside mask are ignored.
            mask: boolean (N,), default all.
            d_hat0: (6,) shared or (N, 6); default 0.
        """
        n = self.n_envs
        X0 = _float_array("X0", X0, (n, N_STATE))
        m = _mask(mask, n)
        d0 = np.zeros((1, N_DIST)) if d_hat0 is None else _per_env("d_hat0", d_hat0, n, (N_DIST,))
        d0 = np.ascontiguousarray(np.broadcast_to(d0, (n, N_DIST)))
        for i in np.flatnonzero(m):  # z = d_hat0 - L x, so that d_hat(0) = d_hat0 (Eq. 18)
            observer_reset_row(i, np.ascontiguousarray(X0[i]), d0[i], self.z, self._x, self.L)

    def update(
        self,
        X_new: np.ndarray,
        U_applied: np.ndarray,
        dt: float | np.ndarray,
        mask: np.ndarray | None = None,
    ) -> np.ndarray:
        """Advance the environments in mask from their last samples to X_new, dt later.

        Args:
            X_new: states (N, 16) sampled dt after the previous ones.
            U_applied: inputs (N, 4) held since the previous samples (absolute, not deviations).
            dt: time since the previous samples [s], scalar or (N,); > 0 in the masked rows.
            mask: boolean (N,), default all; the other rows keep their state.

        Returns:
            d_hat (N, 6) at the new samples (the current estimate in rows outside mask).
        """
        n = self.n_envs
        X_new = _float_array("X_new", X_new, (n, N_STATE))
        U_applied = _float_array("U_applied", U_applied, (n, N_INPUT))
        dt = np.ascontiguousarray(np.broadcast_to(_per_env("dt", dt, n).reshape(-1), (n,)))
        m = np.ascontiguousarray(_mask(mask, n))
        if not np.all(np.isfinite(dt[m]) & (dt[m] > 0)):
            raise ValueError(f"dt must be positive and finite in the updated rows, got {dt[m]}")
        D = np.empty((n, N_DIST))
        observer = tuple(self.kernel_arrays())  # the members, as the kernels take them at their cheapest
        _run_rows(observer_update_rows, observer_update_kernel, n, observer, X_new, U_applied, dt, m, D)
        return D


class ControllerArrays(NamedTuple):
    """A batched controller's state and settings as a compiled caller reads and writes them
    (`BatchedReferenceController.kernel_arrays()`); the arrays are the controller's own."""

    fresh: np.ndarray  # (N,) bool: no call since the row's reset
    t: np.ndarray  # (N,) the time of the last call [s]
    u: np.ndarray  # (N, 4) the last command [N, N m]
    needs_init: np.ndarray  # (N,) bool: the observer starts from the next sample (DOBC)
    limits: np.ndarray  # `ActuatorLimits.as_array()`
    params: np.ndarray  # (N_PARAMS,) `UAVParams.as_array()` of the model it assumes
    gains: np.ndarray  # (25,) `gains_as_array`
    yaw: np.ndarray  # (N,) psi_d [rad]
    attitude: np.ndarray  # (N, 3) `last_attitude_reference` [rad]


class BatchedReferenceController:
    """The paper's "Reference" controller (Section 3 without disturbance compensation) for N
    environments, evaluated in one call.

    Call it as ``U = controller(t, X, R)`` with X (N, 16), R (N, 3, 3) and t a scalar or (N,)
    per-environment times [s]; U (N, 4) in N and N m. Construction resets every environment.

    Args:
        n_envs: N.
        params: the nominal model the controller assumes (shared).
        gains: Eqs. 25 and 28.
        limits: actuator limits; the output is saturated at them.
        yaw_reference: psi_d [rad], scalar or (N,).
    """

    needs_disturbance = False

    def __init__(
        self,
        n_envs: int,
        params: UAVParams | None = None,
        gains: ControllerGains | None = None,
        limits: ActuatorLimits | None = None,
        yaw_reference: float | np.ndarray = 0.0,
    ) -> None:
        self.n_envs = _n_envs(n_envs)
        self.params = params or UAVParams()
        self.gains = gains or ControllerGains()
        self.limits = limits or ActuatorLimits()
        yaw = _per_env("yaw_reference", yaw_reference, self.n_envs).reshape(-1)
        self.yaw_reference = np.broadcast_to(yaw, (self.n_envs,)).copy()
        self._params_array = self.params.as_array()
        self._gains_array = gains_as_array(self.gains)
        self._limits_array = self.limits.as_array()
        n = self.n_envs
        self.last_attitude_reference = np.zeros((n, 3))
        self._t = np.zeros(n)
        self._u = np.zeros((n, N_INPUT))
        self._fresh = np.ones(n, dtype=bool)  # no call since the last reset
        self._needs_init = np.zeros(n, dtype=bool)  # the DOBC's observer starts from the first sample
        self._X_observed: np.ndarray | None = None  # the samples and disturbances `act` uses
        self._D_used: np.ndarray | None = None
        self.reset()

    def reset(self, X0: np.ndarray | None = None, mask: np.ndarray | None = None) -> None:
        """Forget the previous episode of the environments in mask (default all).

        Args:
            X0: initial states (N, 16) (rows outside mask ignored), or None.
            mask: boolean (N,).
        """
        m = _mask(mask, self.n_envs)
        if X0 is not None:
            X0 = _float_array("X0", X0, (self.n_envs, N_STATE))
        self._fresh[m] = True
        self._u[m] = (self.params.hover_thrust, 0.0, 0.0, 0.0)
        self._reset_estimator(X0, m)

    def _reset_estimator(self, X0: np.ndarray | None, mask: np.ndarray) -> None:
        return None

    def kernel_arrays(self) -> ControllerArrays:
        """This controller's state (updated in place by a compiled caller) and settings."""
        return ControllerArrays(
            fresh=self._fresh,
            t=self._t,
            u=self._u,
            needs_init=self._needs_init,
            limits=self._limits_array,
            params=self._params_array,
            gains=self._gains_array,
            yaw=self.yaw_reference,
            attitude=self.last_attitude_reference,
        )

    def record_observation(self, X: np.ndarray, D: np.ndarray) -> None:
        """The samples X (N, 16) and disturbances D (N, 6) [N] of an observation made on this
        controller's arrays by a compiled pass (`baselines.policy.BaselinePolicy.observe`) instead
        of `observe`; `act` then uses them."""
        self._X_observed, self._D_used = X, D

    @property
    def observed_state(self) -> np.ndarray | None:
        """The samples (N, 16) of the last observation, or None before the first."""
        return self._X_observed

    @property
    def disturbance_used(self) -> np.ndarray | None:
        """The disturbances (N, 6) [N] the last observation gave the control law, or None before the first."""
        return self._D_used

    def __call__(
        self,
        t: float | np.ndarray,
        X: np.ndarray,
        R: np.ndarray,
        applied_input: np.ndarray | None = None,
    ) -> np.ndarray:
        """Compute U at the times t.

        Args:
            t: time [s], scalar or (N,).
            X: states (N, 16).
            R: references (N, 3, 3): desired position, velocity, acceleration.
            applied_input: the inputs (N, 4) actually applied since the previous call, if they
                differ from this controller's last output; only the observer-based controller
                uses them.
        """
        R = _float_array("R", R, (self.n_envs, 3, 3))
        self.observe(t, X, applied_input)
        return self.act(R)

    def observe(self, t: float | np.ndarray, X: np.ndarray, applied_input: np.ndarray | None = None) -> np.ndarray:
        """The first half of a call: advance the estimator to the samples X at the times t.

        Returns the disturbance estimates (N, 6) [N] that `act` will use. ``controller(t, X, R)``
        is ``observe(t, X)`` followed by ``act(R)``; splitting them lets a caller choose the
        reference after the estimate is known (the setpoint residual of `agents.residual`).
        """
        n = self.n_envs
        X = _float_array("X", X, (n, N_STATE))
        t = np.broadcast_to(_per_env("t", t, n).reshape(-1), (n,))
        if applied_input is not None:
            applied_input = _float_array("applied_input", applied_input, (n, N_INPUT))
        self._D_used = self._estimate(t, X, applied_input)
        self._X_observed = X
        self._t[:] = t
        self._fresh[:] = False
        return self._D_used

    def act(self, R: np.ndarray) -> np.ndarray:
        """The second half of a call: the command U (N, 4) for references R (N, 3, 3) at the
        samples and estimates of the last `observe`."""
        if self._X_observed is None:
            raise RuntimeError("act() before observe()")
        R = _float_array("R", R, (self.n_envs, 3, 3))
        U = self.control_law(self._X_observed, R, self._D_used)
        self._u[:] = U
        return U

    def control_law(self, X: np.ndarray, R: np.ndarray, D_hat: np.ndarray) -> np.ndarray:
        """Eqs. 22-30 with this controller's model, gains, limits and yaw reference, no memory.

        Args:
            X: states (N, 16).
            R: references (N, 3, 3): desired position, velocity, acceleration.
            D_hat: disturbance estimates (d_v, d_p) (N, 6) [N].

        Returns:
            U (N, 4) [N, N m]; `last_attitude_reference` (N, 3) receives (phi_d, theta_d, psi_d).
        """
        return control_law_batch(
            X,
            R,
            D_hat,
            self._params_array,
            self._gains_array,
            self._limits_array,
            self.yaw_reference,
            self.last_attitude_reference,
        )

    def _estimate(self, t, X, applied_input) -> np.ndarray:
        return np.zeros((self.n_envs, N_DIST))


class BatchedDOBCController(BatchedReferenceController):
    """The paper's "Observed" controller (Section 3 with the observer of Section 2.4) for N
    environments, evaluated in one call.

    At each call the observer of every environment that was called before since its reset is
    advanced over dt = t - t_previous under the input applied in between (this controller's own
    last output unless `applied_input` is given); environments called for the first time since
    their reset use the initial estimate, so environments may be reset at different times.

    Args:
        observer: a `BatchedObserver` with n_envs environments; default: the paper's gain
            (Eq. 32) on the nominal model.
        Other arguments as `BatchedReferenceController`.
    """

    def __init__(
        self,
        n_envs: int,
        params: UAVParams | None = None,
        gains: ControllerGains | None = None,
        limits: ActuatorLimits | None = None,
        yaw_reference: float | np.ndarray = 0.0,
        observer: BatchedObserver | None = None,
        sim_dt: float = 0.002,
    ) -> None:
        n_envs = _n_envs(n_envs)
        params = params or UAVParams()
        if observer is None:
            observer = BatchedObserver(n_envs, params, sim_dt=sim_dt)
        if observer.n_envs != n_envs:
            raise ValueError(f"observer.n_envs = {observer.n_envs}, need n_envs = {n_envs}")
        self.observer = observer
        super().__init__(n_envs, params, gains, limits, yaw_reference)

    def _reset_estimator(self, X0: np.ndarray | None, mask: np.ndarray) -> None:
        # Without X0 the observer starts from the first sample instead.
        self.observer.reset(np.zeros((self.n_envs, N_STATE)) if X0 is None else X0, mask)
        self._needs_init[mask] = X0 is None

    def _estimate(self, t, X, applied_input) -> np.ndarray:
        initialise = self._fresh & self._needs_init
        if initialise.any():
            self.observer.reset(X, initialise)
            self._needs_init[initialise] = False
        advance = ~self._fresh
        if not advance.any():
            return self.observer.d_hat
        U_applied = self._u if applied_input is None else applied_input
        dt = np.where(advance, t - self._t, 1.0)
        if not np.all(dt > 0):
            raise ValueError(f"t must increase between calls, got dt = {dt[advance]}")
        return self.observer.update(X, U_applied, dt, advance)

    @property
    def d_hat(self) -> np.ndarray:
        """The observers' current estimates (d_v, d_p) [N], shape (N, 6)."""
        return self.observer.d_hat


class BatchedOracleController(BatchedReferenceController):
    """The DOBC control law fed the true disturbance instead of an estimate: a bound, not realizable.

    Call it as ``U = controller(t, X, R, disturbance=D)`` with D (N, 6) the disturbance
    (d_v, d_p) [N] of Eq. 13 that acts on the plant at the sampled states X, in the
    generalized-force sense of Eqs. 12-13 (it enters as E(q) d, the quantity the observer of
    Eqs. 17-18 estimates). In this environment that is the wind drag of Eq. 31 at the sample
    (`uav_payload_env.wind.drag.disturbance_forces` of the sampled state and the wind at the
    sample time), held over the control period while the plant recomputes it at every RK5 stage.
    The controller knows the disturbance, not the randomized parameters: its model is still the
    nominal one. With D = 0 it is the Reference control law with the same gains.

    Args: as `BatchedReferenceController`.
    """

    needs_disturbance = True

    def __call__(self, t, X, R, applied_input=None, disturbance=None) -> np.ndarray:
        """Compute U at the times t for the true disturbances `disturbance` (N, 6) [N]."""
        R = _float_array("R", R, (self.n_envs, 3, 3))
        self.observe(t, X, applied_input, disturbance=disturbance)
        return self.act(R)

    def observe(self, t, X, applied_input=None, disturbance=None) -> np.ndarray:
        """As the base class's, with the true disturbances (N, 6) [N] at the samples X."""
        if disturbance is None:
            raise ValueError("the oracle controller needs the true disturbance (N, 6): pass disturbance=")
        self._disturbance = _float_array("disturbance", disturbance, (self.n_envs, N_DIST))
        return super().observe(t, X, applied_input)

    def _estimate(self, t, X, applied_input) -> np.ndarray:
        return self._disturbance

    def record_observation(self, X: np.ndarray, D: np.ndarray) -> None:
        """As the base class's; D is the true disturbance given to the compiled pass."""
        self._disturbance = D
        super().record_observation(X, D)
