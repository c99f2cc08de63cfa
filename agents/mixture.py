"""stable-baselines3 VecEnvs built over the SB3 adapter (`agents.vec_env.SB3VectorEnv`): a mixture
of training tasks as one VecEnv (`agents.tasks`), and the agent's view of the observation."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvWrapper

from uav_payload_env.observation import AGENT_VIEW_DEFAULT, OBS_BOUND, agent_view, agent_view_dim, check_agent_view

__all__ = ["AgentViewVecEnv", "MixtureVecEnv"]


class MixtureVecEnv(VecEnv):
    """Several SB3 `VecEnv`s with the same spaces as one: rows 0..n_0-1 are the first part's, and
    so on. Steps, resets and seeds go to each part; infos are concatenated in row order."""

    def __init__(self, parts: list[VecEnv], names: list[str] | None = None) -> None:
        if not parts:
            raise ValueError("a mixture needs at least one part")
        first = parts[0]
        for part in parts[1:]:
            if part.observation_space != first.observation_space or part.action_space != first.action_space:
                raise ValueError("the parts of a mixture must have the same observation and action spaces")
        self.parts = list(parts)
        self.names = list(names) if names is not None else [str(i) for i in range(len(parts))]
        self.sizes = [p.num_envs for p in parts]
        self.offsets = np.cumsum([0, *self.sizes])
        super().__init__(int(self.offsets[-1]), first.observation_space, first.action_space)

    def _locate(self, indices) -> list[tuple[int, list[int]]]:
        """(part, local indices) for global row indices (None: all), in part order."""
        rows = self._get_indices(indices)
        found: dict[int, list[int]] = {}
        for i in rows:
            part = int(np.searchsorted(self.offsets, i, side="right") - 1)
            found.setdefault(part, []).append(int(i - self.offsets[part]))
        return sorted(found.items())

    def seed(self, seed: int | None = None):
        if seed is None:
            return [s for p in self.parts for s in p.seed(None)]
        return [s for j, p in enumerate(self.parts) for s in p.seed(int(seed) + int(self.offsets[j]))]

    def set_options(self, options=None) -> None:
        if options is None or isinstance(options, dict):
            for part in self.parts:
                part.set_options(options)
            return
        for j, part in enumerate(self.parts):
            part.set_options(list(options[self.offsets[j] : self.offsets[j + 1]]))

    def reset(self):
        return np.concatenate([p.reset() for p in self.parts])

    def step_async(self, actions) -> None:
        actions = np.asarray(actions)
        for j, part in enumerate(self.parts):
            part.step_async(actions[self.offsets[j] : self.offsets[j + 1]])

    def step_wait(self):
        results = [p.step_wait() for p in self.parts]
        obs = np.concatenate([r[0] for r in results])
        rewards = np.concatenate([r[1] for r in results])
        dones = np.concatenate([r[2] for r in results])
        infos = [info for r in results for info in r[3]]
        return obs, rewards, dones, infos

    def close(self) -> None:
        for part in self.parts:
            part.close()

    def get_attr(self, attr_name, indices=None):
        return [v for j, local in self._locate(indices) for v in self.parts[j].get_attr(attr_name, local)]

    def set_attr(self, attr_name, value, indices=None) -> None:
        for j, local in self._locate(indices):
            self.parts[j].set_attr(attr_name, value, local)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        return [
            v
            for j, local in self._locate(indices)
            for v in self.parts[j].env_method(method_name, *method_args, indices=local, **method_kwargs)
        ]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [v for j, local in self._locate(indices) for v in self.parts[j].env_is_wrapped(wrapper_class, local)]

    def get_images(self):
        return [image for part in self.parts for image in part.get_images()]


class AgentViewVecEnv(VecEnvWrapper):
    """`uav_payload_env.wrappers.AgentView` for an SB3 VecEnv of the environments (no residual
    extras): the same entries, row by row, with each row's action history restarted at its reset
    (the terminal observation keeps the history of the episode it ends)."""

    def __init__(self, venv: VecEnv, extras=AGENT_VIEW_DEFAULT, history: int = 0, hover_action=None) -> None:
        if venv.observation_space.shape != (36,):
            raise ValueError(f"the agent view needs the environment's 36 entries, got {venv.observation_space.shape}")
        self.extras = check_agent_view(extras)
        if isinstance(history, bool) or not isinstance(history, (int, np.integer)) or not 0 <= history <= 32:
            raise ValueError(f"history must be an integer in [0, 32], got {history!r}")
        self.history = int(history)
        space = gym.spaces.Box(-OBS_BOUND, OBS_BOUND, (agent_view_dim(self.extras, self.history),), np.float32)
        super().__init__(venv, observation_space=space)
        hover = venv.get_attr("hover_action")[0] if hover_action is None else hover_action
        self._hover = np.asarray(hover, dtype=np.float32).reshape(4)
        self._actions = np.tile(self._hover, (self.num_envs, self.history + 1))

    def _view(self, obs):
        return agent_view(obs, self.extras, self._actions[:, 4:] if self.history else None)

    def reset(self):
        obs = self.venv.reset()
        self._actions[:] = np.tile(self._hover, self.history + 1)
        return self._view(obs)

    def step_async(self, actions) -> None:
        if self.history:
            clipped = np.clip(np.asarray(actions, dtype=np.float32).reshape(self.num_envs, 4), -1.0, 1.0)
            self._actions = np.concatenate([clipped, self._actions[:, :-4]], axis=1)
        self.venv.step_async(actions)

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        for i in np.flatnonzero(dones):
            terminal = infos[i].get("terminal_observation")
            if terminal is not None:
                history = self._actions[i, 4:] if self.history else None
                infos[i]["terminal_observation"] = agent_view(terminal, self.extras, history)
        self._actions[dones] = np.tile(self._hover, self.history + 1)
        return self._view(obs), rewards, dones, infos
