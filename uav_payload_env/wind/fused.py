"""The batched winds as arrays, sampled inside the compiled steps (`kernels.vector_step`).

A `FusedWind` views the `WindBatch` of a `BatchedWindSampler` whose structure it knows: a steady
wind, discrete gusts, Dryden turbulence, or a `SumWind` of at most one of each, in any order. It
hands the compiled step the batch's own arrays (`FusedWindArrays`: no copies, so both advance the
same Dryden states and noise cursors), and `wind_substeps_row` computes one row's winds for one
control step with the arithmetic of `BatchedWindSampler.sample`, so the same bits
(tests/test_wind_fused.py). The Dryden noise is drawn in Python (`FusedWind.prepare`) from each
row's generator a block at a time, as the batch draws it.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from .dryden import DrydenBatch, dryden_step_at
from .gust import GustBatch, gust_wind_at
from .steady import SteadyWindBatch
from .sum import SumBatch

__all__ = [
    "PART_DRYDEN",
    "PART_GUST",
    "PART_STEADY",
    "FusedWind",
    "FusedWindArrays",
    "WindScratch",
    "empty_wind_arrays",
    "wind_scratch",
    "wind_substeps_row",
]

PART_STEADY, PART_GUST, PART_DRYDEN = 0, 1, 2
_KINDS = {SteadyWindBatch: PART_STEADY, GustBatch: PART_GUST, DrydenBatch: PART_DRYDEN}


class FusedWindArrays(NamedTuple):
    """The arrays of a batch's parts that `wind_substeps_row` reads and advances (N rows)."""

    order: np.ndarray  # (n_parts,) int64: PART_* codes in the order of the sum
    steady_velocity: np.ndarray  # (N, 3) [m/s] (`SteadyWindBatch`)
    gust_amplitudes: np.ndarray  # (N, G) [m/s] (`GustBatch`)
    gust_onsets: np.ndarray  # (N, G) [s]
    gust_durations: np.ndarray  # (N, G) [s]
    gust_directions: np.ndarray  # (N, G, 3)
    gust_dt: float  # [s]
    dryden_state: np.ndarray  # (N, 5) filter states, advanced (`DrydenBatch`)
    dryden_transition: np.ndarray  # (5, 5) Phi_d
    dryden_noise_factor: np.ndarray  # (5, 5)
    dryden_output: np.ndarray  # (3, 5) axes @ C
    dryden_mean: np.ndarray  # (N, 3) mean winds [m/s]
    dryden_noise: np.ndarray  # (N, block, 5) the drawn noise
    dryden_cursor: np.ndarray  # (N,) int64: each row's next noise entry, advanced


class WindScratch(NamedTuple):
    """Scratch arrays of `wind_substeps_row` (`wind_scratch`)."""

    part: np.ndarray  # (1, n_substeps, 3) one part's winds
    new: np.ndarray  # (5,) the next Dryden state
    total: np.ndarray  # (n_substeps, 3) the sum so far


@numba.njit(cache=True, nogil=True)
def wind_scratch(n_substeps):
    """A new `WindScratch` for control steps of n_substeps."""
    return WindScratch(np.empty((1, n_substeps, 3)), np.empty(5), np.empty((n_substeps, 3)))


def empty_wind_arrays(n: int) -> FusedWindArrays:
    """The arrays of a fused wind with no parts, for N rows none of which it samples: the types of
    a fused wind's, so the compiled step has one signature."""
    return FusedWindArrays(
        order=np.zeros(0, dtype=np.int64),
        steady_velocity=np.zeros((1, 3)),
        gust_amplitudes=np.zeros((1, 0)),
        gust_onsets=np.zeros((1, 0)),
        gust_durations=np.ones((1, 0)),
        gust_directions=np.zeros((1, 0, 3)),
        gust_dt=0.0,
        dryden_state=np.zeros((1, 5)),
        dryden_transition=np.zeros((5, 5)),
        dryden_noise_factor=np.zeros((5, 5)),
        dryden_output=np.zeros((3, 5)),
        dryden_mean=np.zeros((1, 3)),
        dryden_noise=np.zeros((1, 1, 5)),
        dryden_cursor=np.zeros(1, dtype=np.int64),
    )


class FusedWind:
    """The arrays of a sampler's batch for the compiled steps, or None from `of` when the batch's
    structure is not one it knows (the vector env then samples those winds in Python)."""

    def __init__(self, parts: dict) -> None:
        self._parts = parts  # kind -> batch
        self._order = np.array(list(parts), dtype=np.int64)
        self._arrays: FusedWindArrays | None = None

    @classmethod
    def of(cls, batch) -> FusedWind | None:
        """The fused view of a `WindBatch`, or None."""
        parts = batch.parts if type(batch) is SumBatch else [batch]
        kinds = [_KINDS.get(type(part)) for part in parts]
        if None in kinds or len(set(kinds)) != len(kinds):
            return None
        return cls(dict(zip(kinds, parts, strict=True)))

    def prepare(self, rows: np.ndarray, n_steps: int) -> None:
        """Make n_steps of Dryden noise ready in each of `rows` (their generators drawn as the
        batch's own `sample` draws them)."""
        dryden = self._parts.get(PART_DRYDEN)
        if dryden is not None and rows.size:
            for i in _rows_short_of(rows, dryden.cursor, n_steps, dryden.noise.shape[1]):
                dryden.refill(int(i), n_steps)

    def arrays(self) -> FusedWindArrays:
        """The batch's arrays themselves, which its loads update in place (call after `prepare`,
        which may grow the noise array). Kept between calls while they are the batch's current
        arrays."""
        dryden = self._parts.get(PART_DRYDEN)
        gust = self._parts.get(PART_GUST)
        kept = self._arrays
        if (
            kept is not None
            and (dryden is None or kept.dryden_noise is dryden.noise)  # the noise block grows by a new array
            and (gust is None or kept.gust_dt == gust.dt)  # set by the first load
        ):
            return kept
        arrays = empty_wind_arrays(1)._replace(order=self._order)
        steady = self._parts.get(PART_STEADY)
        if steady is not None:
            arrays = arrays._replace(steady_velocity=steady.velocity)
        if gust is not None:
            arrays = arrays._replace(
                gust_amplitudes=gust.amplitudes,
                gust_onsets=gust.onsets,
                gust_durations=gust.durations,
                gust_directions=gust.directions,
                gust_dt=float(gust.dt),
            )
        if dryden is not None and dryden.filter is not None:
            transition, noise_factor, output = dryden.filter
            arrays = arrays._replace(
                dryden_state=dryden.state,
                dryden_transition=transition,
                dryden_noise_factor=noise_factor,
                dryden_output=output,
                dryden_mean=dryden.mean_wind,
                dryden_noise=dryden.noise,
                dryden_cursor=dryden.cursor,
            )
        if dryden is None or dryden.filter is not None:  # kept once every part is loaded
            self._arrays = arrays
        return arrays


@numba.njit(cache=True, nogil=True)
def _rows_short_of(rows, cursor, n_steps, block):
    """The entries i of rows with cursor[i] + n_steps > block (rows[cursor[rows] + n_steps > block]
    in one compiled pass: NumPy's four operations cost more than the check at N = 16)."""
    count = 0
    for i in rows:
        count += cursor[i] + n_steps > block
    out = np.empty(count, dtype=np.int64)
    k = 0
    for i in rows:
        if cursor[i] + n_steps > block:
            out[k] = i
            k += 1
    return out


@numba.njit(cache=True, nogil=True)
def wind_substeps_row(i, step, n_substeps, W, winds, wind, scratch):
    """The substep winds of row i for the control step that starts at simulation step `step`, as
    the vector env fills them from `BatchedWindSampler.sample(..., step + 1, n_substeps)`:
    W[i, 0] = winds[i] (the wind at the start), W[i, s] the wind at step + s (both points) for
    s < n_substeps, and winds[i] the wind at step + n_substeps; the row's Dryden state and noise
    cursor in `wind` (a `FusedWindArrays`) advanced n_substeps steps; scratch a `WindScratch`.

    Part by part over the substeps (the batches' own loops), each added to the running sum in
    the order of the parts: the sum's additions in `SumBatch.sample`'s order. One part's loop at
    a time also keeps the arrays of the other parts out of the inner loops (a loop with all of
    them in it ran 4x slower, for the reference counts of its array arguments)."""
    order, steady, g_amp, g_on, g_dur, g_dir, g_dt, d_state, Phi, noise_factor, C, d_mean, noise, cursor = wind
    part, new, total = scratch
    for k in range(order.shape[0]):
        kind = order[k]
        if kind == PART_STEADY:
            for s in range(n_substeps):
                for c in range(3):
                    part[0, s, c] = steady[i, c]
        elif kind == PART_GUST:
            for s in range(n_substeps):
                gust_wind_at((step + 1 + s) * g_dt, g_amp, g_on, g_dur, g_dir, i, part, 0, s)
        else:
            for s in range(n_substeps):
                dryden_step_at(d_state, i, Phi, noise_factor, C, d_mean, noise, cursor[i], part, 0, s, new)
                cursor[i] += 1
        for s in range(n_substeps):
            for c in range(3):
                total[s, c] = part[0, s, c] if k == 0 else total[s, c] + part[0, s, c]
    for p in range(2):
        for c in range(3):
            W[i, 0, p, c] = winds[i, p, c]
            for s in range(1, n_substeps):
                W[i, s, p, c] = total[s - 1, c]
            winds[i, p, c] = total[n_substeps - 1, c]
