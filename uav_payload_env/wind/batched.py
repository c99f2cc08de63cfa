"""Sampling the wind of N environments at once (for the vector environment).

A `BatchedWindSampler` reads, after each reset, the per-episode quantities of every environment's
wind model (constant velocities, gust parameters, Dryden filter states and noise generators) into
arrays, and then produces the winds of all environments for a block of steps in a few vectorized
or compiled operations. It gives what calling each model's `sample` once per step would give:
the Dryden update is the same compiled kernel (`models.dryden_step`) fed with the same noise
stream, the other models the same formulas. Models it does not know are sampled through their
own `sample` method.

All models here are spatially uniform, so the points of the UAV and the payload get the same wind.
After the sampler has advanced a Dryden model, that model object's own `state` is not updated:
the sampler holds the current state.
"""

from __future__ import annotations

import numba
import numpy as np

from .models import (
    ConstantWind,
    DiscreteGust,
    DrydenTurbulence,
    RandomConstantWind,
    SumWind,
    dryden_step,
)

__all__ = ["BatchedWindSampler"]


def _leaves(model) -> list:
    if isinstance(model, SumWind):
        out = []
        for m in model.models:
            out.extend(_leaves(m))
        return out
    return [model]


def _signature(model) -> tuple:
    return tuple(type(leaf).__name__ for leaf in _leaves(model))


@numba.njit(cache=True, nogil=True)
def _dryden_block(states, Phi_d, noise_factor, output_matrix, means, xi, out):
    """For each env i: n steps of dryden_step; winds into out[i, k] (N, n, 3)."""
    wind = np.empty(3)
    for i in range(states.shape[0]):
        for k in range(xi.shape[1]):
            dryden_step(states[i], Phi_d, noise_factor, output_matrix, means[i], xi[i, k], wind)
            for r in range(3):
                out[i, k, r] = wind[r]


class BatchedWindSampler:
    """Winds of N environments whose models share one structure (the same spec).

    Args:
        models: the N wind model objects (each environment's own).
    """

    def __init__(self, models: list) -> None:
        self.models = list(models)
        self.n = len(self.models)
        self.signature = _signature(self.models[0])
        self._kinds = self.signature
        self._per_leaf: list[dict] = []
        for j, kind in enumerate(self._kinds):
            leaf0 = _leaves(self.models[0])[j]
            if kind in ("ConstantWind", "RandomConstantWind"):
                self._per_leaf.append({"velocity": np.zeros((self.n, 3))})
            elif kind == "DiscreteGust":
                g = leaf0.n_gusts
                self._per_leaf.append(
                    {
                        "amplitudes": np.zeros((self.n, g)),
                        "onsets": np.zeros((self.n, g)),
                        "durations": np.ones((self.n, g)),
                        "directions": np.zeros((self.n, g, 3)),
                    }
                )
            elif kind == "DrydenTurbulence":
                self._per_leaf.append(
                    {
                        "state": np.zeros((self.n, 5)),
                        "mean": np.zeros((self.n, 3)),
                        "rngs": [None] * self.n,
                    }
                )
            else:
                self._per_leaf.append({})
        self.known = all(
            k in ("ConstantWind", "RandomConstantWind", "DiscreteGust", "DrydenTurbulence") for k in self._kinds
        )
        self._batched = np.zeros(self.n, dtype=bool)

    def refresh(self, i: int, model) -> None:
        """Read environment i's model after its reset (`model` may be a new object for this episode)."""
        self.models[i] = model
        if _signature(model) != self.signature or not self.known:
            self._batched[i] = False
            return
        for leaf, store, kind in zip(_leaves(model), self._per_leaf, self._kinds, strict=True):
            if kind in ("ConstantWind", "RandomConstantWind"):
                store["velocity"][i] = leaf.velocity
            elif kind == "DiscreteGust":
                store["amplitudes"][i] = leaf.amplitudes
                store["onsets"][i] = leaf.onsets
                store["durations"][i] = leaf.durations
                store["directions"][i] = leaf._directions
            else:
                store["state"][i] = leaf.state
                store["mean"][i] = leaf.mean_wind
                store["rngs"][i] = leaf._noise_rng
                store["Phi_d"], store["F"], store["C"] = (
                    leaf.Phi_d,
                    leaf.noise_factor,
                    leaf.output_matrix,
                )
                self._dt = leaf.dt
        self._batched[i] = True

    def sample(self, rows: np.ndarray, first_step: np.ndarray, n: int, dt: float, points) -> np.ndarray:
        """Winds (len(rows), n, 3) at steps first_step[r] ... first_step[r] + n - 1 of each row.

        Advances the stochastic models by n steps. `points(i)` gives the (2, 3) positions of row i
        for the models sampled through their own method.
        """
        rows = np.asarray(rows, dtype=np.int64)
        out = np.zeros((rows.size, n, 3))
        fast = self._batched[rows]
        fast_rows = rows[fast]
        if fast_rows.size:
            out[fast] = self._sample_fast(fast_rows, first_step[fast], n)
        for k, i in enumerate(rows):
            if not fast[k]:
                for s in range(n):
                    out[k, s] = self.models[i].sample((first_step[k] + s) * dt, points(i))[0]
        return out

    def _sample_fast(self, rows: np.ndarray, first_step: np.ndarray, n: int) -> np.ndarray:
        total = None
        for store, kind in zip(self._per_leaf, self._kinds, strict=True):
            if kind in ("ConstantWind", "RandomConstantWind"):
                part = np.broadcast_to(store["velocity"][rows][:, None, :], (rows.size, n, 3))
            elif kind == "DiscreteGust":
                t = (first_step[:, None] + np.arange(n)[None, :]) * self._dt_of_gust()
                phase = (t[:, :, None] - store["onsets"][rows][:, None, :]) / store["durations"][rows][:, None, :]
                active = (phase >= 0.0) & (phase <= 1.0)
                amp = store["amplitudes"][rows][:, None, :]
                speeds = np.where(active, 0.5 * amp * (1.0 - np.cos(2.0 * np.pi * phase)), 0.0)
                part = np.einsum("ing,igc->inc", speeds, store["directions"][rows])
            else:
                xi = np.empty((rows.size, n, 5))
                for k, i in enumerate(rows):
                    xi[k] = store["rngs"][i].standard_normal((n, 5))
                states = np.ascontiguousarray(store["state"][rows])
                part = np.empty((rows.size, n, 3))
                _dryden_block(
                    states,
                    store["Phi_d"],
                    store["F"],
                    store["C"],
                    np.ascontiguousarray(store["mean"][rows]),
                    xi,
                    part,
                )
                store["state"][rows] = states
            total = np.array(part) if total is None else total + part
        return total

    def _dt_of_gust(self) -> float:
        for leaf in _leaves(self.models[int(np.flatnonzero(self._batched)[0])]):
            if isinstance(leaf, DiscreteGust):
                return leaf.dt
        raise RuntimeError("no gust model")


# Names the sampler handles in arrays; anything else is sampled through its own method.
BATCHED_TYPES = (ConstantWind, RandomConstantWind, DiscreteGust, DrydenTurbulence)
