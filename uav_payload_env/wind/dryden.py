"""Dryden turbulence (MIL-F-8785C / MIL-HDBK-1797): forming filters, their exact
discretisation, the model and its batch.

The turbulence step is compiled (`dryden_step`, `dryden_step_at`) so that the single env, the
batch and the vector env's fused step (`wind.fused`) share its arithmetic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numba
import numpy as np
import scipy.linalg

from ..bounds import MAX_WIND_SPEED
from .protocols import WindBatch, WindModel
from .validation import check_dt, nonnegative, num_points, positive, vector3, wind_vector

__all__ = [
    "FOOT",
    "MIN_SCALE_LENGTH",
    "DrydenBatch",
    "DrydenTurbulence",
    "dryden_state_space",
    "dryden_step",
    "dryden_step_at",
    "low_altitude_turbulence",
    "van_loan_discretize",
]

FOOT = 0.3048  # m per foot (exact)

# MIL-HDBK-1797 low-altitude model is stated for 10 ft <= h <= 1000 ft.
_LOW_ALTITUDE_MIN_FT = 10.0
# Shortest accepted Dryden scale length [m]: far below the low-altitude model's 3 m floor, and it keeps
# V / L finite (a subnormal L made the forming filter's poles infinite).
MIN_SCALE_LENGTH = 0.01
_LOW_ALTITUDE_MAX_FT = 1000.0

# White-noise intensity driving the forming filters: with E[n(t) n(t')] = pi delta(t - t') the
# output variance is (1 / 2 pi) * int_{-inf}^{inf} |H|^2 pi d omega = int_0^inf |H|^2 d omega
# = sigma^2 under the MIL-F-8785C one-sided PSD convention Phi(omega) = |H(j omega)|^2.
_NOISE_INTENSITY = math.pi


def low_altitude_turbulence(altitude_m: float, wind_speed_20ft: float) -> tuple[np.ndarray, np.ndarray]:
    """Dryden intensities and scale lengths of the MIL-HDBK-1797 low-altitude model.

    With h in feet (10 ft <= h <= 1000 ft) and W_20 the wind speed at 20 ft:
    L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2 [ft];
    sigma_w = 0.1 W_20, sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4.
    The intensities are linear in W_20, so they come out in the unit of W_20 (m/s here); the
    lengths are converted from ft to m. Below 10 ft the model is evaluated at 10 ft (3.048 m).

    Args:
        altitude_m: height above ground, 0 < altitude_m <= 304.8 [m].
        wind_speed_20ft: mean wind speed at 20 ft (6.1 m) above ground, >= 0 [m/s].

    Returns:
        ``(sigmas, scale_lengths)``: (sigma_u, sigma_v, sigma_w) [m/s] and (L_u, L_v, L_w) [m],
        each shape (3,).
    """
    altitude_m = positive("altitude_m", altitude_m)
    wind_speed_20ft = nonnegative("wind_speed_20ft", wind_speed_20ft)
    h_ft = altitude_m / FOOT
    if h_ft > _LOW_ALTITUDE_MAX_FT * (1.0 + 1e-12):
        raise ValueError(
            f"altitude_m must be <= {_LOW_ALTITUDE_MAX_FT * FOOT} m (1000 ft, the limit of the "
            f"low-altitude model), got {altitude_m!r}"
        )
    h_ft = min(max(h_ft, _LOW_ALTITUDE_MIN_FT), _LOW_ALTITUDE_MAX_FT)
    denominator = 0.177 + 0.000823 * h_ft
    length_uv_ft = h_ft / denominator**1.2
    sigma_w = 0.1 * wind_speed_20ft
    sigma_uv = sigma_w / denominator**0.4
    sigmas = np.array([sigma_uv, sigma_uv, sigma_w])
    scale_lengths = FOOT * np.array([length_uv_ft, length_uv_ft, h_ft])
    return sigmas, scale_lengths


def dryden_state_space(
    sigmas: Sequence[float], scale_lengths: Sequence[float], airspeed: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous state-space realisation (A, B, C) of the three Dryden forming filters.

    MIL-F-8785C / MIL-HDBK-1797 filters, airspeed V, time constants tau = L / V:
    H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + tau_u s);
    H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) tau_v s) / (1 + tau_v s)^2; H_w like H_v.

    State x (5,) = (x_u, x_v1, x_v2, x_w1, x_w2), all in m/s. The u filter is one lag with output
    x_u. For v (and w alike) two equal lags in cascade, x_v1 = K_v / (1 + tau_v s) n_v and
    x_v2 = x_v1 / (1 + tau_v s), combined as v = sqrt(3) x_v1 + (1 - sqrt(3)) x_v2, which equals
    K_v (1 + sqrt(3) tau_v s) / (1 + tau_v s)^2 n_v. Every entry of A is of order 1 / tau, so
    the realisation stays well scaled for short and long scale lengths (a companion form carries
    1 / tau^2 next to 1). The system dx/dt = A x + B n, turbulence (u, v, w) = C x, is driven by
    three independent white noises n of two-sided intensity pi (E[n(t) n(t')^T] = pi I
    delta(t - t')), which gives each output the variance sigma^2.

    Args:
        sigmas: (sigma_u, sigma_v, sigma_w), each >= 0 [m/s].
        scale_lengths: (L_u, L_v, L_w), each > 0 [m].
        airspeed: reference airspeed V > 0 [m/s].

    Returns:
        ``(A, B, C)`` with shapes (5, 5) [1/s], (5, 3), (3, 5).
    """
    sigma_u, sigma_v, sigma_w = sigmas
    length_u, length_v, length_w = scale_lengths
    A = np.zeros((5, 5))
    B = np.zeros((5, 3))
    C = np.zeros((3, 5))
    # u: H_u = K / (1 + tau s) = (K / tau) / (s + 1 / tau).
    tau_u = length_u / airspeed
    A[0, 0] = -1.0 / tau_u
    B[0, 0] = sigma_u * math.sqrt(2.0 * length_u / (math.pi * airspeed)) / tau_u
    C[0, 0] = 1.0
    # v, w: two lags 1 / (1 + tau s) in cascade, output weights (sqrt(3), 1 - sqrt(3)).
    for axis, (sigma, length) in enumerate(((sigma_v, length_v), (sigma_w, length_w)), start=1):
        first = 2 * axis - 1
        tau = length / airspeed
        A[first, first] = -1.0 / tau
        A[first + 1, first] = 1.0 / tau
        A[first + 1, first + 1] = -1.0 / tau
        B[first, axis] = sigma * math.sqrt(length / (math.pi * airspeed)) / tau
        C[axis, first] = math.sqrt(3.0)
        C[axis, first + 1] = 1.0 - math.sqrt(3.0)
    return A, B, C


def van_loan_discretize(A: np.ndarray, noise_covariance: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation of dx/dt = A x + white noise of intensity Q_c (Van Loan 1978).

    With h = dt / 2^m and F = expm([[-A, Q_c], [0, A^T]] h) = [[., F_12], [0, F_22]]:
    Phi_h = F_22^T = e^{A h} and Q_h = Phi_h F_12 = int_0^h e^{A s} Q_c e^{A^T s} ds. The block
    holds e^{-A h}, which grows like e^{h / tau}, and Q_h = Phi_h F_12 then cancels; so m is the
    smallest count with |A h|_1 <= 1, and the step is doubled back m times exactly,
    Phi_2h = Phi_h^2, Q_2h = Phi_h Q_h Phi_h^T + Q_h. The discrete process
    x_{k+1} = Phi_d x_k + w_k, w_k ~ N(0, Q_d), then has exactly the sampled continuous
    statistics.

    Args:
        A: continuous state matrix, shape (n, n) [1/s].
        noise_covariance: continuous noise intensity Q_c = B W B^T, shape (n, n).
        dt: step [s].

    Returns:
        ``(Phi_d, Q_d)``, each shape (n, n).
    """
    n = A.shape[0]
    norm = np.linalg.norm(A, 1) * dt
    doublings = max(0, math.ceil(math.log2(norm))) if norm > 1.0 else 0
    h = dt / 2**doublings
    block = np.zeros((2 * n, 2 * n))
    block[:n, :n] = -A
    block[:n, n:] = noise_covariance
    block[n:, n:] = A.T
    F = scipy.linalg.expm(block * h)
    Phi_d = F[n:, n:].T
    Q_d = Phi_d @ F[:n, n:]
    for _ in range(doublings):
        Q_d = Phi_d @ Q_d @ Phi_d.T + Q_d
        Phi_d = Phi_d @ Phi_d
    return Phi_d, 0.5 * (Q_d + Q_d.T)


@numba.njit(cache=True, nogil=True)
def dryden_step(state, Phi_d, noise_factor, output_matrix, mean_wind, xi, wind_out):
    """wind_out = mean + C x (the wind at this step), then x <- Phi_d x + F xi in place.

    Compiled so that the single and the vector environment share the exact arithmetic
    (`dryden_step_at`, which the batch calls on its rows).
    """
    # Views with a leading axis (any layout: a strided state is updated in place too).
    dryden_step_at(
        state[None, :],
        0,
        Phi_d,
        noise_factor,
        output_matrix,
        mean_wind[None, :],
        xi[None, None, :],
        0,
        wind_out[None, None, :],
        0,
        0,
        np.empty(state.shape[0]),
    )


@numba.njit(cache=True, nogil=True, inline="always")
def dryden_step_at(states, i, Phi_d, noise_factor, output_matrix, means, noise, j, winds, k, s, new):
    """`dryden_step` on row i of states (N, 5) and means (N, 3) with the noise noise[i, j] (5,),
    the wind into winds[k, s] (3,); new (5,) is scratch. Indices, not views: no reference counts
    in the batch's loop."""
    n = states.shape[1]
    for r in range(3):
        acc = 0.0
        for c in range(n):
            acc += output_matrix[r, c] * states[i, c]
        winds[k, s, r] = means[i, r] + acc
    for r in range(n):
        acc = 0.0
        for c in range(n):
            acc += Phi_d[r, c] * states[i, c]
        total = 0.0
        for c in range(noise.shape[2]):
            total += noise_factor[r, c] * noise[i, j, c]
        new[r] = acc + total
    for r in range(n):
        states[i, r] = new[r]


@numba.njit(cache=True, nogil=True)
def _dryden_block(rows, states, Phi_d, noise_factor, output_matrix, means, noise, cursor, out):
    """`dryden_step` out.shape[1] times for each row rows[k]: states (N, 5) in place, winds into
    out[k] (len(rows), n, 3), the noise of row i taken from noise[i, cursor[i]:] (advanced)."""
    new = np.empty(states.shape[1])
    for k in range(rows.shape[0]):
        i = rows[k]
        for s in range(out.shape[1]):
            dryden_step_at(states, i, Phi_d, noise_factor, output_matrix, means, noise, cursor[i], out, k, s, new)
            cursor[i] += 1


def _psd_factor(covariance: np.ndarray) -> np.ndarray:
    """G with G G^T = covariance, for a symmetric positive semi-definite matrix.

    An eigen factor rather than Cholesky: the smallest eigenvalue of Q_d scales like dt^3 and can
    round to a tiny negative number, which Cholesky rejects; here it is clipped to zero.
    """
    eigenvalues, eigenvectors = np.linalg.eigh(covariance)
    return eigenvectors * np.sqrt(np.clip(eigenvalues, 0.0, None))


class DrydenTurbulence:
    """Dryden turbulence (MIL-F-8785C / MIL-HDBK-1797), optionally about a mean wind.

    Give either ``sigmas`` and ``scale_lengths`` explicitly, or ``altitude_m`` and
    ``wind_speed_20ft`` for the low-altitude model (:func:`low_altitude_turbulence`).

    The forming filters (:func:`dryden_state_space`) map distance to time through the frozen
    turbulence hypothesis at the reference airspeed V. Near hover the vehicle's own speed is
    negligible and the turbulence is convected past it by the mean wind, so by default
    V = max(|mean_wind|, min_airspeed); ``airspeed`` overrides |mean_wind| (V = max(airspeed,
    min_airspeed)). The floor keeps the time constants L / V finite when there is no mean wind.

    The filters are discretised exactly (:func:`van_loan_discretize`), so the samples have
    standard deviation sigma and the Dryden autocorrelation at any ``dt``; the state is drawn
    from the stationary distribution at reset, so the process is stationary from t = 0. The
    turbulence noise for an episode comes from a generator seeded from ``rng`` in ``reset``: the
    turbulence depends only on the state of ``rng`` at reset, not on other draws during the
    episode.

    Turbulence axes: u along the horizontal direction of ``mean_wind`` (+i if it has none),
    v horizontal and 90 degrees from u toward +j, w along +k (down). The returned wind is
    ``mean_wind + axes @ C @ state`` at every point.

    Args:
        sigmas: (sigma_u, sigma_v, sigma_w) intensities, each in [0, 150] [m/s] (``bounds.MAX_WIND_SPEED``).
        scale_lengths: (L_u, L_v, L_w), each >= MIN_SCALE_LENGTH = 0.01 [m].
        altitude_m: height above ground for the low-altitude model [m].
        wind_speed_20ft: W_20, mean wind speed at 20 ft for the low-altitude model [m/s].
        airspeed: reference airspeed V before the floor, >= 0 [m/s]; default |mean_wind|.
        min_airspeed: floor on V, > 0 [m/s].
        mean_wind: mean inertial wind added to the turbulence, shape (3,), speed <= 150 m/s [m/s].

    Attributes:
        sigmas, scale_lengths: resolved (u, v, w) intensities [m/s] and lengths [m], shape (3,).
        reference_airspeed: V [m/s].
        A, B, C: continuous realisation, shapes (5, 5), (5, 3), (3, 5); C gives (u, v, w).
        axes: columns are the inertial unit vectors of u, v, w, shape (3, 3).
        output_matrix: ``axes @ C``, state to inertial turbulence, shape (3, 5).
        Phi_d: state transition over dt, e^{A dt}, shape (5, 5); set by ``reset``.
        Q_d: covariance of the discrete process noise, shape (5, 5); set by ``reset``.
        noise_factor: G with G G^T = Q_d, shape (5, 5); set by ``reset``.
        stationary_covariance: P = Phi_d P Phi_d^T + Q_d, shape (5, 5); set by ``reset``.
        state: filter state x_k, shape (5,); the step is x_{k+1} = Phi_d x_k + G xi_k with
            xi_k ~ N(0, I_5).
        noise_rng: the generator of this episode's xi_k, seeded from ``rng`` in ``reset``.
    """

    def __init__(
        self,
        sigmas: Sequence[float] | None = None,
        scale_lengths: Sequence[float] | None = None,
        *,
        altitude_m: float | None = None,
        wind_speed_20ft: float | None = None,
        airspeed: float | None = None,
        min_airspeed: float = 1.0,
        mean_wind: Sequence[float] = (0.0, 0.0, 0.0),
    ) -> None:
        explicit = sigmas is not None or scale_lengths is not None
        low_altitude = altitude_m is not None or wind_speed_20ft is not None
        if explicit == low_altitude:
            raise ValueError(
                "give either sigmas and scale_lengths, or altitude_m and wind_speed_20ft, got "
                f"sigmas={sigmas!r}, scale_lengths={scale_lengths!r}, altitude_m={altitude_m!r}, "
                f"wind_speed_20ft={wind_speed_20ft!r}"
            )
        if explicit:
            if sigmas is None or scale_lengths is None:
                raise ValueError(
                    "sigmas and scale_lengths must be given together, got "
                    f"sigmas={sigmas!r}, scale_lengths={scale_lengths!r}"
                )
            self.sigmas = vector3("sigmas", sigmas)
            if np.any(self.sigmas < 0.0):
                raise ValueError(f"sigmas must be >= 0, got {sigmas!r}")
            self.scale_lengths = vector3("scale_lengths", scale_lengths)
            if np.any(self.scale_lengths < MIN_SCALE_LENGTH):
                raise ValueError(f"scale_lengths must be >= {MIN_SCALE_LENGTH} m, got {scale_lengths!r}")
        else:
            if altitude_m is None or wind_speed_20ft is None:
                raise ValueError(
                    "altitude_m and wind_speed_20ft must be given together, got "
                    f"altitude_m={altitude_m!r}, wind_speed_20ft={wind_speed_20ft!r}"
                )
            self.sigmas, self.scale_lengths = low_altitude_turbulence(altitude_m, wind_speed_20ft)
        if np.any(self.sigmas > MAX_WIND_SPEED):
            raise ValueError(
                f"sigmas must be <= {MAX_WIND_SPEED:g} m/s (uav_payload_env.bounds), got {self.sigmas.tolist()}"
            )
        self._spec: dict[str, Any] = (
            {"sigmas": self.sigmas.tolist(), "scale_lengths": self.scale_lengths.tolist()}
            if explicit
            else {"altitude_m": float(altitude_m), "wind_speed_20ft": float(wind_speed_20ft)}
        )
        self.airspeed = None if airspeed is None else nonnegative("airspeed", airspeed)
        self.min_airspeed = positive("min_airspeed", min_airspeed)
        self.mean_wind = wind_vector("mean_wind", mean_wind)

        convection_speed = float(np.linalg.norm(self.mean_wind)) if self.airspeed is None else self.airspeed
        self.reference_airspeed = max(convection_speed, self.min_airspeed)
        self.A, self.B, self.C = dryden_state_space(self.sigmas, self.scale_lengths, self.reference_airspeed)
        horizontal = math.hypot(self.mean_wind[0], self.mean_wind[1])
        u_axis = (
            np.array([self.mean_wind[0] / horizontal, self.mean_wind[1] / horizontal, 0.0])
            if horizontal > 0.0
            else np.array([1.0, 0.0, 0.0])
        )
        v_axis = np.array([-u_axis[1], u_axis[0], 0.0])
        self.axes = np.column_stack([u_axis, v_axis, [0.0, 0.0, 1.0]])
        self.output_matrix = self.axes @ self.C
        self.Phi_d: np.ndarray | None = None
        self.Q_d: np.ndarray | None = None
        self.noise_factor: np.ndarray | None = None
        self.stationary_covariance: np.ndarray | None = None
        self.state: np.ndarray | None = None
        self.noise_rng: np.random.Generator | None = None
        self._step = 0

    def reset(self, rng: np.random.Generator, dt: float) -> None:
        """Discretise for ``dt`` and draw a stationary initial state. See WindModel.reset."""
        dt = check_dt(dt)
        if getattr(self, "_discretized_dt", None) != dt:  # deterministic: computed once per dt
            self.dt = dt
            noise_covariance = self.B @ (_NOISE_INTENSITY * self.B.T)
            self.Phi_d, self.Q_d = van_loan_discretize(self.A, noise_covariance, self.dt)
            self.noise_factor = _psd_factor(self.Q_d)
            P = scipy.linalg.solve_discrete_lyapunov(self.Phi_d, self.Q_d)
            self.stationary_covariance = 0.5 * (P + P.T)
            self._initial_factor = _psd_factor(self.stationary_covariance)
            self._discretized_dt = dt
        self.noise_rng = np.random.default_rng(rng.integers(0, 2**63))
        self.state = self._initial_factor @ self.noise_rng.standard_normal(5)
        self._step = 0

    def sample(self, t: float, positions: np.ndarray) -> np.ndarray:
        """Wind at step k = t / dt at every point, then advance the state one step of dt.

        Raises:
            RuntimeError: before ``reset``.
            ValueError: if ``t`` is not the next step time k dt (each call advances the
                turbulence by dt, so a skipped or repeated call would desynchronise it).
        """
        if self.state is None:
            raise RuntimeError("DrydenTurbulence.sample called before reset")
        n_points = num_points(positions)
        expected_t = self._step * self.dt
        if not math.isclose(t, expected_t, rel_tol=1e-9, abs_tol=1e-6 * self.dt):
            raise ValueError(
                f"t must be the next step time {expected_t!r} (call sample once per step of "
                f"dt={self.dt!r} from t=0), got {t!r}"
            )
        wind = np.empty(3)
        dryden_step(
            self.state,
            self.Phi_d,
            self.noise_factor,
            self.output_matrix,
            self.mean_wind,
            self.noise_rng.standard_normal(5),
            wind,
        )
        self._step += 1
        return np.tile(wind, (n_points, 1))

    def batch(self, n: int) -> WindBatch:
        """See :class:`BatchableWind`."""
        return DrydenBatch(n)

    def to_dict(self) -> dict:
        """Constructor parameters, plus the resolved values under ``derived`` (for the record)."""
        return {
            "type": "dryden",
            **self._spec,
            "airspeed": self.airspeed,
            "min_airspeed": self.min_airspeed,
            "mean_wind": self.mean_wind.tolist(),
            "derived": {
                "sigmas": self.sigmas.tolist(),
                "scale_lengths": self.scale_lengths.tolist(),
                "reference_airspeed": self.reference_airspeed,
            },
        }


class DrydenBatch:
    """N `DrydenTurbulence` models with the same filter (the same spec and dt); the batch holds
    the filter states once loaded (the models' own ``state`` is not advanced).

    Each row's noise is drawn from its model's generator a block of steps at a time and used in
    order: the same numbers as one draw per step (a generator's standard normals do not depend on
    how the draws are split), at one generator call per row per block (up to 1,000 steps, fewer
    for large N: about 40 MB of noise in all).
    """

    def __init__(self, n: int) -> None:
        self.state = np.zeros((n, 5))
        self.mean_wind = np.zeros((n, 3))
        self.noise_rngs: list[np.random.Generator | None] = [None] * n
        self.filter: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # Phi_d, G, axes @ C
        block = max(8, min(1000, 1_000_000 // n))
        self.noise = np.zeros((n, block, 5))
        self.cursor = np.full(n, block, dtype=np.int64)  # noise[i, cursor[i]] is row i's next

    def load(self, i: int, model: WindModel) -> bool:
        if type(model) is not DrydenTurbulence:
            return False
        matrices = (model.Phi_d, model.noise_factor, model.output_matrix)
        if self.filter is None:
            self.filter = matrices
        elif not all(np.array_equal(a, b) for a, b in zip(self.filter, matrices, strict=True)):
            return False
        self.state[i] = model.state
        self.mean_wind[i] = model.mean_wind
        self.noise_rngs[i] = model.noise_rng
        self.cursor[i] = self.noise.shape[1]  # nothing drawn from the new generator yet
        return True

    def refill(self, i: int, n_steps: int) -> None:
        """Row i's unused noise moved to the front and the rest of its block drawn (n_steps ready)."""
        if n_steps > self.noise.shape[1]:  # a larger block for all rows, each row's unused noise at its end
            old = self.noise.shape[1]
            grown = np.zeros((self.noise.shape[0], n_steps, 5))
            grown[:, n_steps - old :] = self.noise
            self.noise = grown
            self.cursor += n_steps - old
        block = self.noise.shape[1]
        left = block - self.cursor[i]
        self.noise[i, :left] = self.noise[i, self.cursor[i] :].copy()
        self.noise[i, left:] = self.noise_rngs[i].standard_normal((block - left, 5))
        self.cursor[i] = 0

    def sample(self, rows: np.ndarray, first_step: np.ndarray, n_steps: int) -> np.ndarray:
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        for i in rows[self.cursor[rows] + n_steps > self.noise.shape[1]]:
            self.refill(int(i), n_steps)
        out = np.empty((rows.size, n_steps, 3))
        _dryden_block(rows, self.state, *self.filter, self.mean_wind, self.noise, self.cursor, out)
        return out
