"""Tracking-performance metrics IAE, ISE and ITAE (paper Eqs. 33-35), batch and streaming.

For a tracking error e(t) = r_d(t) - r(t) sampled at times t_0 < t_1 < ... < t_{n-1}:

    IAE  = int ||e|| dt                (Eq. 33)
    ISE  = int e^T e dt                (Eq. 34)
    ITAE = int (t - t_0) ||e|| dt      (Eq. 35)
    RMSE = sqrt(ISE / (t_{n-1} - t_0))
    max_error = max_i ||e(t_i)||

each integral over [t_0, t_{n-1}] by the trapezoidal rule on the samples. The paper integrates
from 0 to t_f; ITAE here weights by the time since the start of the record, t - t_0, so a record
that starts at t_0 != 0 (an episode clock that does not start at zero) is scored the same as the
same errors recorded from t = 0. A 1-D e holds scalar errors (||e|| = |e|); a 2-D e has one row
per time sample and ||.|| is the Euclidean norm of a row.

The batch functions take whole arrays. ``EpisodeRecorder`` takes one sample at a time for N
records at once and returns the same values to round-off, together with the rest of an episode's
metrics (``EPISODE_METRIC_KEYS``: maximum swing, control effort, ...); it is the one recorder of
the episode metrics, behind the vector env, the ``TrackingMetrics`` wrapper (N = 1) and so the
stable-baselines3 adapter. ``MetricAccumulator`` is its validated one-record form.

An episode that ends early (a crash) has a shorter record, so a lower IAE than a mission flown to
the end. ``mission_iae`` scores it over the whole mission instead: the error is held at a bound
(the environment's termination bound on the position error) for the mission time that was not
flown.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

__all__ = [
    "EPISODE_METRIC_KEYS",
    "METRIC_NAMES",
    "RecorderArrays",
    "SUCCESS_MEAN_ERROR",
    "EpisodeRecorder",
    "MetricAccumulator",
    "iae",
    "ise",
    "itae",
    "max_error",
    "mission_iae",
    "rmse",
    "tracking_metrics",
]

METRIC_NAMES = ("iae", "ise", "itae", "rmse", "max_error")
# The metrics of an episode, as flat info keys in the step that ends it (EpisodeRecorder.episode).
EPISODE_METRIC_KEYS = (
    *METRIC_NAMES,
    "max_swing_deg",
    "control_effort",
    "episode_time",
    "failed",
    "iae_mission",
    "is_success",
)
# An episode succeeds when it flies its whole mission (no termination) with a mean position error
# iae_mission / mission_duration of at most this [m] (SB3's `info["is_success"]`: Monitor and
# EvalCallback report the success rate). The hand-chosen DOBC's mean error is 0.02-0.2 m on the
# benchmark's scenarios, the Reference controller's up to 2.2 m.
SUCCESS_MEAN_ERROR = 0.25


def _real_array(name: str, value: Any) -> np.ndarray:
    """value as a float array; ValueError naming it for strings, complex numbers or objects (which
    np.asarray(dtype=float) would parse, or refuse with an error that names no argument)."""
    raw = np.asarray(value)
    if raw.dtype.kind not in "biuf":
        raise ValueError(f"{name} must be real numbers, got an array of {raw.dtype}")
    return raw.astype(float)


def _error_norms(e: Any, n: int | None = None) -> np.ndarray:
    """Norm of each error sample, shape (n,); validates e as shape (n,) or (n, k), finite."""
    errors = _real_array("e", e)
    if errors.ndim not in (1, 2):
        raise ValueError(f"e must have shape (n,) or (n, k), got {errors.shape}")
    if n is not None and errors.shape[0] != n:
        raise ValueError(f"e must have one row per time sample ({n}), got shape {errors.shape}")
    if errors.shape[0] < 1 or errors.size == 0:
        raise ValueError(f"e must not be empty, got shape {errors.shape}")
    if not np.all(np.isfinite(errors)):
        raise ValueError("e must be finite")
    return np.abs(errors) if errors.ndim == 1 else np.linalg.norm(errors, axis=1)


def _validate(t: Any, e: Any) -> tuple[np.ndarray, np.ndarray]:
    """Times, shape (n,), and error norms, shape (n,), after validating both."""
    times = _real_array("t", t)
    if times.ndim != 1 or times.size < 2:
        raise ValueError(f"t must have shape (n,) with n >= 2, got {times.shape}")
    if not np.all(np.isfinite(times)):
        raise ValueError("t must be finite")
    if not np.all(np.diff(times) > 0.0):
        raise ValueError("t must be strictly increasing")
    return times, _error_norms(e, times.size)


def _iae(times: np.ndarray, norms: np.ndarray) -> float:
    return float(np.trapezoid(norms, times))  # Eq. 33


def _ise(times: np.ndarray, norms: np.ndarray) -> float:
    with np.errstate(over="ignore"):
        value = float(np.trapezoid(norms**2, times))  # Eq. 34
    if not np.isfinite(value):
        raise ValueError(f"ise overflows float64: the errors (largest {norms.max():.3g}) are too large to square")
    return value


def _itae(times: np.ndarray, norms: np.ndarray) -> float:
    return float(np.trapezoid((times - times[0]) * norms, times))  # Eq. 35, time from t_0


def iae(t: Any, e: Any) -> float:
    """Integral of absolute error, int ||e|| dt (Eq. 33), trapezoidal rule.

    Args:
        t: sample times, shape (n,), n >= 2, strictly increasing [s].
        e: errors, shape (n,) (scalar errors) or (n, k) (one row per sample) [m].

    Returns:
        IAE [m s].

    Raises:
        ValueError: if t or e has the wrong shape or non-finite values, or t is not increasing.
    """
    return _iae(*_validate(t, e))


def ise(t: Any, e: Any) -> float:
    """Integral of squared error, int e^T e dt (Eq. 34), trapezoidal rule.

    Args:
        t: sample times, shape (n,), n >= 2, strictly increasing [s].
        e: errors, shape (n,) or (n, k) [m].

    Returns:
        ISE [m^2 s].

    Raises:
        ValueError: if t or e has the wrong shape or non-finite values, or t is not increasing.
    """
    return _ise(*_validate(t, e))


def itae(t: Any, e: Any) -> float:
    """Integral of time-weighted absolute error, int (t - t_0) ||e|| dt (Eq. 35), trapezoidal rule.

    Time is measured from the first sample t_0 (the paper's records start at t = 0).

    Args:
        t: sample times, shape (n,), n >= 2, strictly increasing [s].
        e: errors, shape (n,) or (n, k) [m].

    Returns:
        ITAE [m s^2].

    Raises:
        ValueError: if t or e has the wrong shape or non-finite values, or t is not increasing.
    """
    return _itae(*_validate(t, e))


def rmse(t: Any, e: Any) -> float:
    """Time-weighted root-mean-square error, sqrt(ISE / (t_{n-1} - t_0)).

    Args:
        t: sample times, shape (n,), n >= 2, strictly increasing [s].
        e: errors, shape (n,) or (n, k) [m].

    Returns:
        RMSE [m].

    Raises:
        ValueError: if t or e has the wrong shape or non-finite values, or t is not increasing.
    """
    times, norms = _validate(t, e)
    return math.sqrt(_ise(times, norms) / (times[-1] - times[0]))


def max_error(e: Any) -> float:
    """Largest error norm over the samples, max_i ||e_i||.

    Args:
        e: errors, shape (n,) or (n, k), n >= 1 [m].

    Returns:
        Maximum error [m].

    Raises:
        ValueError: if e is empty, has the wrong shape or non-finite values.
    """
    return float(np.max(_error_norms(e)))


def mission_iae(iae_flown, elapsed, mission_duration, held_error):
    """IAE over the whole mission: the flown IAE plus held_error for the mission time not flown.

        IAE_mission = IAE_flown + held_error * max(0, mission_duration - elapsed)

    Args:
        iae_flown: IAE of the record [m s] (scalar or array).
        elapsed: time the record covers, t_{n-1} - t_0 [s].
        mission_duration: length of the mission [s].
        held_error: error assumed after the record ends [m], such as the termination bound on the
            position error; pass it only for a record that ended early (a termination).

    Returns:
        IAE_mission [m s], float or an array of the broadcast shape.
    """
    values = {"iae_flown": iae_flown, "elapsed": elapsed, "mission_duration": mission_duration,
              "held_error": held_error}  # fmt: skip
    for name, value in values.items():
        array = _real_array(name, value)
        if not (np.all(np.isfinite(array)) and np.all(array >= 0)):
            raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    return _mission_iae(iae_flown, elapsed, mission_duration, held_error)


def _mission_iae(iae_flown, elapsed, mission_duration, held_error):
    """`mission_iae` without its checks (the recorder's arrays, already checked by their kernels)."""
    remaining = np.maximum(np.asarray(mission_duration, dtype=float) - elapsed, 0.0)
    result = iae_flown + np.asarray(held_error, dtype=float) * remaining
    return float(result) if np.ndim(result) == 0 else result


def tracking_metrics(t: Any, e: Any) -> dict[str, float]:
    """All metrics of one record, keyed by ``METRIC_NAMES``.

    Args:
        t: sample times, shape (n,), n >= 2, strictly increasing [s].
        e: errors, shape (n,) or (n, k) [m].

    Returns:
        ``{"iae", "ise", "itae", "rmse", "max_error"}`` as floats, units as in the functions.

    Raises:
        ValueError: if t or e has the wrong shape or non-finite values, or t is not increasing.
    """
    times, norms = _validate(t, e)
    squared = _ise(times, norms)
    return {
        "iae": _iae(times, norms),
        "ise": squared,
        "itae": _itae(times, norms),
        "rmse": math.sqrt(squared / (times[-1] - times[0])),
        "max_error": float(np.max(norms)),
    }


class RecorderArrays(NamedTuple):
    """An `EpisodeRecorder`'s running arrays, for a compiled step that adds its samples."""

    t0: np.ndarray  # (n,) each record's first sample time [s]
    last_t: np.ndarray  # (n,) the last sample time [s]
    last_norm: np.ndarray  # (n,) the last ||e|| [m]
    count: np.ndarray  # (n,) int64 samples since `start`
    sums: np.ndarray  # (n, 3) IAE, ISE, ITAE so far
    max_norm: np.ndarray  # (n,) [m]
    max_swing: np.ndarray  # (n,) [rad]
    effort: np.ndarray  # (n,) the sum of the effort increments


class EpisodeRecorder:
    """Streaming episode metrics of N independent records (one per environment), sample by sample.

    Each ``add`` puts the trapezoid between a row's previous sample and the new one into plain
    running sums (Eqs. 33-35, the arithmetic of numpy.trapezoid per term; over a few thousand
    samples the sums differ from numpy's pairwise ones by below 1e-13 relative). ITAE weights by
    t - t_0 with t_0 the row's first sample since ``start``. Rows start and advance individually
    (masks), so a vector env restarts the rows whose episode ended.

    Attributes (arrays of shape (n,)): ``t0`` and ``last_t`` [s], ``count`` (samples since
    ``start``), ``max_swing`` [rad], ``effort`` (the sum of the effort increments).

    Args:
        n: number of records.
    """

    def __init__(self, n: int) -> None:
        self.n = int(n)
        self.t0 = np.zeros(self.n)
        self.last_t = np.zeros(self.n)
        self.last_norm = np.zeros(self.n)
        self.count = np.zeros(self.n, dtype=np.int64)
        self.sums = np.zeros((self.n, 3))  # iae, ise, itae
        self.max_norm = np.zeros(self.n)
        self.max_swing = np.zeros(self.n)
        self.effort = np.zeros(self.n)

    def kernel_arrays(self) -> RecorderArrays:
        """The running arrays themselves (a compiled step advances them in place)."""
        return RecorderArrays(
            self.t0, self.last_t, self.last_norm, self.count, self.sums, self.max_norm, self.max_swing, self.effort
        )

    def start(self, mask: np.ndarray, t: np.ndarray, error_norms: np.ndarray, swing: np.ndarray) -> None:
        """Start the rows in `mask` with their first sample.

        Args:
            mask: rows to start, bool (n,).
            t: sample times (n,) [s]; error_norms: ||e|| (n,) [m]; swing: max(|alpha|, |beta|)
                (n,) [rad]. Only the entries of `mask` are read.
        """
        self.t0[mask] = t[mask]
        self.last_t[mask] = t[mask]
        self.last_norm[mask] = error_norms[mask]
        self.count[mask] = 1
        self.sums[mask] = 0.0
        self.max_norm[mask] = error_norms[mask]
        self.max_swing[mask] = swing[mask]
        self.effort[mask] = 0.0

    def add(
        self, mask: np.ndarray, t: np.ndarray, error_norms: np.ndarray, swing: np.ndarray, effort: np.ndarray
    ) -> None:
        """Add one sample to the rows in `mask`.

        Args:
            mask: rows to advance, bool (n,).
            t: sample times (n,), after each row's previous one [s]; error_norms: ||e|| (n,) [m];
                swing: max(|alpha|, |beta|) (n,) [rad]; effort: the control-effort increment
                since the previous sample, ||a - a_hover||^2 dt (n,) [s].
        """
        m = np.asarray(mask, dtype=bool)
        dt = t[m] - self.last_t[m]
        n_new, n_old = error_norms[m], self.last_norm[m]
        self.sums[m, 0] += dt * (n_new + n_old) / 2.0  # Eq. 33
        self.sums[m, 1] += dt * (n_new**2 + n_old**2) / 2.0  # Eq. 34
        self.sums[m, 2] += dt * ((t[m] - self.t0[m]) * n_new + (self.last_t[m] - self.t0[m]) * n_old) / 2.0  # Eq. 35
        self.last_t[m] = t[m]
        self.last_norm[m] = n_new
        self.max_norm[m] = np.maximum(self.max_norm[m], n_new)
        self.max_swing[m] = np.maximum(self.max_swing[m], swing[m])
        self.effort[m] += effort[m]
        self.count[m] += 1

    def tracking(self) -> dict[str, np.ndarray]:
        """Arrays (n,) keyed by METRIC_NAMES, as ``tracking_metrics`` on each row's samples (rows
        with fewer than 2 samples give 0 for the integrals and the RMSE)."""
        duration = self.last_t - self.t0
        with np.errstate(invalid="ignore", divide="ignore"):
            rmse = np.where(duration > 0, np.sqrt(self.sums[:, 1] / np.where(duration > 0, duration, 1.0)), 0.0)
        return {
            "iae": self.sums[:, 0].copy(),
            "ise": self.sums[:, 1].copy(),
            "itae": self.sums[:, 2].copy(),
            "rmse": rmse,
            "max_error": self.max_norm.copy(),
        }

    def episode(self, terminated: np.ndarray, mission_duration, held_error) -> dict[str, np.ndarray]:
        """Arrays (n,) keyed by EPISODE_METRIC_KEYS, for rows whose last sample ends the episode.

        ``max_swing_deg`` [deg], ``control_effort`` [s], ``episode_time`` (the last sample time)
        [s], ``failed`` (1.0 where terminated), ``iae_mission`` (``mission_iae``: the error is
        held at `held_error` for the rest of `mission_duration` where terminated; equal to the
        IAE elsewhere) and ``is_success`` (1.0 where not terminated and the mean error is within
        ``SUCCESS_MEAN_ERROR``).

        Args:
            terminated: bool (n,).
            mission_duration: mission length of each row [s], scalar or (n,).
            held_error: error held after a termination [m], scalar or (n,).
        """
        terminated = np.asarray(terminated, dtype=bool)
        result = self.tracking()
        result["max_swing_deg"] = np.degrees(self.max_swing)
        result["control_effort"] = self.effort.copy()
        result["episode_time"] = self.last_t.copy()
        result["failed"] = terminated.astype(np.float64)
        held = np.where(terminated, held_error, 0.0)  # no hold after a truncation
        result["iae_mission"] = _mission_iae(result["iae"], self.last_t - self.t0, mission_duration, held)
        mean_error = result["iae_mission"] / np.maximum(np.asarray(mission_duration, dtype=np.float64), 1e-12)
        result["is_success"] = (~terminated & (mean_error <= SUCCESS_MEAN_ERROR)).astype(np.float64)
        return result


_ALL = np.ones(1, dtype=bool)
_NO_SWING = np.zeros(1)


class MetricAccumulator:
    """Streaming IAE, ISE, ITAE, RMSE and maximum error of one record, one sample at a time.

    An ``EpisodeRecorder`` of one row with its inputs validated. After samples (t_0, e_0), ...,
    (t_{n-1}, e_{n-1}) ``result()`` equals ``tracking_metrics(t, e)`` on the same arrays to
    round-off. Pure numpy: call ``reset`` at the start of a record, ``update`` every sample and
    ``result`` when it is needed.

    Example:
        >>> acc = MetricAccumulator()
        >>> for t, e in [(0.0, (3.0, 4.0, 0.0)), (2.0, (3.0, 4.0, 0.0))]:
        ...     acc.update(t, e)
        >>> acc.result()["iae"]
        10.0
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget all samples."""
        self._recorder = EpisodeRecorder(1)
        self._error_shape: tuple[int, ...] | None = None

    @property
    def n_samples(self) -> int:
        """Number of samples since the last ``reset``."""
        return int(self._recorder.count[0])

    def update(self, t: float, e: Any) -> None:
        """Add one sample.

        Args:
            t: sample time, greater than the previous one [s].
            e: error, a scalar or shape (k,), the same shape for every sample [m].

        Raises:
            ValueError: if t is not finite or not after the previous sample, or e is not finite,
                not a scalar or a vector, or changes shape.
        """
        time = float(t)
        if not math.isfinite(time):
            raise ValueError(f"t must be finite, got {t!r}")
        error = np.asarray(e, dtype=float)
        if error.ndim > 1:
            raise ValueError(f"e must be a scalar or have shape (k,), got {error.shape}")
        if not np.all(np.isfinite(error)):
            raise ValueError("e must be finite")
        norm = np.array([float(np.abs(error)) if error.ndim == 0 else float(np.linalg.norm(error))])
        times = np.array([time])
        if self.n_samples == 0:
            self._error_shape = error.shape
            self._recorder.start(_ALL, times, norm, _NO_SWING)
            return
        if error.shape != self._error_shape:
            raise ValueError(f"e must keep the shape of the first sample {self._error_shape}, got {error.shape}")
        last_t = float(self._recorder.last_t[0])
        if not time > last_t:
            raise ValueError(f"t must be strictly increasing, got {time} after {last_t}")
        self._recorder.add(_ALL, times, norm, _NO_SWING, _NO_SWING)

    def result(self) -> dict[str, float]:
        """The metrics of the samples so far, keyed by ``METRIC_NAMES`` (see ``tracking_metrics``).

        Raises:
            ValueError: with fewer than 2 samples, as the batch functions.
        """
        if self.n_samples < 2:
            raise ValueError(f"need at least 2 samples, got {self.n_samples}")
        return {name: float(value[0]) for name, value in self._recorder.tracking().items()}
