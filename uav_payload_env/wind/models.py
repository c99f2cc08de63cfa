"""Wind-field scenarios: constant, random constant, discrete 1-cosine gusts, Dryden turbulence.

Every model follows the :class:`WindModel` protocol (a wind is ``t, positions -> velocity``):
``reset(rng, dt)`` starts an episode and draws every random quantity from ``rng`` only,
``sample(t, positions)`` is called once per simulation step at ``t = 0, dt, 2 dt, ...`` and
``to_dict()`` describes the model for run records; ``make_wind(model.to_dict())`` rebuilds it.
A model may also provide ``batch(n)`` (the :class:`BatchableWind` protocol): a :class:`WindBatch`
that holds the per-episode values of N copies of the model and samples all of them for a block of
steps at once, with the same arithmetic as ``sample`` (the vector environment uses it through
``wind.batched.BatchedWindSampler``). A new model is added here, with its batch next to it.

Frame: inertial (i, j, k) with k pointing DOWN, so an updraft has a negative k component.
Headings are measured from +i toward +j. All quantities are SI (m, s, m/s) unless a name says
otherwise (``_deg``, ``_ft``).

The fields are spatially uniform: every point receives the same velocity. The smallest turbulence
scale length used here (L_w, about the altitude, metres to hundreds of metres) is much longer than
the UAV-to-payload distance, so the spatial gradient across the vehicle is neglected.
"""

from __future__ import annotations

import copy
import math
import warnings
from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numba
import numpy as np
import scipy.linalg

from ..bounds import MAX_GUSTS, MAX_WIND_SPEED

__all__ = [
    "KNOT",
    "MIN_SCALE_LENGTH",
    "WIND_PRESETS",
    "BatchableWind",
    "ConstantWind",
    "DiscreteGust",
    "DrydenTurbulence",
    "RandomConstantWind",
    "SumWind",
    "WindBatch",
    "WindModel",
    "dryden_state_space",
    "low_altitude_turbulence",
    "make_wind",
    "van_loan_discretize",
]

KNOT = 1852.0 / 3600.0  # m/s per knot (exact)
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


@runtime_checkable
class WindModel(Protocol):
    """Interface of every wind model (structural: any object with these methods is one)."""

    def reset(self, rng: np.random.Generator, dt: float) -> None:
        """Start a new episode.

        Draws all per-episode random parameters from ``rng`` (never the global ``np.random``),
        initialises filter states (turbulence starts in its stationary distribution) and
        remembers ``dt``.

        Args:
            rng: the episode's random generator.
            dt: fixed time between consecutive ``sample`` calls [s].
        """
        ...

    def sample(self, t: float, positions: np.ndarray) -> np.ndarray:
        """Wind velocity at time ``t`` at each point.

        Called once per simulation step at ``t = 0, dt, 2 dt, ...`` in order after ``reset``;
        stochastic models advance their state by exactly one step of ``dt`` per call.

        Args:
            t: time since the start of the episode [s].
            positions: inertial positions of the points, shape (n, 3) [m].

        Returns:
            Inertial wind velocity at each point, shape (n, 3) [m/s].
        """
        ...

    def to_dict(self) -> dict:
        """JSON-serialisable description (``type`` plus constructor parameters)."""
        ...


class WindBatch(Protocol):
    """The per-episode values of N wind models of one structure, sampled together.

    Row i stands for the model of environment i; ``load`` reads it after that model's reset.
    """

    def load(self, i: int, model: WindModel) -> bool:
        """Copy environment i's model (just reset) into row i.

        Returns:
            False if this batch cannot hold the model (another type or shape): the caller then
            samples that model through its own ``sample``.
        """
        ...

    def sample(self, rows: np.ndarray, first_step: np.ndarray, n_steps: int) -> np.ndarray:
        """Winds of the given rows at steps first_step[r], ..., first_step[r] + n_steps - 1.

        Equal to ``n_steps`` calls of each model's ``sample`` at t = step * dt (the same bits),
        and advances the stochastic models by ``n_steps`` steps as those calls would.

        Args:
            rows: environment indices, shape (r,), int.
            first_step: simulation step of each row's first sample, shape (r,), int.
            n_steps: steps per row.

        Returns:
            Uniform wind velocity of each row and step, shape (r, n_steps, 3) [m/s].
        """
        ...


@runtime_checkable
class BatchableWind(Protocol):
    """A wind model that can be sampled for N environments at once."""

    def batch(self, n: int) -> WindBatch:
        """An empty batch of n rows for copies of this model (rows filled by ``WindBatch.load``)."""
        ...


# ---------------------------------------------------------------------------------------------
# Argument validation
# ---------------------------------------------------------------------------------------------


def _finite_float(name: str, value: Any) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(number):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return number


def _nonnegative(name: str, value: Any) -> float:
    number = _finite_float(name, value)
    if number < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return number


def _positive(name: str, value: Any) -> float:
    number = _finite_float(name, value)
    if number <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return number


def _vector3(name: str, value: Any) -> np.ndarray:
    try:
        vector = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a sequence of 3 real numbers, got {value!r}") from None
    if vector.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {value!r}")
    if not np.all(np.isfinite(vector)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return vector


def _interval(name: str, value: Any, minimum: float | None = None, maximum: float | None = None) -> tuple[float, float]:
    """A closed interval (low, high) within [minimum, maximum]; a single number means (x, x)."""
    if isinstance(value, (Sequence, np.ndarray)) and not isinstance(value, str):
        if len(value) != 2:
            raise ValueError(f"{name} must be a number or a (low, high) pair, got {value!r}")
        low = _finite_float(name, value[0])
        high = _finite_float(name, value[1])
    else:
        low = high = _finite_float(name, value)
    if low > high:
        raise ValueError(f"{name} must satisfy low <= high, got {value!r}")
    if minimum is not None and low < minimum:
        raise ValueError(f"{name} must lie in [{minimum}, inf), got {value!r}")
    if maximum is not None and max(abs(low), abs(high)) > maximum:
        raise ValueError(f"{name} must lie within +-{maximum:g} (uav_payload_env.bounds), got {value!r}")
    return low, high


def _wind_vector(name: str, value: Any) -> np.ndarray:
    """A finite 3-vector [m/s] of speed at most MAX_WIND_SPEED, or ValueError naming ``name``."""
    vector = _vector3(name, value)
    speed = math.hypot(*vector)  # no overflow in the squares
    if speed > MAX_WIND_SPEED:
        raise ValueError(
            f"{name} must have a speed <= {MAX_WIND_SPEED:g} m/s (uav_payload_env.bounds), got {speed:.3g} m/s"
        )
    return vector


def _check_dt(dt: Any) -> float:
    return _positive("dt", dt)


def _num_points(positions: np.ndarray) -> int:
    shape = np.shape(positions)
    if len(shape) != 2 or shape[1] != 3:
        raise ValueError(f"positions must have shape (n, 3), got shape {shape}")
    return shape[0]


def _uniform_field(velocity: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """The same velocity (3,) at each of the points, as a fresh (n, 3) array."""
    return np.tile(velocity, (_num_points(positions), 1))


def _horizontal_unit(heading_deg: float) -> np.ndarray:
    """Unit vector in the i-j plane at ``heading_deg`` from +i toward +j, shape (3,)."""
    heading = math.radians(heading_deg)
    return np.array([math.cos(heading), math.sin(heading), 0.0])


# ---------------------------------------------------------------------------------------------
# Constant and random constant wind
# ---------------------------------------------------------------------------------------------


class ConstantWind:
    """Uniform, steady wind, the paper's Section 4 scenario by default.

    Args:
        velocity: inertial wind velocity (i, j, k), k down, shape (3,), speed <= 150 m/s
            (``bounds.MAX_WIND_SPEED``) [m/s].
    """

    time_invariant = True  # sample() returns the same field all episode: callers may cache it

    def __init__(self, velocity: Sequence[float] = (2.0, 1.0, 0.0)) -> None:
        self.velocity = _wind_vector("velocity", velocity)

    def reset(self, rng: np.random.Generator, dt: float) -> None:
        """Nothing is random; only ``dt`` is validated. See :meth:`WindModel.reset`."""
        self.dt = _check_dt(dt)

    def sample(self, t: float, positions: np.ndarray) -> np.ndarray:
        """``velocity`` at every point, shape (n, 3) [m/s]."""
        return _uniform_field(self.velocity, positions)

    def batch(self, n: int) -> WindBatch:
        """See :class:`BatchableWind`."""
        return _SteadyWindBatch(ConstantWind, n)

    def to_dict(self) -> dict:
        return {"type": "constant", "velocity": self.velocity.tolist()}


class RandomConstantWind:
    """Steady uniform wind whose speed, heading and vertical part are drawn once per episode.

    Per episode, in this order: horizontal speed ~ U(speed_range), heading ~ U(direction_range_deg)
    (from +i toward +j), vertical component ~ U(vertical_range) (k down, so negative is an
    updraft). The wind is ``speed * (cos h, sin h, 0) + (0, 0, vertical)``. Each range is a
    ``(low, high)`` pair or a single number for a fixed value.

    Args:
        speed_range: horizontal speed range [m/s], 0 <= low <= high <= 150 (``bounds.MAX_WIND_SPEED``).
        direction_range_deg: heading range [deg].
        vertical_range: vertical (k) component range [m/s], within +-150.

    Attributes:
        velocity: this episode's wind, shape (3,) [m/s]; set by ``reset``.
    """

    time_invariant = True  # constant within an episode once reset

    def __init__(
        self,
        speed_range: Sequence[float] | float = (0.0, 8.0),
        direction_range_deg: Sequence[float] | float = (0.0, 360.0),
        vertical_range: Sequence[float] | float = (0.0, 0.0),
    ) -> None:
        self.speed_range = _interval("speed_range", speed_range, minimum=0.0, maximum=MAX_WIND_SPEED)
        self.direction_range_deg = _interval("direction_range_deg", direction_range_deg)
        self.vertical_range = _interval("vertical_range", vertical_range, maximum=MAX_WIND_SPEED)
        self.velocity: np.ndarray | None = None

    def reset(self, rng: np.random.Generator, dt: float) -> None:
        """Draw this episode's wind from ``rng``. See :meth:`WindModel.reset`."""
        self.dt = _check_dt(dt)
        speed = rng.uniform(*self.speed_range)
        heading_deg = rng.uniform(*self.direction_range_deg)
        vertical = rng.uniform(*self.vertical_range)
        self.velocity = speed * _horizontal_unit(heading_deg)
        self.velocity[2] = vertical

    def sample(self, t: float, positions: np.ndarray) -> np.ndarray:
        """This episode's wind at every point, shape (n, 3) [m/s]."""
        if self.velocity is None:
            raise RuntimeError("RandomConstantWind.sample called before reset")
        return _uniform_field(self.velocity, positions)

    def batch(self, n: int) -> WindBatch:
        """See :class:`BatchableWind`."""
        return _SteadyWindBatch(RandomConstantWind, n)

    def to_dict(self) -> dict:
        return {
            "type": "random_constant",
            "speed_range": list(self.speed_range),
            "direction_range_deg": list(self.direction_range_deg),
            "vertical_range": list(self.vertical_range),
        }


class _SteadyWindBatch:
    """N steady winds of one class (each with its ``velocity`` for the episode)."""

    def __init__(self, kind: type, n: int) -> None:
        self.kind = kind
        self.velocity = np.zeros((n, 3))

    def load(self, i: int, model: WindModel) -> bool:
        if type(model) is not self.kind:
            return False
        self.velocity[i] = model.velocity
        return True

    def sample(self, rows: np.ndarray, first_step: np.ndarray, n_steps: int) -> np.ndarray:
        return np.broadcast_to(self.velocity[rows][:, None, :], (rows.size, n_steps, 3))


# ---------------------------------------------------------------------------------------------
# Discrete gusts
# ---------------------------------------------------------------------------------------------


@numba.njit(cache=True, nogil=True, inline="always")
def _gust_speed(t, amplitude, onset, duration):
    """Speed v_g(t) of one gust (class docstring of DiscreteGust) [m/s]."""
    phase = (t - onset) / duration
    if phase >= 0.0 and phase <= 1.0:
        return 0.5 * amplitude * (1.0 - math.cos(2.0 * math.pi * phase))
    return 0.0


@numba.njit(cache=True, nogil=True)
def _gust_speeds_into(t, amplitudes, onsets, durations, out):
    for g in range(amplitudes.shape[0]):
        out[g] = _gust_speed(t, amplitudes[g], onsets[g], durations[g])


@numba.njit(cache=True, nogil=True, inline="always")
def _gust_wind_at(t, amplitudes, onsets, durations, directions, i, out, k, s):
    """The sum of the gusts of row i at time t, sum_g v_g(t) direction_g, into out[k, s] (3,)
    [m/s]; amplitudes, onsets, durations (N, G), directions (N, G, 3)."""
    for c in range(3):
        out[k, s, c] = 0.0
    for g in range(amplitudes.shape[1]):
        speed = _gust_speed(t, amplitudes[i, g], onsets[i, g], durations[i, g])
        for c in range(3):
            out[k, s, c] += speed * directions[i, g, c]


@numba.njit(cache=True, nogil=True)
def _gust_wind_into(t, amplitudes, onsets, durations, directions, out):
    """`_gust_wind_at` for one model: amplitudes, onsets, durations (G,), directions (G, 3), out (3,)."""
    _gust_wind_at(
        t, amplitudes[None, :], onsets[None, :], durations[None, :], directions[None, :, :], 0, out[None, None, :], 0, 0
    )  # fmt: skip


@numba.njit(cache=True, nogil=True)
def _gust_block(rows, first_step, dt, amplitudes, onsets, durations, directions, out):
    """`_gust_wind_at` at steps first_step[k] + s (times (first_step[k] + s) dt) of row rows[k],
    into out[k, s] (len(rows), n, 3)."""
    for k in range(rows.shape[0]):
        for s in range(out.shape[1]):
            _gust_wind_at((first_step[k] + s) * dt, amplitudes, onsets, durations, directions, rows[k], out, k, s)


class DiscreteGust:
    """Horizontal "1 - cosine" discrete gusts (MIL-F-8785C), uniform in space.

    Gust g has amplitude V_m [m/s], horizontal heading h (from +i toward +j), onset t0 [s] and
    duration T [s]; its velocity is ``v_g(t) (cos h, sin h, 0)`` with

        v_g(t) = V_m / 2 * (1 - cos(2 pi (t - t0) / T))   for t0 <= t <= t0 + T,
        v_g(t) = 0                                          otherwise,

    which rises from zero to V_m at t0 + T/2 and returns to zero, with a continuous first
    derivative (zero at both ends). The wind is the sum over the gusts (they may overlap).

    MIL-F-8785C gives the gust as a function of distance: it ramps to V_m over the gust length
    d_m and is crossed at the airspeed V. The profile here is that ramp mirrored at its peak, so
    a gust of length d_m convected past the vehicle at speed V lasts T = 2 d_m / V. A hovering
    vehicle has no airspeed of its own, so the gust is parameterised directly by its duration T.

    Per episode and per gust, in this order: V_m ~ U(amplitude_range), heading ~
    U(direction_range_deg), t0 ~ U(onset_range), T ~ U(duration_range). A range may be a single
    number for a fixed value.

    Args:
        amplitude_range: peak speed range V_m [m/s], 0 <= low <= high <= 150 (``bounds.MAX_WIND_SPEED``).
        onset_range: onset time range t0 [s], low >= 0.
        duration_range: duration range T [s], low > 0.
        direction_range_deg: heading range [deg].
        n_gusts: number of gusts per episode, 1 <= n_gusts <= 1000 (``bounds.MAX_GUSTS``).

    Attributes:
        amplitudes, headings_deg, onsets, durations: this episode's gusts, each shape (n_gusts,)
            [m/s, deg, s, s]; set by ``reset``.
    """

    def __init__(
        self,
        amplitude_range: Sequence[float] | float = (3.0, 6.0),
        onset_range: Sequence[float] | float = (2.0, 12.0),
        duration_range: Sequence[float] | float = (0.5, 2.0),
        direction_range_deg: Sequence[float] | float = (0.0, 360.0),
        n_gusts: int = 1,
    ) -> None:
        self.amplitude_range = _interval("amplitude_range", amplitude_range, minimum=0.0, maximum=MAX_WIND_SPEED)
        self.onset_range = _interval("onset_range", onset_range, minimum=0.0)
        self.duration_range = _interval("duration_range", duration_range, minimum=0.0)
        if self.duration_range[0] <= 0.0:
            raise ValueError(f"duration_range must be > 0, got {duration_range!r}")
        self.direction_range_deg = _interval("direction_range_deg", direction_range_deg)
        if isinstance(n_gusts, bool) or not isinstance(n_gusts, (int, np.integer)) or n_gusts < 1:
            raise ValueError(f"n_gusts must be an integer >= 1, got {n_gusts!r}")
        if n_gusts > MAX_GUSTS:
            raise ValueError(f"n_gusts must be <= {MAX_GUSTS} (uav_payload_env.bounds), got {n_gusts!r}")
        self.n_gusts = int(n_gusts)
        self.amplitudes: np.ndarray | None = None
        self.headings_deg: np.ndarray | None = None
        self.onsets: np.ndarray | None = None
        self.durations: np.ndarray | None = None
        self._directions = np.zeros((self.n_gusts, 3))

    def reset(self, rng: np.random.Generator, dt: float) -> None:
        """Draw this episode's gusts from ``rng``. See :meth:`WindModel.reset`."""
        self.dt = _check_dt(dt)
        draws = np.array(
            [
                [
                    rng.uniform(*self.amplitude_range),
                    rng.uniform(*self.direction_range_deg),
                    rng.uniform(*self.onset_range),
                    rng.uniform(*self.duration_range),
                ]
                for _ in range(self.n_gusts)
            ]
        )
        self.amplitudes, self.headings_deg, self.onsets, self.durations = draws.T.copy()
        self._directions = np.array([_horizontal_unit(h) for h in self.headings_deg])

    def gust_speeds(self, t: float) -> np.ndarray:
        """Speed v_g(t) of each gust at time ``t``, shape (n_gusts,) [m/s]."""
        if self.amplitudes is None:
            raise RuntimeError("DiscreteGust used before reset")
        out = np.empty(self.n_gusts)
        _gust_speeds_into(float(t), self.amplitudes, self.onsets, self.durations, out)
        return out

    def sample(self, t: float, positions: np.ndarray) -> np.ndarray:
        """Sum of the gusts at time ``t`` at every point, shape (n, 3) [m/s].

        Compiled (`_gust_wind_into`), as the vector env's batch, so both give the same bits."""
        if self.amplitudes is None:
            raise RuntimeError("DiscreteGust used before reset")
        wind = np.empty(3)
        _gust_wind_into(float(t), self.amplitudes, self.onsets, self.durations, self._directions, wind)
        return _uniform_field(wind, positions)

    def batch(self, n: int) -> WindBatch:
        """See :class:`BatchableWind`."""
        return _GustBatch(n, self.n_gusts)

    def to_dict(self) -> dict:
        return {
            "type": "discrete_gust",
            "amplitude_range": list(self.amplitude_range),
            "onset_range": list(self.onset_range),
            "duration_range": list(self.duration_range),
            "direction_range_deg": list(self.direction_range_deg),
            "n_gusts": self.n_gusts,
        }


class _GustBatch:
    """N `DiscreteGust` models with the same number of gusts."""

    def __init__(self, n: int, n_gusts: int) -> None:
        self.n_gusts = n_gusts
        self.amplitudes = np.zeros((n, n_gusts))
        self.onsets = np.zeros((n, n_gusts))
        self.durations = np.ones((n, n_gusts))
        self.directions = np.zeros((n, n_gusts, 3))
        self.dt = 0.0

    def load(self, i: int, model: WindModel) -> bool:
        if type(model) is not DiscreteGust or model.n_gusts != self.n_gusts:
            return False
        self.amplitudes[i] = model.amplitudes
        self.onsets[i] = model.onsets
        self.durations[i] = model.durations
        self.directions[i] = model._directions
        self.dt = model.dt
        return True

    def sample(self, rows: np.ndarray, first_step: np.ndarray, n_steps: int) -> np.ndarray:
        out = np.empty((rows.size, n_steps, 3))
        _gust_block(
            np.ascontiguousarray(rows, dtype=np.int64), np.ascontiguousarray(first_step, dtype=np.int64), self.dt,
            self.amplitudes, self.onsets, self.durations, self.directions, out,
        )  # fmt: skip
        return out


# ---------------------------------------------------------------------------------------------
# Dryden turbulence
# ---------------------------------------------------------------------------------------------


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
    altitude_m = _positive("altitude_m", altitude_m)
    wind_speed_20ft = _nonnegative("wind_speed_20ft", wind_speed_20ft)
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
    (`_dryden_step_at`, which the batch calls on its rows).
    """
    # Views with a leading axis (any layout: a strided state is updated in place too).
    _dryden_step_at(
        state[None, :], 0, Phi_d, noise_factor, output_matrix, mean_wind[None, :], xi[None, None, :], 0,
        wind_out[None, None, :], 0, 0, np.empty(state.shape[0]),
    )  # fmt: skip


@numba.njit(cache=True, nogil=True, inline="always")
def _dryden_step_at(states, i, Phi_d, noise_factor, output_matrix, means, noise, j, winds, k, s, new):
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
            _dryden_step_at(states, i, Phi_d, noise_factor, output_matrix, means, noise, cursor[i], out, k, s, new)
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
            self.sigmas = _vector3("sigmas", sigmas)
            if np.any(self.sigmas < 0.0):
                raise ValueError(f"sigmas must be >= 0, got {sigmas!r}")
            self.scale_lengths = _vector3("scale_lengths", scale_lengths)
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
        self.airspeed = None if airspeed is None else _nonnegative("airspeed", airspeed)
        self.min_airspeed = _positive("min_airspeed", min_airspeed)
        self.mean_wind = _wind_vector("mean_wind", mean_wind)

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
        self._noise_rng: np.random.Generator | None = None
        self._step = 0

    def reset(self, rng: np.random.Generator, dt: float) -> None:
        """Discretise for ``dt`` and draw a stationary initial state. See WindModel.reset."""
        dt = _check_dt(dt)
        if getattr(self, "_discretized_dt", None) != dt:  # deterministic: computed once per dt
            self.dt = dt
            noise_covariance = self.B @ (_NOISE_INTENSITY * self.B.T)
            self.Phi_d, self.Q_d = van_loan_discretize(self.A, noise_covariance, self.dt)
            self.noise_factor = _psd_factor(self.Q_d)
            P = scipy.linalg.solve_discrete_lyapunov(self.Phi_d, self.Q_d)
            self.stationary_covariance = 0.5 * (P + P.T)
            self._initial_factor = _psd_factor(self.stationary_covariance)
            self._discretized_dt = dt
        self._noise_rng = np.random.default_rng(rng.integers(0, 2**63))
        self.state = self._initial_factor @ self._noise_rng.standard_normal(5)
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
        n_points = _num_points(positions)
        expected_t = self._step * self.dt
        if not math.isclose(t, expected_t, rel_tol=1e-9, abs_tol=1e-6 * self.dt):
            raise ValueError(
                f"t must be the next step time {expected_t!r} (call sample once per step of "
                f"dt={self.dt!r} from t=0), got {t!r}"
            )
        wind = np.empty(3)
        dryden_step(
            self.state, self.Phi_d, self.noise_factor, self.output_matrix, self.mean_wind,
            self._noise_rng.standard_normal(5), wind,
        )  # fmt: skip
        self._step += 1
        return np.tile(wind, (n_points, 1))

    def batch(self, n: int) -> WindBatch:
        """See :class:`BatchableWind`."""
        return _DrydenBatch(n)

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


class _DrydenBatch:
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
        self.noise_rngs[i] = model._noise_rng
        self.cursor[i] = self.noise.shape[1]  # nothing drawn from the new generator yet
        return True

    def _refill(self, i: int, n_steps: int) -> None:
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
            self._refill(int(i), n_steps)
        out = np.empty((rows.size, n_steps, 3))
        _dryden_block(rows, self.state, *self.filter, self.mean_wind, self.noise, self.cursor, out)
        return out


# ---------------------------------------------------------------------------------------------
# Sum and factory
# ---------------------------------------------------------------------------------------------


class SumWind:
    """Sum of wind models: each is reset with the same ``rng`` in order, then sampled and added.

    Args:
        *models: one or more wind models.
    """

    def __init__(self, *models: WindModel) -> None:
        if not models:
            raise ValueError("models must contain at least one wind model, got none")
        for model in models:
            if not isinstance(model, WindModel):
                raise ValueError(f"models must be wind models, got {model!r}")
        self.models = tuple(models)
        self.time_invariant = all(getattr(m, "time_invariant", False) for m in self.models)

    def reset(self, rng: np.random.Generator, dt: float) -> None:
        """Reset each component with ``rng`` in order. See :meth:`WindModel.reset`."""
        dt = _check_dt(dt)
        for model in self.models:
            model.reset(rng, dt)

    def sample(self, t: float, positions: np.ndarray) -> np.ndarray:
        """Sum of the components' samples, shape (n, 3) [m/s]."""
        total = self.models[0].sample(t, positions)
        for model in self.models[1:]:
            total = total + model.sample(t, positions)
        return total

    def batch(self, n: int) -> WindBatch | None:
        """See :class:`BatchableWind`; None when a component has no batch."""
        if not all(isinstance(model, BatchableWind) for model in self.models):
            return None
        return _SumBatch([model.batch(n) for model in self.models])

    def to_dict(self) -> dict:
        return {"type": "sum", "components": [model.to_dict() for model in self.models]}


class _SumBatch:
    """N `SumWind` models with the same components: the component batches, added in order."""

    def __init__(self, parts: list) -> None:
        self.parts = parts

    def load(self, i: int, model: WindModel) -> bool:
        if type(model) is not SumWind or len(model.models) != len(self.parts):
            return False
        return all([part.load(i, component) for part, component in zip(self.parts, model.models, strict=True)])

    def sample(self, rows: np.ndarray, first_step: np.ndarray, n_steps: int) -> np.ndarray:
        total = np.array(self.parts[0].sample(rows, first_step, n_steps))
        for part in self.parts[1:]:
            total = total + part.sample(rows, first_step, n_steps)
        return total


# MIL-F-8785C turbulence categories by the wind speed at 20 ft: light 15 kt, moderate 30 kt.
_LIGHT_W20 = 15.0 * KNOT  # 7.717 m/s
_MODERATE_W20 = 30.0 * KNOT  # 15.433 m/s
_PRESET_ALTITUDE_M = 10.0

WIND_PRESETS: dict[str, dict] = {
    "none": {"type": "constant", "velocity": [0.0, 0.0, 0.0]},
    # Section 4 of the paper.
    "paper": {"type": "constant", "velocity": [2.0, 1.0, 0.0]},
    "random_constant": {
        "type": "random_constant",
        "speed_range": [0.0, 8.0],
        "direction_range_deg": [0.0, 360.0],
        "vertical_range": [0.0, 0.0],
    },
    "gusts": {
        "type": "discrete_gust",
        "amplitude_range": [3.0, 6.0],
        "onset_range": [2.0, 12.0],
        "duration_range": [0.5, 2.0],
        "direction_range_deg": [0.0, 360.0],
        "n_gusts": 1,
    },
    # Turbulence only (zero mean), convected past the hovering vehicle at V = W_20.
    "dryden_light": {
        "type": "dryden",
        "altitude_m": _PRESET_ALTITUDE_M,
        "wind_speed_20ft": _LIGHT_W20,
        "airspeed": _LIGHT_W20,
    },
    "dryden_moderate": {
        "type": "dryden",
        "altitude_m": _PRESET_ALTITUDE_M,
        "wind_speed_20ft": _MODERATE_W20,
        "airspeed": _MODERATE_W20,
    },
    # The paper's wind plus the dryden_light fluctuation, u along the mean wind.
    "paper_plus_dryden": {
        "type": "dryden",
        "altitude_m": _PRESET_ALTITUDE_M,
        "wind_speed_20ft": _LIGHT_W20,
        "airspeed": _LIGHT_W20,
        "mean_wind": [2.0, 1.0, 0.0],
    },
}
"""Named scenarios, name -> spec for :func:`make_wind`. Treat as read-only."""

_WIND_TYPES = {
    "constant": ConstantWind,
    "random_constant": RandomConstantWind,
    "discrete_gust": DiscreteGust,
    "dryden": DrydenTurbulence,
}


def make_wind(spec: WindModel | Mapping[str, Any] | str) -> WindModel:
    """Build a wind model from a model, a spec dict or a preset name.

    Args:
        spec: a :class:`WindModel` (a deep copy of it is returned: the model's episode state is
            never shared between the environments or resets it is given to); a preset name from ``WIND_PRESETS``; or a
            dict ``{"type": name, **constructor_kwargs}`` with type one of "constant",
            "random_constant", "discrete_gust", "dryden", or ``{"type": "sum", "components":
            [spec, ...]}``. A ``derived`` key (written by ``to_dict`` for the record) is ignored,
            so ``make_wind(model.to_dict())`` rebuilds the model.

    Returns:
        A new wind model (not yet reset).

    Raises:
        ValueError: unknown preset name or type (the message lists the available ones), or an
            invalid parameter.
    """
    if isinstance(spec, str):
        if spec not in WIND_PRESETS:
            raise ValueError(f"unknown wind preset {spec!r}; available presets: {sorted(WIND_PRESETS)}")
        return make_wind(copy.deepcopy(WIND_PRESETS[spec]))
    if isinstance(spec, Mapping):
        kwargs = {key: value for key, value in spec.items() if key not in ("type", "derived")}
        kind = spec.get("type")
        if kind == "sum":
            components = kwargs.pop("components", None)
            if kwargs or not isinstance(components, Sequence) or isinstance(components, str):
                raise ValueError(f"a sum spec must be {{'type': 'sum', 'components': [...]}}, got {spec!r}")
            return SumWind(*(make_wind(component) for component in components))
        if kind not in _WIND_TYPES:
            raise ValueError(f"unknown wind type {kind!r}; available types: {sorted([*_WIND_TYPES, 'sum'])}")
        try:
            return _WIND_TYPES[kind](**kwargs)
        except TypeError as error:
            raise ValueError(f"invalid parameters for wind type {kind!r}: {error}") from None
    if isinstance(spec, WindModel):
        # A copy: a wind model keeps its episode's state (time, draws, filter states), so one
        # object given to several environments, rows or resets must not be shared between them.
        try:
            return copy.deepcopy(spec)
        except Exception as exc:  # a user's model holding a file, a lock, a connection, ...
            warnings.warn(
                f"the wind model {type(spec).__name__} cannot be copied ({type(exc).__name__}: {exc}); it is used "
                "as it is, so it must not be given to more than one environment or vector env row",
                stacklevel=2,
            )
            return spec
    raise ValueError(
        f"spec must be a WindModel, a spec dict or a preset name among {sorted(WIND_PRESETS)}, got {spec!r}"
    )
