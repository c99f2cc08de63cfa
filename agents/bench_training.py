"""The speed figures of `python -m agents.bench` that need the packages built on the env.

`dobc_steps_per_s` times `env.step` with the DOBC baseline in the loop (`baselines`), and
`bench_ppo` PPO's training throughput (stable-baselines3, through `agents.vec_env`) on this env
against a trivial constant-time env with the same spaces and PPO settings. They live here, not in
`uav_payload_env`, so that the lowest package never imports the ones above it; the benchmark's
CLI (`agents.bench`) imports this module when it runs, and its JSON keys are unchanged.
"""

from __future__ import annotations

import time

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

    def __init__(self, obs_dim: int | None = None, act_dim: int | None = None, episode_steps: int = 2000) -> None:
        if obs_dim is not None:
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        if act_dim is not None:
            self.action_space = gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32)
        self.episode_steps = episode_steps

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.k = 0
        return np.zeros(self.observation_space.shape, np.float32), {}

    def step(self, action):
        self.k += 1
        return np.zeros(self.observation_space.shape, np.float32), 0.0, False, self.k >= self.episode_steps, {}


def seconds_in_turns(runs: dict, repeats: int) -> dict:
    """Wall times [s] of `repeats` rounds, each calling every run of `runs` (name -> callable)
    once in turn: name -> list of times. A ratio of two runs is taken round by round (their
    neighbouring calls), so that a host whose speed drifts (2x within minutes on the 2-core VM)
    moves both alike."""
    seconds = {name: [] for name in runs}
    for _ in range(repeats):
        for name, run in runs.items():
            start = time.perf_counter()
            run()
            seconds[name].append(time.perf_counter() - start)
    return seconds


def _ratio(seconds: dict, reference: str, subject: str) -> float:
    """The speed of `subject` relative to `reference`: the median over the rounds of
    (time of reference) / (time of subject)."""
    return float(np.median(np.array(seconds[reference]) / np.array(seconds[subject])))


def bench_ppo(timesteps: int, repeats: int) -> dict:
    """PPO steps per second on `UAVPayload-v0` (plain and as a DOBC residual) and on a trivial env."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    from agents.vec_env import make_sb3_vec_env

    torch.set_num_threads(1)

    def training(make):
        def run():
            venv = make()
            model = PPO("MlpPolicy", venv, n_steps=256, batch_size=1024, n_epochs=10, device="cpu", seed=0)
            model.learn(timesteps)
            venv.close()

        return run

    seconds = seconds_in_turns(
        {
            "ours": training(lambda: make_sb3_vec_env("UAVPayload-v0", 16, base=None, seed=0)),
            "residual": training(lambda: make_sb3_vec_env("UAVPayload-v0", 16, base="dobc", seed=0)),
            "trivial": training(lambda: make_vec_env(_TrivialEnv, n_envs=16)),
        },
        repeats,
    )
    ours, ours_residual, trivial = (timesteps / float(np.median(seconds[k])) for k in ("ours", "residual", "trivial"))
    shipped = bench_shipped_configuration(timesteps, repeats)
    return {
        **shipped,
        "ppo_steps_per_s_uav_env": ours,
        "ppo_steps_per_s_uav_env_dobc_residual": ours_residual,
        "ppo_steps_per_s_trivial_env": trivial,
        "ratio_uav_to_trivial": _ratio(seconds, "trivial", "ours"),
        "ratio_dobc_residual_to_trivial": _ratio(seconds, "trivial", "residual"),
        "simulator_share_of_training_time": max(0.0, 1.0 - _ratio(seconds, "trivial", "ours")),
        "settings": {
            "n_envs": 16,
            "n_steps": 256,
            "batch_size": 1024,
            "n_epochs": 10,
            "timesteps": timesteps,
        },
    }


def bench_shipped_configuration(timesteps: int, repeats: int) -> dict:
    """PPO with train.py's default configuration (`agents.ppo.PPOConfig`, the setpoint residual
    over DOBC-tuned held for 5 control steps, d_hat and its rate observed) against the same PPO on
    a trivial env with the same observation and action shapes, in agent steps per second."""
    import argparse

    import torch
    from stable_baselines3.common.env_util import make_vec_env

    from agents.ppo import PPOConfig, make_ppo
    from agents.train import build_parser, check_args
    from agents.training import residual_kwargs_of
    from agents.vec_env import make_sb3_vec_env

    torch.set_num_threads(1)
    parser = build_parser()
    args = parser.parse_args(["--out", "unused"])
    check_args(argparse.ArgumentParser(), args)
    kwargs = residual_kwargs_of(args)
    config = PPOConfig()
    rollout = config.n_envs * config.n_steps
    steps = max(timesteps, rollout)

    def shipped():
        return make_sb3_vec_env(args.env, config.n_envs, base=args.base, seed=0, **kwargs)

    probe = shipped()
    obs_dim, act_dim = probe.observation_space.shape[0], probe.action_space.shape[0]
    probe.close()

    def training(make):
        def run():
            venv = make()
            model = make_ppo(venv, config, seed=0)
            model.learn(steps)
            venv.close()

        return run

    def trivial_env():
        return make_vec_env(_TrivialEnv, n_envs=config.n_envs, env_kwargs={
            "obs_dim": obs_dim, "act_dim": act_dim, "episode_steps": 2048 // kwargs.get("action_repeat", 1)})  # fmt: skip

    seconds = seconds_in_turns({"ours": training(shipped), "trivial": training(trivial_env)}, repeats)
    ours, trivial = (steps / float(np.median(seconds[k])) for k in ("ours", "trivial"))
    return {
        "ppo_steps_per_s_shipped_configuration": ours,
        "ppo_steps_per_s_trivial_env_shipped_shapes": trivial,
        "ratio_shipped_configuration_to_trivial": _ratio(seconds, "trivial", "ours"),
        "shipped_configuration": {"base": args.base, **kwargs, **config.to_dict(), "timesteps": steps},
    }
