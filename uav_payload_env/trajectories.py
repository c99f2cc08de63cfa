"""Reference trajectories r_d(t) for the UAV centre of mass, with analytic derivatives.

The paper's mission (Section 3, Fig. 1) is a desired UAV position r_d = (x_d, y_d, z_d) in the
inertial frame (i, j, k), k pointing down, so climbing means negative z. The controller of
Section 3 also needs the desired velocity and acceleration, so every trajectory here returns all
three, computed analytically, and is at least C2 (continuous acceleration) for all t, including
t = 0 and the joins between segments. Every trajectory starts at rest (zero velocity and
acceleration) at t = 0, and for t < 0 it rests at its start point.

A trajectory is anything with a ``duration`` and an ``evaluate(t)`` (the ``Trajectory``
protocol); ``make_trajectory`` builds one from a name or a dict, and ``to_dict`` gives the dict
back, so ``make_trajectory(trajectory.to_dict())`` rebuilds an equal trajectory.

Positions, centres, radii, amplitudes and altitudes are bounded by ``bounds.REFERENCE_BOUND``
(1e6 m) in magnitude, so the tracking errors and their integrals stay finite, and durations by
``bounds.MAX_MISSION_DURATION`` (one day), so an episode's reference fits in memory.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .bounds import MAX_MISSION_DURATION, REFERENCE_BOUND

__all__ = [
    "PAPER_MISSION_DURATION",
    "PAPER_MISSION_HOLD_TIME",
    "PAPER_MISSION_SEGMENT_TIMES",
    "PAPER_MISSION_WAYPOINTS",
    "TRAJECTORY_NAMES",
    "Circle",
    "FigureEight",
    "Hover",
    "Trajectory",
    "WaypointMission",
    "make_trajectory",
    "paper_mission",
]

# The paper (Section 4, Fig. 2) carries the payload from rest at the origin through motion in
# x, y and z to a desired position but prints no numbers; these are our choice. Each leg is a
# rest-to-rest quintic, whose peak speed is 1.875 D / T and peak acceleration 10 / sqrt(3) D / T^2
# for a leg of length D [m] and duration T [s]. Legs 1 and 3 (D = sqrt(20) m, T = 5 s) peak at
# 1.68 m/s and 1.03 m/s^2, leg 2 (D = 4 m, T = 5 s) at 1.50 m/s and 0.92 m/s^2: gentle enough
# for the paper's 2 kg quadrotor with a 0.4 kg payload on a 2 m rod. The final 5 s hold shows
# the settling of the payload swing.
PAPER_MISSION_WAYPOINTS = (
    (0.0, 0.0, 0.0),  # start at rest at the origin [m]
    (4.0, 0.0, -2.0),  # forward along i while climbing 2 m (k down) [m]
    (4.0, 4.0, -2.0),  # sideways along j at constant altitude [m]
    (8.0, 4.0, -4.0),  # forward and up to the desired final position [m]
)
PAPER_MISSION_SEGMENT_TIMES = (5.0, 5.0, 5.0)  # duration of each leg [s]
PAPER_MISSION_HOLD_TIME = 5.0  # hover at the final waypoint [s]
PAPER_MISSION_DURATION = sum(PAPER_MISSION_SEGMENT_TIMES) + PAPER_MISSION_HOLD_TIME  # 20 s


@runtime_checkable
class Trajectory(Protocol):
    """A reference trajectory r_d(t) with its first two time derivatives.

    Attributes:
        duration: mission length [s]; an episode following this reference lasts this long.
    """

    duration: float

    def evaluate(self, t: float | np.ndarray) -> np.ndarray:
        """Desired position, velocity and acceleration at time t.

        Args:
            t: time [s], a scalar or a 1-D array of shape (n,).

        Returns:
            Shape (3, 3) for a scalar t, rows (position [m], velocity [m/s],
            acceleration [m/s^2]), columns (i, j, k); shape (n, 3, 3) for an array t.
        """
        ...

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable ``{"type": name, **parameters}`` accepted by ``make_trajectory``."""
        ...


def _as_times(t: float | np.ndarray) -> tuple[np.ndarray, bool]:
    """Times as a float64 array of shape (n,), and whether the input was a scalar."""
    times = np.asarray(t, dtype=float)
    if times.ndim > 1:
        raise ValueError(f"t must be a scalar or a 1-D array, got shape {times.shape}")
    if not np.all(np.isfinite(times)):
        raise ValueError("t must be finite")
    return np.atleast_1d(times), times.ndim == 0


def _stack(position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray, scalar: bool) -> np.ndarray:
    """Stack (n, 3) position, velocity, acceleration into (n, 3, 3), or (3, 3) if scalar."""
    out = np.stack([position, velocity, acceleration], axis=1)
    return out[0] if scalar else out


def _vector(value: Any, length: int, name: str) -> np.ndarray:
    """A finite float64 position vector of the given length within +-REFERENCE_BOUND, read-only,
    or ValueError naming ``name``."""
    vector = np.array(value, dtype=float)
    if vector.shape != (length,):
        raise ValueError(f"{name} must have shape ({length},), got {vector.shape}")
    if not np.all(np.isfinite(vector)):
        raise ValueError(f"{name} must be finite, got {vector}")
    _check_bound(float(np.max(np.abs(vector))), name)
    vector.flags.writeable = False
    return vector


def _check_bound(magnitude: float, name: str) -> None:
    if magnitude > REFERENCE_BOUND:
        raise ValueError(
            f"{name} must lie within +-{REFERENCE_BOUND:g} m (uav_payload_env.bounds), got {magnitude:.3g}"
        )


def _duration(value: Any, name: str = "duration") -> float:
    """A positive duration of at most MAX_MISSION_DURATION [s], or ValueError naming ``name``."""
    duration = _positive(value, name)
    if duration > MAX_MISSION_DURATION:
        raise ValueError(f"{name} must be <= {MAX_MISSION_DURATION:g} s (uav_payload_env.bounds), got {value!r}")
    return duration


def _positive(value: Any, name: str) -> float:
    """A finite positive float, or ValueError naming ``name``."""
    number = float(value)
    if not (math.isfinite(number) and number > 0.0):
        raise ValueError(f"{name} must be finite and positive, got {value!r}")
    return number


def _min_jerk(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic smoothstep s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 and its derivatives in tau.

    s rises from 0 to 1 with zero first and second derivatives at both ends: the minimum-jerk
    rest-to-rest profile. tau is clipped to [0, 1], so s holds 0 before and 1 after.
    """
    tau = np.clip(tau, 0.0, 1.0)
    s = tau**3 * (10.0 + tau * (-15.0 + 6.0 * tau))
    ds = 30.0 * tau**2 * (1.0 - tau) ** 2
    dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
    return s, ds, dds


class WaypointMission:
    """Rest-to-rest minimum-jerk legs through waypoints, then an optional hold.

    Leg m goes from waypoint m to waypoint m + 1 in ``segment_times[m]`` seconds along the
    straight line, r(t) = w_m + s(tau) (w_{m+1} - w_m), tau = (t - t_m) / T_m, with the quintic
    s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5. Velocity and acceleration vanish at every waypoint, so
    the joins are C2. Waypoint m + 1 is reached exactly at t_{m+1} = T_0 + ... + T_m. After the
    last leg the trajectory holds the final waypoint at rest, for ``hold_time`` seconds within
    ``duration`` and for ever after; before t = 0 it rests at the first waypoint.

    Args:
        waypoints: positions to visit, shape (n, 3) with n >= 2, inertial frame, k down [m].
        segment_times: duration of each leg, shape (n - 1,), each > 0 [s].
        hold_time: hover at the last waypoint after the last leg, >= 0 [s].

    Raises:
        ValueError: if an argument has the wrong shape, is not finite, or a time is not positive
            (hold_time: negative).
    """

    def __init__(
        self,
        waypoints: Sequence[Sequence[float]] | np.ndarray,
        segment_times: Sequence[float] | np.ndarray,
        hold_time: float = 0.0,
    ) -> None:
        points = np.array(waypoints, dtype=float)
        if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] < 2:
            raise ValueError(f"waypoints must have shape (n, 3) with n >= 2, got {points.shape}")
        if not np.all(np.isfinite(points)):
            raise ValueError("waypoints must be finite")
        _check_bound(float(np.max(np.abs(points))), "waypoints")
        times = np.array(segment_times, dtype=float)
        if times.shape != (points.shape[0] - 1,):
            raise ValueError(
                f"segment_times must have shape ({points.shape[0] - 1},) for "
                f"{points.shape[0]} waypoints, got {times.shape}"
            )
        if not np.all(np.isfinite(times) & (times > 0.0)):
            raise ValueError(f"segment_times must be finite and positive, got {times}")
        hold = float(hold_time)
        if not (math.isfinite(hold) and hold >= 0.0):
            raise ValueError(f"hold_time must be finite and non-negative, got {hold_time!r}")
        self._waypoints = points
        self._segment_times = times
        # Start time of each leg and arrival time at the last waypoint, shape (n,) [s].
        self._knots = np.concatenate([[0.0], np.cumsum(times)])
        for array in (self._waypoints, self._segment_times, self._knots):
            array.flags.writeable = False
        self.hold_time = hold
        self.duration = _duration(float(self._knots[-1]) + hold, "the mission duration (segment_times + hold_time)")

    @property
    def waypoints(self) -> np.ndarray:
        """Waypoints, shape (n, 3) [m] (read-only)."""
        return self._waypoints

    @property
    def segment_times(self) -> np.ndarray:
        """Leg durations, shape (n - 1,) [s] (read-only)."""
        return self._segment_times

    @property
    def arrival_times(self) -> np.ndarray:
        """Time at which each waypoint is reached, shape (n,), starting with 0 [s] (read-only)."""
        return self._knots

    def evaluate(self, t: float | np.ndarray) -> np.ndarray:
        """Desired (position, velocity, acceleration); see ``Trajectory.evaluate``."""
        times, scalar = _as_times(t)
        # Leg index for each time; times outside [0, t_end] map to the first or last leg, where
        # the clipped tau in _min_jerk gives the rest point.
        leg = np.clip(np.searchsorted(self._knots, times, side="right") - 1, 0, len(self._knots) - 2)
        duration = self._segment_times[leg]
        s, ds, dds = _min_jerk((times - self._knots[leg]) / duration)
        start = self._waypoints[leg]
        delta = self._waypoints[leg + 1] - start
        position = start + s[:, None] * delta
        velocity = (ds / duration)[:, None] * delta
        acceleration = (dds / duration**2)[:, None] * delta
        return _stack(position, velocity, acceleration, scalar)

    def to_dict(self) -> dict[str, Any]:
        """``{"type": "waypoints", "waypoints", "segment_times", "hold_time"}``."""
        return {
            "type": "waypoints",
            "waypoints": self._waypoints.tolist(),
            "segment_times": self._segment_times.tolist(),
            "hold_time": self.hold_time,
        }

    def __repr__(self) -> str:
        return (
            f"WaypointMission(waypoints={self._waypoints.tolist()}, "
            f"segment_times={self._segment_times.tolist()}, hold_time={self.hold_time})"
        )


def paper_mission() -> WaypointMission:
    """The default transport mission (paper Section 4, Fig. 2), 20 s long.

    From rest at the origin through ``PAPER_MISSION_WAYPOINTS`` with ``PAPER_MISSION_SEGMENT_TIMES``
    then a ``PAPER_MISSION_HOLD_TIME`` hover at the final position (8, 4, -4) m. Peak speed
    1.68 m/s, peak acceleration 1.03 m/s^2 (see the constants' comment).
    """
    return WaypointMission(PAPER_MISSION_WAYPOINTS, PAPER_MISSION_SEGMENT_TIMES, hold_time=PAPER_MISSION_HOLD_TIME)


class Hover:
    """Hold one position at rest.

    Args:
        position: hover point, shape (3,), inertial frame, k down [m].
        duration: mission length, > 0 [s].

    Raises:
        ValueError: if position is not a finite 3-vector or duration is not positive.
    """

    def __init__(self, position: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0), duration: float = 10.0) -> None:
        self._position = _vector(position, 3, "position")
        self.duration = _duration(duration)

    @property
    def position(self) -> np.ndarray:
        """Hover point, shape (3,) [m] (read-only)."""
        return self._position

    def evaluate(self, t: float | np.ndarray) -> np.ndarray:
        """Desired (position, velocity, acceleration); see ``Trajectory.evaluate``."""
        times, scalar = _as_times(t)
        position = np.broadcast_to(self._position, (times.size, 3))
        zeros = np.zeros((times.size, 3))
        return _stack(position, zeros, zeros, scalar)

    def to_dict(self) -> dict[str, Any]:
        """``{"type": "hover", "position", "duration"}``."""
        return {"type": "hover", "position": self._position.tolist(), "duration": self.duration}

    def __repr__(self) -> str:
        return f"Hover(position={self._position.tolist()}, duration={self.duration})"


def _ramped_phase(times: np.ndarray, rate: float, ramp_time: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phase s(t) [rad] whose rate rises smoothly from 0 to ``rate`` over ``ramp_time``.

    s_dot(t) = rate * S(t / ramp_time) with the quintic smoothstep S (zero slope and curvature at
    both ends), so s_dot and s_ddot are continuous everywhere and zero at t = 0: a curve r(s)
    followed with this phase starts at rest with continuous acceleration
    r_ddot = r''(s) s_dot^2 + r'(s) s_ddot. Integrating S gives
    s = rate * ramp_time * (2.5 tau^4 - 3 tau^5 + tau^6) during the ramp, which reaches
    rate * ramp_time / 2, and s = rate * (t - ramp_time / 2) after it. For t < 0, s = 0 at rest.

    Args:
        times: shape (n,) [s].
        rate: nominal phase rate after the ramp [rad/s].
        ramp_time: length of the ramp, > 0 [s].

    Returns:
        (s [rad], s_dot [rad/s], s_ddot [rad/s^2]), each shape (n,).
    """
    tau = np.clip(times / ramp_time, 0.0, 1.0)
    ramp_s = ramp_time * tau**4 * (2.5 + tau * (-3.0 + tau))
    phase = rate * np.where(times < ramp_time, ramp_s, times - 0.5 * ramp_time)
    smooth, dsmooth, _ = _min_jerk(tau)
    return phase, rate * smooth, rate * dsmooth / ramp_time


class _PeriodicCurve(abc.ABC):
    """A closed horizontal curve r(s), s in [0, 2 pi), flown with the phase of ``_ramped_phase``.

    The altitude is constant. The curve is not clipped at ``duration``: for t > duration it keeps
    going round at the nominal rate.
    """

    def __init__(self, period: float, duration: float, ramp_time: float, altitude: float) -> None:
        self.period = _positive(period, "period")
        self.duration = _duration(duration)
        self.ramp_time = _positive(ramp_time, "ramp_time")
        self.altitude = float(altitude)
        if not math.isfinite(self.altitude):
            raise ValueError(f"altitude must be finite, got {altitude!r}")
        _check_bound(abs(self.altitude), "altitude")

    @abc.abstractmethod
    def _curve(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Horizontal r(s) [m], dr/ds [m/rad], d2r/ds2 [m/rad^2], each shape (n, 2), s shape (n,)."""

    def evaluate(self, t: float | np.ndarray) -> np.ndarray:
        """Desired (position, velocity, acceleration); see ``Trajectory.evaluate``."""
        times, scalar = _as_times(t)
        s, s_dot, s_ddot = _ramped_phase(times, 2.0 * math.pi / self.period, self.ramp_time)
        r, dr, ddr = self._curve(s)
        position = np.empty((times.size, 3))
        position[:, :2] = r
        position[:, 2] = self.altitude
        velocity = np.zeros((times.size, 3))
        velocity[:, :2] = dr * s_dot[:, None]  # chain rule: r_dot = r'(s) s_dot
        acceleration = np.zeros((times.size, 3))
        acceleration[:, :2] = ddr * (s_dot**2)[:, None] + dr * s_ddot[:, None]
        return _stack(position, velocity, acceleration, scalar)


class Circle(_PeriodicCurve):
    """Horizontal circle at constant altitude, started from rest with a smooth speed ramp.

    r(s) = center + radius (cos s, sin s), z = altitude, with the phase s(t) of
    ``_ramped_phase``: the speed rises from 0 to 2 pi radius / period over ``ramp_time`` with
    continuous acceleration. At t = 0 the UAV is at rest at (center_x + radius, center_y,
    altitude); the default center (-radius, 0) puts that start point at the origin. The UAV
    turns from +i towards +j (a positive rotation about k), one lap per ``period`` after the
    ramp; past ``duration`` it keeps going round.

    Args:
        radius: circle radius, > 0 [m].
        period: time per lap at the nominal rate, > 0 [s].
        center: horizontal centre (x, y) [m]; None means (-radius, 0), starting at the origin.
        altitude: constant z, k down (negative is above the origin) [m].
        duration: mission length, > 0 [s].
        ramp_time: time to reach the nominal speed, > 0 [s].

    Raises:
        ValueError: on a non-positive radius, period, duration or ramp_time, or a non-finite
            or wrongly shaped center or altitude.
    """

    def __init__(
        self,
        radius: float = 2.0,
        period: float = 8.0,
        center: Sequence[float] | np.ndarray | None = None,
        altitude: float = 0.0,
        duration: float = 20.0,
        ramp_time: float = 4.0,
    ) -> None:
        super().__init__(period, duration, ramp_time, altitude)
        self.radius = _positive(radius, "radius")
        _check_bound(self.radius, "radius")
        self._center = _vector((-self.radius, 0.0) if center is None else center, 2, "center")
        _check_bound(float(np.max(np.abs(self._center))) + self.radius, "the circle's reach |center| + radius")

    @property
    def center(self) -> np.ndarray:
        """Horizontal centre (x, y), shape (2,) [m] (read-only)."""
        return self._center

    def _curve(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cos_sin = np.stack([np.cos(s), np.sin(s)], axis=1)
        tangent = np.stack([-np.sin(s), np.cos(s)], axis=1)
        return self._center + self.radius * cos_sin, self.radius * tangent, -self.radius * cos_sin

    def to_dict(self) -> dict[str, Any]:
        """``{"type": "circle", "radius", "period", "center", "altitude", "duration", ...}``."""
        return {
            "type": "circle",
            "radius": self.radius,
            "period": self.period,
            "center": self._center.tolist(),
            "altitude": self.altitude,
            "duration": self.duration,
            "ramp_time": self.ramp_time,
        }

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in self.to_dict().items() if k != "type")
        return f"Circle({params})"


class FigureEight(_PeriodicCurve):
    """Horizontal lemniscate of Gerono at constant altitude, started from rest at its centre.

    r(s) = center + (amplitude sin s, (amplitude / 2) sin 2s), z = altitude, with the phase s(t)
    of ``_ramped_phase``. At t = 0 the UAV is at rest at the crossing point (center, altitude);
    with the default center (0, 0) and altitude 0 that is the origin. One figure eight per
    ``period`` at the nominal rate; the peak speed is sqrt(2) amplitude 2 pi / period, at the
    crossing point. Past ``duration`` it continues.

    Args:
        amplitude: half-width along i, > 0 [m]; the half-width along j is amplitude / 2.
        period: time per figure eight at the nominal rate, > 0 [s].
        center: horizontal crossing point (x, y) [m].
        altitude: constant z, k down (negative is above the origin) [m].
        duration: mission length, > 0 [s].
        ramp_time: time to reach the nominal rate, > 0 [s].

    Raises:
        ValueError: on a non-positive amplitude, period, duration or ramp_time, or a non-finite
            or wrongly shaped center or altitude.
    """

    def __init__(
        self,
        amplitude: float = 2.0,
        period: float = 12.0,
        center: Sequence[float] | np.ndarray = (0.0, 0.0),
        altitude: float = 0.0,
        duration: float = 20.0,
        ramp_time: float = 4.0,
    ) -> None:
        super().__init__(period, duration, ramp_time, altitude)
        self.amplitude = _positive(amplitude, "amplitude")
        _check_bound(self.amplitude, "amplitude")
        self._center = _vector(center, 2, "center")
        _check_bound(float(np.max(np.abs(self._center))) + self.amplitude, "the curve's reach |center| + amplitude")

    @property
    def center(self) -> np.ndarray:
        """Horizontal crossing point (x, y), shape (2,) [m] (read-only)."""
        return self._center

    def _curve(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a = self.amplitude
        r = np.stack([a * np.sin(s), 0.5 * a * np.sin(2.0 * s)], axis=1)
        dr = np.stack([a * np.cos(s), a * np.cos(2.0 * s)], axis=1)
        ddr = np.stack([-a * np.sin(s), -2.0 * a * np.sin(2.0 * s)], axis=1)
        return self._center + r, dr, ddr

    def to_dict(self) -> dict[str, Any]:
        """``{"type": "figure_eight", "amplitude", "period", "center", "altitude", ...}``."""
        return {
            "type": "figure_eight",
            "amplitude": self.amplitude,
            "period": self.period,
            "center": self._center.tolist(),
            "altitude": self.altitude,
            "duration": self.duration,
            "ramp_time": self.ramp_time,
        }

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in self.to_dict().items() if k != "type")
        return f"FigureEight({params})"


_FACTORIES: dict[str, Callable[..., Trajectory]] = {
    "paper": paper_mission,
    "waypoints": WaypointMission,
    "hover": Hover,
    "circle": Circle,
    "figure_eight": FigureEight,
}
TRAJECTORY_NAMES = tuple(_FACTORIES)


def make_trajectory(spec: str | Mapping[str, Any] | Trajectory) -> Trajectory:
    """Build a trajectory from a name, a ``{"type": name, **kwargs}`` dict, or pass one through.

    Args:
        spec: a ``Trajectory`` (returned unchanged); a name in ``TRAJECTORY_NAMES`` ("paper",
            "hover", "circle", "figure_eight" use their defaults; "waypoints" needs arguments);
            or a dict such as ``{"type": "circle", "radius": 3.0}``, e.g. from ``to_dict()``.

    Returns:
        The trajectory.

    Raises:
        ValueError: on an unknown name (the message lists the available ones), a dict without
            "type", or parameters the trajectory does not accept.
        TypeError: if spec is none of the above.
    """
    if isinstance(spec, str):
        name, kwargs = spec, {}
    elif isinstance(spec, Mapping):
        if "type" not in spec:
            raise ValueError(f"trajectory spec dict needs a 'type' key, got {dict(spec)!r}")
        kwargs = {key: value for key, value in spec.items() if key != "type"}
        name = spec["type"]
    elif isinstance(spec, Trajectory):
        return spec
    else:
        raise TypeError(f"spec must be a str, a dict or a Trajectory, got {type(spec).__name__}")
    if name not in _FACTORIES:
        raise ValueError(f"unknown trajectory {name!r}; available: {', '.join(TRAJECTORY_NAMES)}")
    try:
        return _FACTORIES[name](**kwargs)
    except TypeError as error:
        raise ValueError(f"invalid parameters for trajectory {name!r}: {error}") from error
