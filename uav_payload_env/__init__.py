"""uav-payload-env: a multirotor with a rod-suspended payload in wind (Euler-Lagrange model, RK5).

Importing the package registers the Gymnasium ids listed in `uav_payload_env.registration.ENV_IDS`
(`UAVPayload-v0`, `UAVPayloadHover-v0`, `UAVPayloadFigureEight-v0`, `UAVPayloadTurbulence-v0`,
`UAVPayloadRandomized-v0`). The numerical modules (dynamics, integrators, wind, trajectories,
metrics, linearize) do not import gymnasium.
"""

from .params import UAVParams

__version__ = "0.1.0"

__all__ = ["ENV_IDS", "UAVParams", "__version__", "make"]


def _register() -> None:
    from .registration import register_envs

    register_envs()


def make(env_id: str, **kwargs):
    """`gymnasium.make` with an error that lists the available ids when `env_id` is unknown."""
    import gymnasium as gym

    from .registration import ENV_IDS

    if env_id not in ENV_IDS:
        raise ValueError(f"unknown environment id {env_id!r}; available: {sorted(ENV_IDS)}")
    return gym.make(env_id, **kwargs)


try:
    import gymnasium as _gym  # noqa: F401
except ImportError:  # the numerical core works without gymnasium
    pass
else:
    _register()

from .registration import ENV_IDS  # noqa: E402
