"""The batched winds as plain arrays, sampled inside the compiled steps (`kernels.vector_step`).

A `FusedWind` views the `WindBatch` of a `BatchedWindSampler` whose structure is one of the
batchable scenarios: a steady wind (constant or random-constant), discrete gusts, Dryden
turbulence, or a `SumWind` of at most one of each, in any order. It hands the compiled step the
batch's own arrays (no copies, so the batch and the compiled code advance the same Dryden states
and noise cursors), and `wind_substeps_row` computes, for one row and one control step, the winds
that `BatchedWindSampler.sample` would give: the same arithmetic in the same order (the sum's
parts added left to right, each part as its batch computes it), so the same bits.
tests/test_wind_fused.py checks that, and tests/test_vector_env.py checks the whole step against
the single env. (A steady wind alone is time-invariant: the vector env holds it over the
substeps and never samples it here; it is computed here as a part of a sum.)

The Dryden noise is drawn in Python (`prepare`, before a compiled call) from each row's generator
a block at a time, as the batch draws it for its own `sample`.
"""

from __future__ import annotations

import numba
import numpy as np

from .dryden import DrydenBatch, dryden_step_at
from .gust import GustBatch, gust_wind_at
from .steady import SteadyWindBatch
from .sum import SumBatch

__all__ = ["PART_DRYDEN", "PART_GUST", "PART_STEADY", "FusedWind", "empty_wind_arrays", "wind_substeps_row"]

PART_STEADY, PART_GUST, PART_DRYDEN = 0, 1, 2
_KINDS = {SteadyWindBatch: PART_STEADY, GustBatch: PART_GUST, DrydenBatch: PART_DRYDEN}
N_WIND_ARRAYS = 14


def empty_wind_arrays(n: int) -> tuple:
    """The arrays `wind_substeps_row` takes, for N rows none of which it samples (no parts):
    the argument types of a fused wind, so the compiled step has one signature."""
    return (
        np.zeros(0, dtype=np.int64),  # order of the parts
        np.zeros((1, 3)),  # steady velocity
        np.zeros((1, 0)),  # gust amplitudes
        np.zeros((1, 0)),  # onsets
        np.ones((1, 0)),  # durations
        np.zeros((1, 0, 3)),  # directions
        0.0,  # gust dt
        np.zeros((1, 5)),  # Dryden states
        np.zeros((5, 5)),  # Phi_d
        np.zeros((5, 5)),  # noise factor
        np.zeros((3, 5)),  # output matrix
        np.zeros((1, 3)),  # mean wind
        np.zeros((1, 1, 5)),  # noise
        np.zeros(1, dtype=np.int64),  # cursors
    )


class FusedWind:
    """The arrays of a sampler's batch for the compiled steps, or None from `of` when the batch's
    structure is not one it knows (the vector env then samples those winds in Python)."""

    def __init__(self, parts: dict) -> None:
        self._parts = parts  # kind -> batch
        self._order = np.array(list(parts), dtype=np.int64)
        self._arrays: tuple | None = None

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

    def arrays(self) -> tuple:
        """The `N_WIND_ARRAYS` arguments of `wind_substeps_row` (the batch's arrays themselves,
        which its loads update in place; call after `prepare`, which may grow the noise array).
        Kept between calls while they are the batch's current arrays."""
        dryden = self._parts.get(PART_DRYDEN)
        gust = self._parts.get(PART_GUST)
        kept = self._arrays
        if (
            kept is not None
            and (dryden is None or kept[12] is dryden.noise)  # the noise block grows by a new array
            and (gust is None or kept[6] == gust.dt)  # set by the first load
        ):
            return kept
        empty = empty_wind_arrays(1)
        steady = self._parts.get(PART_STEADY)
        out = [self._order, empty[1] if steady is None else steady.velocity]
        if gust is None:
            out += empty[2:7]
        else:
            out += [gust.amplitudes, gust.onsets, gust.durations, gust.directions, float(gust.dt)]
        if dryden is None or dryden.filter is None:
            out += empty[7:]
        else:
            out += [dryden.state, *dryden.filter, dryden.mean_wind, dryden.noise, dryden.cursor]
        if dryden is not None and dryden.filter is None:  # no row loaded yet: not kept
            return tuple(out)
        self._arrays = tuple(out)
        return self._arrays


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
def wind_substeps_row(i, step, n_substeps, W, winds, order, steady, g_amp, g_on, g_dur, g_dir, g_dt, d_state, Phi,
                      noise_factor, C, d_mean, noise, cursor, part, new, total):  # fmt: skip
    """The substep winds of row i for the control step that starts at simulation step `step`, as
    the vector env fills them from `BatchedWindSampler.sample(..., step + 1, n_substeps)`:
    W[i, 0] = winds[i] (the wind at the start), W[i, s] the wind at step + s (both points) for
    s < n_substeps, and winds[i] the wind at step + n_substeps; the row's Dryden state and noise
    cursor advanced n_substeps steps. part (1, n_substeps, 3), new (5,) and total
    (n_substeps, 3) are scratch.

    Part by part over the substeps (the batches' own loops), each added to the running sum in
    the order of the parts: the sum's additions in `SumBatch.sample`'s order. One part's loop at
    a time also keeps the arrays of the other parts out of the inner loops (a loop with all of
    them in it ran 4x slower, for the reference counts of its array arguments)."""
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
