"""Argument checks and the uniform field that the wind families share.

Frame: inertial (i, j, k) with k pointing DOWN, so an updraft has a negative k component.
Headings are measured from +i toward +j. All quantities are SI (m, s, m/s). The fields are
spatially uniform: every point receives the same velocity (the smallest turbulence scale length,
metres to hundreds of metres, is much longer than the UAV-to-payload distance).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..bounds import MAX_WIND_SPEED

__all__ = [
    "check_dt",
    "finite_float",
    "horizontal_unit",
    "interval",
    "nonnegative",
    "num_points",
    "positive",
    "uniform_field",
    "vector3",
    "wind_vector",
]


def finite_float(name: str, value: Any) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(number):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return number


def nonnegative(name: str, value: Any) -> float:
    number = finite_float(name, value)
    if number < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return number


def positive(name: str, value: Any) -> float:
    number = finite_float(name, value)
    if number <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return number


def vector3(name: str, value: Any) -> np.ndarray:
    try:
        vector = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a sequence of 3 real numbers, got {value!r}") from None
    if vector.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {value!r}")
    if not np.all(np.isfinite(vector)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return vector


def interval(name: str, value: Any, minimum: float | None = None, maximum: float | None = None) -> tuple[float, float]:
    """A closed interval (low, high) within [minimum, maximum]; a single number means (x, x)."""
    if isinstance(value, (Sequence, np.ndarray)) and not isinstance(value, str):
        if len(value) != 2:
            raise ValueError(f"{name} must be a number or a (low, high) pair, got {value!r}")
        low = finite_float(name, value[0])
        high = finite_float(name, value[1])
    else:
        low = high = finite_float(name, value)
    if low > high:
        raise ValueError(f"{name} must satisfy low <= high, got {value!r}")
    if minimum is not None and low < minimum:
        raise ValueError(f"{name} must lie in [{minimum}, inf), got {value!r}")
    if maximum is not None and max(abs(low), abs(high)) > maximum:
        raise ValueError(f"{name} must lie within +-{maximum:g} (uav_payload_env.bounds), got {value!r}")
    return low, high


def wind_vector(name: str, value: Any) -> np.ndarray:
    """A finite 3-vector [m/s] of speed at most MAX_WIND_SPEED, or ValueError naming ``name``."""
    vector = vector3(name, value)
    speed = math.hypot(*vector)  # no overflow in the squares
    if speed > MAX_WIND_SPEED:
        raise ValueError(
            f"{name} must have a speed <= {MAX_WIND_SPEED:g} m/s (uav_payload_env.bounds), got {speed:.3g} m/s"
        )
    return vector


def check_dt(dt: Any) -> float:
    return positive("dt", dt)


def num_points(positions: np.ndarray) -> int:
    shape = np.shape(positions)
    if len(shape) != 2 or shape[1] != 3:
        raise ValueError(f"positions must have shape (n, 3), got shape {shape}")
    return shape[0]


def uniform_field(velocity: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """The same velocity (3,) at each of the points, as a fresh (n, 3) array."""
    return np.tile(velocity, (num_points(positions), 1))


def horizontal_unit(heading_deg: float) -> np.ndarray:
    """Unit vector in the i-j plane at ``heading_deg`` from +i toward +j, shape (3,)."""
    heading = math.radians(heading_deg)
    return np.array([math.cos(heading), math.sin(heading), 0.0])
