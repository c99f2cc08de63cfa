"""The sum of wind models, and its batch (the component batches added in order)."""

from __future__ import annotations

import numpy as np

from .protocols import BatchableWind, WindBatch, WindModel
from .validation import check_dt

__all__ = ["SumBatch", "SumWind"]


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
        dt = check_dt(dt)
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
        return SumBatch([model.batch(n) for model in self.models])

    def to_dict(self) -> dict:
        return {"type": "sum", "components": [model.to_dict() for model in self.models]}


class SumBatch:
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
