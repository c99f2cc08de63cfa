"""Physical parameters of the UAV-payload system (paper, Section 4)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from .bounds import MAX_DRAG_COEFFICIENT, MAX_ROD_LENGTH, MAX_WIND_SPEED

__all__ = [
    "N_PARAMS",
    "PARAM_C_D_P",
    "PARAM_C_D_V",
    "PARAM_G",
    "PARAM_I_XX",
    "PARAM_I_YY",
    "PARAM_I_ZZ",
    "PARAM_L",
    "PARAM_M",
    "PARAM_M_P",
    "UAVParams",
]

# Entries of `UAVParams.as_array()`, the parameter vector every compiled kernel reads.
PARAM_M = 0
PARAM_I_XX = 1
PARAM_I_YY = 2
PARAM_I_ZZ = 3
PARAM_G = 4
PARAM_M_P = 5
PARAM_L = 6
PARAM_C_D_V = 7
PARAM_C_D_P = 8
N_PARAMS = 9


@dataclass(frozen=True)
class UAVParams:
    """Physical parameters in SI units; defaults are the paper's values (Section 4).

    Attributes:
        m: UAV mass [kg].
        I_xx: UAV principal moment of inertia about the body i axis [kg m^2].
        I_yy: UAV principal moment of inertia about the body j axis [kg m^2].
        I_zz: UAV principal moment of inertia about the body k axis [kg m^2].
        g: gravitational acceleration, along +k (k points down) [m/s^2].
        m_p: payload mass [kg].
        l: length of the massless rigid rod from the UAV centre of mass to the payload, at most
            ``bounds.MAX_ROD_LENGTH`` = 100 m [m].
        C_d_v: quadratic drag coefficient of the UAV, force = C_d |v_rel| v_rel, at most
            ``bounds.MAX_DRAG_COEFFICIENT`` = 100 kg/m [kg/m] (Eq. 31).
        C_d_p: quadratic drag coefficient of the payload, at most 100 kg/m [kg/m] (Eq. 31).
        wind: constant wind velocity in the inertial frame (i, j, k), speed at most
            ``bounds.MAX_WIND_SPEED`` = 150 m/s [m/s].
    """

    m: float = 2.0
    I_xx: float = 0.04
    I_yy: float = 0.04
    I_zz: float = 0.03
    g: float = 9.81
    m_p: float = 0.4
    l: float = 2.0
    C_d_v: float = 0.1875
    C_d_p: float = 0.0122
    wind: tuple[float, float, float] = field(default=(2.0, 1.0, 0.0))

    _POSITIVE = ("m", "I_xx", "I_yy", "I_zz", "m_p", "l")
    _NON_NEGATIVE = ("g", "C_d_v", "C_d_p")
    # Upper bounds that keep the drag and everything computed from it finite (uav_payload_env.bounds).
    _MAXIMA = {"l": MAX_ROD_LENGTH, "C_d_v": MAX_DRAG_COEFFICIENT, "C_d_p": MAX_DRAG_COEFFICIENT}

    def __post_init__(self) -> None:
        for name in self._POSITIVE + self._NON_NEGATIVE:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise ValueError(f"UAVParams.{name} must be a real number, got {value!r}")
            value = float(value)
            if not math.isfinite(value):
                raise ValueError(f"UAVParams.{name} must be finite, got {value!r}")
            if name in self._POSITIVE and value <= 0.0:
                raise ValueError(f"UAVParams.{name} must be > 0, got {value!r}")
            if name in self._NON_NEGATIVE and value < 0.0:
                raise ValueError(f"UAVParams.{name} must be >= 0, got {value!r}")
            if value > self._MAXIMA.get(name, math.inf):
                raise ValueError(f"UAVParams.{name} must be <= {self._MAXIMA[name]:g}, got {value!r}")
            object.__setattr__(self, name, value)
        # The rotational block of M(q) is W^T J W; J must be a physical inertia tensor.
        if self.I_xx + self.I_yy < self.I_zz or self.I_yy + self.I_zz < self.I_xx or self.I_xx + self.I_zz < self.I_yy:
            raise ValueError(
                "UAVParams inertias violate the triangle inequality of a rigid body: "
                f"I_xx={self.I_xx}, I_yy={self.I_yy}, I_zz={self.I_zz}"
            )
        try:
            wind = tuple(float(w) for w in self.wind)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"UAVParams.wind must be three real numbers, got {self.wind!r}") from exc
        if len(wind) != 3 or not all(math.isfinite(w) for w in wind):
            raise ValueError(f"UAVParams.wind must be three finite numbers, got {self.wind!r}")
        if math.hypot(*wind) > MAX_WIND_SPEED:
            raise ValueError(f"UAVParams.wind must have a speed <= {MAX_WIND_SPEED:g} m/s, got {self.wind!r}")
        object.__setattr__(self, "wind", wind)

    @property
    def total_mass(self) -> float:
        """m + m_p [kg]."""
        return self.m + self.m_p

    @property
    def hover_thrust(self) -> float:
        """U1 at hover, -(m + m_p) g [N] (negative: thrust points along -k, up)."""
        return -(self.m + self.m_p) * self.g

    def replace(self, **changes) -> UAVParams:
        """Return a copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)

    def as_array(self) -> np.ndarray:
        """Scalar parameters packed for compiled kernels, shape (N_PARAMS,), at the indices
        PARAM_M, PARAM_I_XX, PARAM_I_YY, PARAM_I_ZZ, PARAM_G, PARAM_M_P, PARAM_L, PARAM_C_D_V,
        PARAM_C_D_P (the order of the fields)."""
        packed = np.empty(N_PARAMS, dtype=np.float64)
        packed[PARAM_M] = self.m
        packed[PARAM_I_XX] = self.I_xx
        packed[PARAM_I_YY] = self.I_yy
        packed[PARAM_I_ZZ] = self.I_zz
        packed[PARAM_G] = self.g
        packed[PARAM_M_P] = self.m_p
        packed[PARAM_L] = self.l
        packed[PARAM_C_D_V] = self.C_d_v
        packed[PARAM_C_D_P] = self.C_d_p
        return packed

    def to_dict(self) -> dict:
        """Plain dict for JSON."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
