"""Wind: drag forces (Eq. 31) and wind-field scenarios."""

from .drag import disturbance_forces, drag_force

__all__ = ["disturbance_forces", "drag_force"]
