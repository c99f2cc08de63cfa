"""Discrete "1 - cosine" gusts (MIL-F-8785C) and their batch.

The gust profile is compiled (`gust_wind_at`) so that the single env, the batch and the vector
env's fused step (`wind.fused`) share its arithmetic; it has no NumPy twin (checked against
hand-computed values, tests/test_wind_models.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numba
import numpy as np

from ..bounds import MAX_GUSTS, MAX_WIND_SPEED
from .protocols import WindBatch, WindModel
from .validation import check_dt, horizontal_unit, interval, uniform_field

__all__ = ["DiscreteGust", "GustBatch", "gust_wind_at"]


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
def gust_wind_at(t, amplitudes, onsets, durations, directions, i, out, k, s):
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
    """`gust_wind_at` for one model: amplitudes, onsets, durations (G,), directions (G, 3), out (3,)."""
    gust_wind_at(
        t, amplitudes[None, :], onsets[None, :], durations[None, :], directions[None, :, :], 0, out[None, None, :], 0, 0
    )


@numba.njit(cache=True, nogil=True)
def _gust_block(rows, first_step, dt, amplitudes, onsets, durations, directions, out):
    """`gust_wind_at` at steps first_step[k] + s (times (first_step[k] + s) dt) of row rows[k],
    into out[k, s] (len(rows), n, 3)."""
    for k in range(rows.shape[0]):
        for s in range(out.shape[1]):
            gust_wind_at((first_step[k] + s) * dt, amplitudes, onsets, durations, directions, rows[k], out, k, s)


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
        directions: the unit vector of each gust's heading, shape (n_gusts, 3); set by ``reset``.
    """

    def __init__(
        self,
        amplitude_range: Sequence[float] | float = (3.0, 6.0),
        onset_range: Sequence[float] | float = (2.0, 12.0),
        duration_range: Sequence[float] | float = (0.5, 2.0),
        direction_range_deg: Sequence[float] | float = (0.0, 360.0),
        n_gusts: int = 1,
    ) -> None:
        self.amplitude_range = interval("amplitude_range", amplitude_range, minimum=0.0, maximum=MAX_WIND_SPEED)
        self.onset_range = interval("onset_range", onset_range, minimum=0.0)
        self.duration_range = interval("duration_range", duration_range, minimum=0.0)
        if self.duration_range[0] <= 0.0:
            raise ValueError(f"duration_range must be > 0, got {duration_range!r}")
        self.direction_range_deg = interval("direction_range_deg", direction_range_deg)
        if isinstance(n_gusts, bool) or not isinstance(n_gusts, (int, np.integer)) or n_gusts < 1:
            raise ValueError(f"n_gusts must be an integer >= 1, got {n_gusts!r}")
        if n_gusts > MAX_GUSTS:
            raise ValueError(f"n_gusts must be <= {MAX_GUSTS} (uav_payload_env.bounds), got {n_gusts!r}")
        self.n_gusts = int(n_gusts)
        self.amplitudes: np.ndarray | None = None
        self.headings_deg: np.ndarray | None = None
        self.onsets: np.ndarray | None = None
        self.durations: np.ndarray | None = None
        self.directions = np.zeros((self.n_gusts, 3))

    def reset(self, rng: np.random.Generator, dt: float) -> None:
        """Draw this episode's gusts from ``rng``. See :meth:`WindModel.reset`."""
        self.dt = check_dt(dt)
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
        self.directions = np.array([horizontal_unit(h) for h in self.headings_deg])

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
        _gust_wind_into(float(t), self.amplitudes, self.onsets, self.durations, self.directions, wind)
        return uniform_field(wind, positions)

    def batch(self, n: int) -> WindBatch:
        """See :class:`BatchableWind`."""
        return GustBatch(n, self.n_gusts)

    def to_dict(self) -> dict:
        return {
            "type": "discrete_gust",
            "amplitude_range": list(self.amplitude_range),
            "onset_range": list(self.onset_range),
            "duration_range": list(self.duration_range),
            "direction_range_deg": list(self.direction_range_deg),
            "n_gusts": self.n_gusts,
        }


class GustBatch:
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
        self.directions[i] = model.directions
        self.dt = model.dt
        return True

    def sample(self, rows: np.ndarray, first_step: np.ndarray, n_steps: int) -> np.ndarray:
        out = np.empty((rows.size, n_steps, 3))
        _gust_block(
            np.ascontiguousarray(rows, dtype=np.int64),
            np.ascontiguousarray(first_step, dtype=np.int64),
            self.dt,
            self.amplitudes,
            self.onsets,
            self.durations,
            self.directions,
            out,
        )
        return out
