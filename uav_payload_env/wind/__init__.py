"""Wind: drag forces (Eq. 31, sign corrected) and wind-field scenarios.

One module per family of models (`steady`, `gust`, `dryden`, `sum`), `make_wind` and the presets
in `models`, the batched sampling of N environments in `batched` and `fused`.
"""

from .drag import disturbance_forces, drag_force
from .models import (
    WIND_PRESETS,
    ConstantWind,
    DiscreteGust,
    DrydenTurbulence,
    RandomConstantWind,
    SumWind,
    WindModel,
    make_wind,
)

__all__ = [
    "WIND_PRESETS",
    "ConstantWind",
    "DiscreteGust",
    "DrydenTurbulence",
    "RandomConstantWind",
    "SumWind",
    "WindModel",
    "disturbance_forces",
    "drag_force",
    "make_wind",
]
