"""Registered environment ids; registration happens on `import uav_payload_env`.

Time limits come from registration: the entry point `make_mission_env` wraps the env in a
`MissionTimeLimit`, a `TimeLimit` of round(mission duration / ctrl_dt) steps for the `ctrl_dt`
passed to `gym.make` (2000 steps for a 20 s mission at the default 0.01 s; 1000 at ctrl_dt =
0.02) and the episode's own trajectory (a `reset(options={"trajectory": ...})` of 3 s ends after
300 steps), so the spec carries no fixed `max_episode_steps`; the vector entry point applies the
same rule row by row. A `max_episode_steps` passed to `gym.make` or `gym.make_vec` shortens the
limit (for `gym.make` an outer `TimeLimit`): an episode never runs past its mission.
"""

from __future__ import annotations

import gymnasium as gym
from gymnasium.wrappers import TimeLimit

__all__ = ["ENV_IDS", "MissionTimeLimit", "make_mission_env", "mission_steps", "register_envs"]

_ENTRY = "uav_payload_env.registration:make_mission_env"

# id -> (kwargs, duration [s], description)
ENV_IDS: dict[str, tuple[dict, float, str]] = {
    "UAVPayload-v0": (
        {"trajectory": "paper", "wind": "paper"},
        20.0,
        "the paper's mission and constant wind (2, 1, 0) m/s, as in the reproduction",
    ),
    "UAVPayloadHover-v0": (
        {
            "trajectory": {"type": "hover", "duration": 10.0},
            "wind": {"type": "sum", "components": ["random_constant", "gusts"]},
        },
        10.0,
        "hold position under a random constant wind (0-8 m/s) plus a 1-cosine gust",
    ),
    "UAVPayloadFigureEight-v0": (
        {"trajectory": "figure_eight", "wind": "paper"},
        20.0,
        "figure-eight tracking in the paper's wind",
    ),
    "UAVPayloadTurbulence-v0": (
        {"trajectory": "paper", "wind": "paper_plus_dryden"},
        20.0,
        "the paper's mission in light Dryden turbulence on top of the paper's mean wind",
    ),
    "UAVPayloadRandomized-v0": (
        {
            "trajectory": "paper",
            "wind": {
                "type": "sum",
                "components": [
                    {"type": "random_constant", "speed_range": [0.0, 5.0]},
                    {"type": "discrete_gust", "amplitude_range": [1.0, 3.0]},
                    "dryden_light",
                ],
            },
            "randomize": True,
            "initial_noise": 0.2,
        },
        20.0,
        "training task: paper mission, random wind 0-5 m/s + 1-3 m/s gust + light turbulence, randomized payload, rod, masses and drag",
    ),
}


def mission_steps(duration: float, ctrl_dt: float) -> int:
    """Control steps of a mission: round(duration / ctrl_dt), at least 1."""
    return max(1, round(duration / ctrl_dt))


class MissionTimeLimit(TimeLimit):
    """`TimeLimit` at the end of each episode's mission: `mission_steps` of the trajectory the
    episode flies (`UAVPayloadEnv.mission_duration`, set at reset), not only the constructor's."""

    def __init__(self, env: gym.Env) -> None:
        base = env.unwrapped
        super().__init__(env, max_episode_steps=mission_steps(base.trajectory.duration, base.ctrl_dt))

    @property
    def spec(self):
        """The inner env's spec: no fixed `max_episode_steps` (TimeLimit writes its own into it, so
        `gym.make(env.spec)` would add a TimeLimit at the constructor's mission to every episode)."""
        return self.env.spec

    def reset(self, *, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        base = self.env.unwrapped
        self._max_episode_steps = mission_steps(base.mission_duration, base.ctrl_dt)
        return obs, info


def make_mission_env(**kwargs) -> gym.Env:
    """`UAVPayloadEnv(**kwargs)` truncated at the end of each episode's mission (`MissionTimeLimit`)."""
    from .env import UAVPayloadEnv

    return MissionTimeLimit(UAVPayloadEnv(**kwargs))


def register_envs() -> None:
    """Register every id in ENV_IDS (idempotent)."""
    for env_id, (kwargs, _, _) in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point=_ENTRY,
            vector_entry_point="uav_payload_env.vector_env:UAVPayloadVectorEnv",
            kwargs=dict(kwargs),
        )
