"""uav-payload-env: a multirotor with a rod-suspended payload in wind (Euler-Lagrange model, RK5)."""

from .params import UAVParams

__version__ = "0.1.0"

__all__ = ["UAVParams", "__version__"]
