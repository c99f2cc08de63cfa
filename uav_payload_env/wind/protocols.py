"""The interfaces of the wind models: a wind is ``t, positions -> velocity``.

Every model follows :class:`WindModel`; a model that can be sampled for N environments at once
also provides ``batch(n)`` (:class:`BatchableWind`), a :class:`WindBatch` next to the model in
its family's module (``wind.steady``, ``wind.gust``, ``wind.dryden``, ``wind.sum``).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["BatchableWind", "WindBatch", "WindModel"]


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
