"""Microseconds per step of the native vector env at N = 1024 with time-varying winds.

    python tools/wind_step_speed.py            # this checkout
    git worktree add /tmp/before REV && PYTHONPATH=/tmp/before python tools/wind_step_speed.py

For UAVPayloadRandomized-v0 (random constant + gust + Dryden), UAVPayloadTurbulence-v0 (Dryden on
the paper's mean wind) and UAVPayloadHover-v0 (random constant + gust): hover actions without a
time limit (no episode ends: the one-call step) and hover +- U(0.3) actions (about ten episode
ends per step, each reset in Python), 50 warm-up steps then 5 rounds of 40, the median; the
module's path first, so that two checkouts can be compared in turns. Only the public API.
"""

import time

import gymnasium as gym
import numpy as np

import uav_payload_env

ENVS = ("UAVPayloadRandomized-v0", "UAVPayloadTurbulence-v0", "UAVPayloadHover-v0")


def us_per_step(env_id: str, jitter: float, n: int = 1024) -> tuple[float, float]:
    """(microseconds per step, episode ends per step)."""
    envs = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", max_episode_steps=None)
    envs.reset(seed=0)
    hover = envs.unwrapped.hover_action
    rng = np.random.default_rng(0)
    actions = [(hover + rng.uniform(-jitter, jitter, (n, 4))).astype(np.float32) for _ in range(20)]
    for k in range(50):
        envs.step(actions[k % 20])
    times, ends = [], 0
    for _ in range(5):
        start = time.perf_counter()
        for k in range(40):
            _, _, terminated, truncated, _ = envs.step(actions[k % 20])
            ends += int((terminated | truncated).sum())
        times.append((time.perf_counter() - start) / 40)
    envs.close()
    return 1e6 * float(np.median(times)), ends / 200


def main() -> None:
    print(uav_payload_env.__file__)
    for env_id in ENVS:
        for label, jitter in (("hover", 0.0), ("hover +- 0.3", 0.3)):
            us, ends = us_per_step(env_id, jitter)
            print(f"{env_id}, {label}: {us:,.0f} us per step ({ends:.1f} episode ends per step)")


if __name__ == "__main__":
    main()
