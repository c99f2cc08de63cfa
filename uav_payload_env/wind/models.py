"""Wind scenarios by name: `make_wind` builds a model from a spec dict, a preset name or a model.

The models live by family, each with its batch: `wind.steady` (constant, random constant),
`wind.gust` (discrete gusts), `wind.dryden` (Dryden turbulence) and `wind.sum`; their interfaces
are in `wind.protocols`. This module re-exports them all. A new model goes in its family's module
and is named in `_WIND_TYPES` here.
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

from .dryden import (
    MIN_SCALE_LENGTH,
    DrydenTurbulence,
    dryden_state_space,
    dryden_step,
    low_altitude_turbulence,
    van_loan_discretize,
)
from .gust import DiscreteGust
from .protocols import BatchableWind, WindBatch, WindModel
from .steady import ConstantWind, RandomConstantWind
from .sum import SumWind

__all__ = [
    "KNOT",
    "MIN_SCALE_LENGTH",
    "WIND_PRESETS",
    "BatchableWind",
    "ConstantWind",
    "DiscreteGust",
    "DrydenTurbulence",
    "RandomConstantWind",
    "SumWind",
    "WindBatch",
    "WindModel",
    "dryden_state_space",
    "dryden_step",
    "low_altitude_turbulence",
    "make_wind",
    "van_loan_discretize",
]

KNOT = 1852.0 / 3600.0  # m/s per knot (exact)

# MIL-F-8785C turbulence categories by the wind speed at 20 ft: light 15 kt, moderate 30 kt.
_LIGHT_W20 = 15.0 * KNOT  # 7.717 m/s
_MODERATE_W20 = 30.0 * KNOT  # 15.433 m/s
_PRESET_ALTITUDE_M = 10.0

WIND_PRESETS: dict[str, dict] = {
    "none": {"type": "constant", "velocity": [0.0, 0.0, 0.0]},
    # Section 4 of the paper.
    "paper": {"type": "constant", "velocity": [2.0, 1.0, 0.0]},
    "random_constant": {
        "type": "random_constant",
        "speed_range": [0.0, 8.0],
        "direction_range_deg": [0.0, 360.0],
        "vertical_range": [0.0, 0.0],
    },
    "gusts": {
        "type": "discrete_gust",
        "amplitude_range": [3.0, 6.0],
        "onset_range": [2.0, 12.0],
        "duration_range": [0.5, 2.0],
        "direction_range_deg": [0.0, 360.0],
        "n_gusts": 1,
    },
    # Turbulence only (zero mean), convected past the hovering vehicle at V = W_20.
    "dryden_light": {
        "type": "dryden",
        "altitude_m": _PRESET_ALTITUDE_M,
        "wind_speed_20ft": _LIGHT_W20,
        "airspeed": _LIGHT_W20,
    },
    "dryden_moderate": {
        "type": "dryden",
        "altitude_m": _PRESET_ALTITUDE_M,
        "wind_speed_20ft": _MODERATE_W20,
        "airspeed": _MODERATE_W20,
    },
    # The paper's wind plus the dryden_light fluctuation, u along the mean wind.
    "paper_plus_dryden": {
        "type": "dryden",
        "altitude_m": _PRESET_ALTITUDE_M,
        "wind_speed_20ft": _LIGHT_W20,
        "airspeed": _LIGHT_W20,
        "mean_wind": [2.0, 1.0, 0.0],
    },
}
"""Named scenarios, name -> spec for :func:`make_wind`. Treat as read-only."""

_WIND_TYPES = {
    "constant": ConstantWind,
    "random_constant": RandomConstantWind,
    "discrete_gust": DiscreteGust,
    "dryden": DrydenTurbulence,
}


def make_wind(spec: WindModel | Mapping[str, Any] | str) -> WindModel:
    """Build a wind model from a model, a spec dict or a preset name.

    Args:
        spec: a :class:`WindModel` (a deep copy of it is returned: the model's episode state is
            never shared between the environments or resets it is given to); a preset name from ``WIND_PRESETS``; or a
            dict ``{"type": name, **constructor_kwargs}`` with type one of "constant",
            "random_constant", "discrete_gust", "dryden", or ``{"type": "sum", "components":
            [spec, ...]}``. A ``derived`` key (written by ``to_dict`` for the record) is ignored,
            so ``make_wind(model.to_dict())`` rebuilds the model.

    Returns:
        A new wind model (not yet reset).

    Raises:
        ValueError: unknown preset name or type (the message lists the available ones), or an
            invalid parameter.
    """
    if isinstance(spec, str):
        if spec not in WIND_PRESETS:
            raise ValueError(f"unknown wind preset {spec!r}; available presets: {sorted(WIND_PRESETS)}")
        return make_wind(copy.deepcopy(WIND_PRESETS[spec]))
    if isinstance(spec, Mapping):
        kwargs = {key: value for key, value in spec.items() if key not in ("type", "derived")}
        kind = spec.get("type")
        if kind == "sum":
            components = kwargs.pop("components", None)
            if kwargs or not isinstance(components, Sequence) or isinstance(components, str):
                raise ValueError(f"a sum spec must be {{'type': 'sum', 'components': [...]}}, got {spec!r}")
            return SumWind(*(make_wind(component) for component in components))
        if kind not in _WIND_TYPES:
            raise ValueError(f"unknown wind type {kind!r}; available types: {sorted([*_WIND_TYPES, 'sum'])}")
        try:
            return _WIND_TYPES[kind](**kwargs)
        except TypeError as error:
            raise ValueError(f"invalid parameters for wind type {kind!r}: {error}") from None
    if isinstance(spec, WindModel):
        # A copy: a wind model keeps its episode's state (time, draws, filter states), so one
        # object given to several environments, rows or resets must not be shared between them.
        try:
            return copy.deepcopy(spec)
        except Exception as exc:  # a user's model holding a file, a lock, a connection, ...
            warnings.warn(
                f"the wind model {type(spec).__name__} cannot be copied ({type(exc).__name__}: {exc}); it is used "
                "as it is, so it must not be given to more than one environment or vector env row",
                stacklevel=2,
            )
            return spec
    raise ValueError(
        f"spec must be a WindModel, a spec dict or a preset name among {sorted(WIND_PRESETS)}, got {spec!r}"
    )
