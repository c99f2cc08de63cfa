"""Per-episode domain randomization of the physical parameters (uniform ranges)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields

import numpy as np

from .params import UAVParams

__all__ = ["DomainRandomization"]


@dataclass(frozen=True)
class DomainRandomization:
    """Uniform ranges (low, high) for the parameters drawn at every reset; None keeps the nominal.

    Defaults (used by the randomized training task): payload mass 0.2-0.8 kg (nominal 0.4), rod
    length 1-3 m (2), UAV mass 1.8-2.2 kg (2), UAV drag 0.12-0.26 kg/m (0.1875), payload drag
    0.006-0.02 kg/m (0.0122). The controllers keep the nominal model: these are model errors.
    """

    m_p: tuple[float, float] | None = (0.2, 0.8)
    l: tuple[float, float] | None = (1.0, 3.0)
    m: tuple[float, float] | None = (1.8, 2.2)
    C_d_v: tuple[float, float] | None = (0.12, 0.26)
    C_d_p: tuple[float, float] | None = (0.006, 0.02)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            try:
                low, high = (float(v) for v in value)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"DomainRandomization.{f.name} must be (low, high) or None, got {value!r}") from exc
            if not (math.isfinite(low) and math.isfinite(high) and 0 < low <= high):
                raise ValueError(f"DomainRandomization.{f.name} needs 0 < low <= high, got {value!r}")
            object.__setattr__(self, f.name, (low, high))

    @classmethod
    def from_spec(cls, spec) -> DomainRandomization | None:
        """None/False: off; True: defaults; a dict of ranges; or an instance."""
        if spec is None or spec is False:
            return None
        if spec is True:
            return cls()
        if isinstance(spec, cls):
            return spec
        if isinstance(spec, Mapping):
            names = {f.name for f in fields(cls)}
            unknown = set(spec) - names
            if unknown:
                raise ValueError(f"unknown randomization keys {sorted(unknown)}; available: {sorted(names)}")
            return cls(**{name: spec.get(name) for name in names})
        raise ValueError(f"randomize must be None, True, a dict of ranges or DomainRandomization, got {spec!r}")

    def sample(self, rng: np.random.Generator, base: UAVParams) -> UAVParams:
        """Draw one parameter set (in a fixed field order, so the same seed gives the same set)."""
        changes = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if value is not None:
                changes[f.name] = float(rng.uniform(value[0], value[1]))
        return base.replace(**changes)

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}
