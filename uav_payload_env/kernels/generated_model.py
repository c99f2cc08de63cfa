"""numba-compiled versions of the generated equations of motion (the readable `_generated_model`).

The generated functions are plain Python over `math.sin`/`math.cos` and write into `out`, so
numba compiles them unchanged; `cache=True` keeps the machine code on disk between runs.
"""

from __future__ import annotations

import numba

from .. import _generated_model as gen

__all__ = ["bias_vector", "generalized_forces", "mass_matrix_flat"]

_JIT = dict(cache=True, nogil=True)

mass_matrix_flat = numba.njit(**_JIT)(gen.mass_matrix_flat)
bias_vector = numba.njit(**_JIT)(gen.bias_vector)
generalized_forces = numba.njit(**_JIT)(gen.generalized_forces)
