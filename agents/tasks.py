"""Training tasks: a registered id, or a named mixture of them that one policy trains on.

Light to import (numpy alone): train.py checks its arguments against `TASKS` before it loads the
learning libraries.

    venv = make_task_env("all-tasks", 96, base=None, seed=0)   # 32 of each part, one VecEnv

A mixture is several native vector envs side by side in one stable-baselines3 `VecEnv`
(`agents.mixture.MixtureVecEnv`): each part keeps its own compiled step on its own reference grid (a vector env
steps in one compiled call only when its rows share the mission), and the policy sees their rows
as one batch. Environment i of the mixture resets with seed + i, as in one vector env.

`all-tasks` covers the conditions of every registered id: hover, the paper's mission and the
figure-eight, in winds of 0-8 m/s with a 1-cosine gust and light Dryden turbulence, with the
payload, rod, masses and drag randomized on the two missions (the hover task keeps its nominal
vehicle, as `UAVPayloadHover-v0`). `all-conditions` adds the registered missions as they are
(`UAVPayload-v0`, `UAVPayloadFigureEight-v0`, `UAVPayloadTurbulence-v0`: the nominal vehicle in the
paper's wind), which the randomized parts never hold exactly, at half the weight.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

__all__ = ["TASKS", "WIND_0_8", "TaskPart", "make_task_env", "split_rows", "task_parts"]

# Random constant wind of 0-8 m/s from any direction, one 1-cosine gust of 1-3 m/s, light Dryden
# turbulence: the widest winds of the registered ids (UAVPayloadHover-v0 reaches 8 m/s).
WIND_0_8 = MappingProxyType(
    {
        "type": "sum",
        "components": [
            {"type": "random_constant", "speed_range": [0.0, 8.0]},
            {"type": "discrete_gust", "amplitude_range": [1.0, 3.0]},
            "dryden_light",
        ],
    }
)


@dataclass(frozen=True)
class TaskPart:
    """One part of a mixture: `gymnasium.make_vec(env_id, **kwargs)` for `weight` of its rows,
    reported as `name` (default: the id) in the per-part metrics."""

    env_id: str
    kwargs: dict = field(default_factory=dict)
    weight: float = 1.0
    name: str | None = None

    @property
    def label(self) -> str:
        return self.name or self.env_id

    def to_dict(self) -> dict:
        record = {"env_id": self.env_id, "kwargs": _plain(self.kwargs), "weight": self.weight}
        return {**record, "name": self.name} if self.name else record


def _plain(value):
    if isinstance(value, (dict, MappingProxyType)):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


_RANDOMIZED = {"wind": WIND_0_8, "randomize": True, "initial_noise": 0.2}
TASKS: MappingProxyType[str, tuple[TaskPart, ...]] = MappingProxyType(
    {
        "all-tasks": (
            TaskPart("UAVPayloadHover-v0", {}),
            TaskPart("UAVPayload-v0", _RANDOMIZED),
            TaskPart("UAVPayloadFigureEight-v0", _RANDOMIZED),
        ),
        "all-conditions": (
            TaskPart("UAVPayloadHover-v0", {}),
            TaskPart("UAVPayload-v0", _RANDOMIZED, name="UAVPayload-v0:randomized"),
            TaskPart("UAVPayloadFigureEight-v0", _RANDOMIZED, name="UAVPayloadFigureEight-v0:randomized"),
            TaskPart("UAVPayload-v0", {}, 0.5),
            TaskPart("UAVPayloadFigureEight-v0", {}, 0.5),
            TaskPart("UAVPayloadTurbulence-v0", {}, 0.5),
        ),
    }
)


def task_parts(task: str) -> tuple[TaskPart, ...]:
    """The parts of a task: a mixture of `TASKS`, or a registered id alone."""
    import uav_payload_env

    if task in TASKS:
        return TASKS[task]
    if task in uav_payload_env.ENV_IDS:
        return (TaskPart(task),)
    raise ValueError(
        f"unknown task {task!r}; available: the mixtures {sorted(TASKS)} or a registered id {sorted(uav_payload_env.ENV_IDS)}"
    )


def split_rows(n_envs: int, parts: tuple[TaskPart, ...]) -> list[int]:
    """Rows per part: proportional to the weights, each at least 1, summing to n_envs."""
    if n_envs < len(parts):
        raise ValueError(f"a mixture of {len(parts)} parts needs at least {len(parts)} environments, got {n_envs}")
    weights = np.array([p.weight for p in parts], dtype=np.float64)
    exact = n_envs * weights / weights.sum()
    counts = np.maximum(1, np.floor(exact).astype(int))
    while counts.sum() < n_envs:  # the largest remainders first, ties to the earlier part
        counts[int(np.argmax(exact - counts))] += 1
    while counts.sum() > n_envs:
        counts[int(np.argmax(counts))] -= 1
    return [int(c) for c in counts]


def make_task_env(
    task: str, n_envs: int, base=None, seed: int | None = None, env_kwargs: dict | None = None, **residual_kwargs
):
    """An SB3 VecEnv of `task` (a registered id: `agents.vec_env.make_sb3_vec_env`; a mixture:
    `agents.mixture.MixtureVecEnv` of its parts, the rows split by weight), environment i seeded
    seed + i."""
    from .mixture import MixtureVecEnv
    from .vec_env import make_sb3_vec_env

    parts = task_parts(task)
    if len(parts) == 1 and task not in TASKS:
        return make_sb3_vec_env(task, n_envs, base=base, seed=seed, env_kwargs=env_kwargs, **residual_kwargs)
    venvs = []
    for part, rows in zip(parts, split_rows(n_envs, parts), strict=True):
        kwargs = {**_plain(part.kwargs), **(env_kwargs or {})}
        venvs.append(make_sb3_vec_env(part.env_id, rows, base=base, env_kwargs=kwargs, **residual_kwargs))
    mixture = MixtureVecEnv(venvs, names=[p.label for p in parts])
    if seed is not None:
        mixture.seed(seed)
    return mixture
