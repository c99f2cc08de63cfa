"""The speed figures of `python -m uav_payload_env.bench` that need the packages built on the env.

`dobc_steps_per_s` times `env.step` with the DOBC baseline in the loop (`baselines`), and
`bench_ppo` PPO's training throughput (stable-baselines3, through `agents.vec_env`) on this env
against a trivial constant-time env with the same spaces and PPO settings. They live here, not in
`uav_payload_env`, so that the lowest package never imports the ones above it; the benchmark's
CLI (`uav_payload_env.bench`) imports this module when it runs, and its JSON keys are unchanged.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from uav_payload_env.bench_rk5 import median_seconds
from uav_payload_env.env import action_space, observation_space

__all__ = ["bench_ppo", "dobc_steps_per_s"]


def dobc_steps_per_s(env: gym.Env, steps: int, repeats: int) -> float:
    """`env.step` calls per second with the DOBC policy choosing the actions (median of repeats)."""
    from baselines.policy import BaselinePolicy

    policy = BaselinePolicy("dobc", env)

    def dobc():
        obs, _ = env.reset(seed=0)
        policy.reset(1)
        for _ in range(steps):
            a, _ = policy.predict(obs)
            obs, _, term, trunc, _ = env.step(a)
            if term or trunc:
                obs, _ = env.reset()
                policy.reset(1)

    return steps / median_seconds(dobc, repeats)


class _TrivialEnv(gym.Env):
    """The env's spaces and episode length, no simulation: the cost of PPO itself."""

    observation_space = observation_space()
    action_space = action_space()

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.k = 0
        return np.zeros(self.observation_space.shape, np.float32), {}

    def step(self, action):
        self.k += 1
        return np.zeros(self.observation_space.shape, np.float32), 0.0, False, self.k >= 2000, {}


def bench_ppo(timesteps: int, repeats: int) -> dict:
    """PPO steps per second on `UAVPayload-v0` (plain and as a DOBC residual) and on a trivial env."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    from agents.vec_env import make_sb3_vec_env

    torch.set_num_threads(1)

    def rate(make):
        def run():
            venv = make()
            model = PPO("MlpPolicy", venv, n_steps=256, batch_size=1024, n_epochs=10, device="cpu", seed=0)
            model.learn(timesteps)
            venv.close()

        return timesteps / median_seconds(run, repeats)

    ours = rate(lambda: make_sb3_vec_env("UAVPayload-v0", 16, base=None, seed=0))
    ours_residual = rate(lambda: make_sb3_vec_env("UAVPayload-v0", 16, base="dobc", seed=0))
    trivial = rate(lambda: make_vec_env(_TrivialEnv, n_envs=16))
    return {
        "ppo_steps_per_s_uav_env": ours,
        "ppo_steps_per_s_uav_env_dobc_residual": ours_residual,
        "ppo_steps_per_s_trivial_env": trivial,
        "ratio_uav_to_trivial": ours / trivial,
        "ratio_dobc_residual_to_trivial": ours_residual / trivial,
        "simulator_share_of_training_time": max(0.0, 1.0 - ours / trivial),
        "settings": {
            "n_envs": 16,
            "n_steps": 256,
            "batch_size": 1024,
            "n_epochs": 10,
            "timesteps": timesteps,
        },
    }
