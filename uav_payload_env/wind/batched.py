"""Sampling the wind of N environments at once (for the vector environment).

A `BatchedWindSampler` holds the `WindBatch` of the environments' wind models (each model class
provides its own, `wind.protocols.BatchableWind`): after each reset it loads that environment's model
into its row, and then produces the winds of all environments for a block of steps in a few
vectorized or compiled operations, the same bits as calling each model's `sample` once per step.
A model without a batch, or one the batch cannot hold (a reset option that changes the wind's
structure), is sampled through its own `sample` method.

All models here are spatially uniform, so the points of the UAV and the payload get the same wind.
After the batch has advanced a Dryden model, that model object's own `state` is not updated: the
batch holds the current state.
"""

from __future__ import annotations

import numpy as np

from .fused import FusedWind
from .protocols import BatchableWind

__all__ = ["BatchedWindSampler"]


class BatchedWindSampler:
    """Winds of N environments whose models share one structure (the same spec).

    Args:
        models: the N wind model objects (each environment's own).
    """

    def __init__(self, models: list) -> None:
        self.models = list(models)
        self.n = len(self.models)
        first = self.models[0]
        self._batch = first.batch(self.n) if isinstance(first, BatchableWind) else None
        self._batched = np.zeros(self.n, dtype=bool)
        self.fused = None if self._batch is None else FusedWind.of(self._batch)
        """The batch as arrays for the compiled steps (`wind.fused`), or None (a structure it
        does not know: the batched rows are then sampled here)."""

    def refresh(self, i: int, model) -> None:
        """Read environment i's model after its reset (`model` may be a new object for this episode)."""
        self.models[i] = model
        self._batched[i] = self._batch is not None and self._batch.load(i, model)

    def batched_rows(self) -> np.ndarray:
        """(N,) bool: the rows the batch samples (the others go through their model's `sample`)."""
        return self._batched

    def sample(self, rows: np.ndarray, first_step: np.ndarray, n: int, dt: float, points) -> np.ndarray:
        """Winds (len(rows), n, 3) at steps first_step[r] ... first_step[r] + n - 1 of each row.

        Advances the stochastic models by n steps. `points(i)` gives the (2, 3) positions of row i
        for the models sampled through their own method.
        """
        rows = np.asarray(rows, dtype=np.int64)
        fast = self._batched[rows]
        if rows.size and fast.all():  # the common case, without the masked copies
            return np.asarray(self._batch.sample(rows, first_step, n))
        out = np.zeros((rows.size, n, 3))
        if fast.any():
            out[fast] = self._batch.sample(rows[fast], first_step[fast], n)
        for k, i in enumerate(rows):
            if not fast[k]:
                for s in range(n):
                    out[k, s] = self.models[i].sample((first_step[k] + s) * dt, points(i))[0]
        return out
