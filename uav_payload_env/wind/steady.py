"""Steady winds: a constant wind and one drawn per episode, with their batch."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..bounds import MAX_WIND_SPEED
from .protocols import WindBatch, WindModel
from .validation import check_dt, horizontal_unit, interval, uniform_field, wind_vector

__all__ = ["ConstantWind", "RandomConstantWind", "SteadyWindBatch"]


class ConstantWind:
    """Uniform, steady wind, the paper's Section 4 scenario by default.

    Args:
        velocity: inertial wind velocity (i, j, k), k down, shape (3,), speed <= 150 m/s
            (``bounds.MAX_WIND_SPEED``) [m/s].
    """

    time_invariant = True  # sample() returns the same field all episode: callers may cache it

    def __init__(self, velocity: Sequence[float] = (2.0, 1.0, 0.0)) -> None:
        self.velocity = wind_vector("velocity", velocity)

    def reset(self, rng: np.random.Generator, dt: float) -> None:
        """Nothing is random; only ``dt`` is validated. See :meth:`WindModel.reset`."""
        self.dt = check_dt(dt)

    def sample(self, t: float, positions: np.ndarray) -> np.ndarray:
        """``velocity`` at every point, shape (n, 3) [m/s]."""
        return uniform_field(self.velocity, positions)

    def batch(self, n: int) -> WindBatch:
        """See :class:`BatchableWind`."""
        return SteadyWindBatch(ConstantWind, n)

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
        self.speed_range = interval("speed_range", speed_range, minimum=0.0, maximum=MAX_WIND_SPEED)
        self.direction_range_deg = interval("direction_range_deg", direction_range_deg)
        self.vertical_range = interval("vertical_range", vertical_range, maximum=MAX_WIND_SPEED)
        self.velocity: np.ndarray | None = None

    def reset(self, rng: np.random.Generator, dt: float) -> None:
        """Draw this episode's wind from ``rng``. See :meth:`WindModel.reset`."""
        self.dt = check_dt(dt)
        speed = rng.uniform(*self.speed_range)
        heading_deg = rng.uniform(*self.direction_range_deg)
        vertical = rng.uniform(*self.vertical_range)
        self.velocity = speed * horizontal_unit(heading_deg)
        self.velocity[2] = vertical

    def sample(self, t: float, positions: np.ndarray) -> np.ndarray:
        """This episode's wind at every point, shape (n, 3) [m/s]."""
        if self.velocity is None:
            raise RuntimeError("RandomConstantWind.sample called before reset")
        return uniform_field(self.velocity, positions)

    def batch(self, n: int) -> WindBatch:
        """See :class:`BatchableWind`."""
        return SteadyWindBatch(RandomConstantWind, n)

    def to_dict(self) -> dict:
        return {
            "type": "random_constant",
            "speed_range": list(self.speed_range),
            "direction_range_deg": list(self.direction_range_deg),
            "vertical_range": list(self.vertical_range),
        }


class SteadyWindBatch:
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
