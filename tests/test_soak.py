"""Soak test (slow): 10 million environment steps of the vector env with random actions and
automatic resets under every wind preset; memory stays flat and every value finite.

Run with `pytest -m slow tests/test_soak.py -s`; it prints the figures recorded in
docs/robustness.md."""

import resource
import time

import gymnasium as gym
import numpy as np
import pytest

import uav_payload_env  # noqa: F401
from uav_payload_env.wind.models import WIND_PRESETS

TOTAL_STEPS = 10_000_000
N_ENVS = 1024


def rss_mib() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * resource.getpagesize() / 2**20


@pytest.mark.slow
def test_soak_ten_million_steps_all_wind_presets():
    presets = sorted(WIND_PRESETS)
    per_preset = -(-TOTAL_STEPS // len(presets))
    rng = np.random.default_rng(0)
    steps = episodes = 0
    memory = []
    start = time.time()
    for preset in presets:
        envs = gym.make_vec(
            "UAVPayloadRandomized-v0", num_envs=N_ENVS, vectorization_mode="vector_entry_point", wind=preset
        )
        obs, _ = envs.reset(seed=len(memory))
        hover = envs.unwrapped.hover_action
        ctrl_dt = envs.unwrapped.ctrl_dt
        calls = -(-per_preset // N_ENVS)
        flown = 0  # control steps of the episodes that ended, from their own episode_time
        done = np.zeros(N_ENVS, dtype=bool)
        for call in range(calls):
            actions = hover + rng.normal(0.0, 0.3, (N_ENVS, 4))  # random, often enough to crash
            obs, rewards, terminated, truncated, infos = envs.step(actions)
            assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rewards))
            assert np.all(np.isfinite(infos["state"]))
            done = terminated | truncated
            if done.any():
                episodes += int(np.sum(done))
                flown += int(np.sum(np.round(infos["episode_time"][done] / ctrl_dt)))
                if call < calls - 1:  # NEXT_STEP autoreset: the step after an episode is its reset
                    flown += int(np.sum(done))
        # Every env step is accounted for by an episode's own length, a reset step, or the
        # episodes still running: the autoreset bookkeeping loses or adds no step.
        running = int(np.sum(np.round(infos["time"][~done] / ctrl_dt)))
        assert flown + running == calls * N_ENVS, (flown, running, calls * N_ENVS)
        steps += calls * N_ENVS
        memory.append(rss_mib())
        envs.close()
    elapsed = time.time() - start
    print(f"\nsoak: {steps:,d} env steps, {episodes:,d} episodes, {elapsed:.0f} s, RSS per preset [MiB]: "
          + ", ".join(f"{m:.0f}" for m in memory))  # fmt: skip
    assert episodes > 1000  # automatic resets were exercised
    # Flat memory: after the first preset (numba, caches), no growth beyond 50 MiB.
    assert max(memory[1:]) - memory[0] < 50.0
