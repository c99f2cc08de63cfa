"""Microseconds per environment reset of the native vector env (`UAVPayloadVectorEnv._reset_one`,
what each episode end costs in Python), for three registered envs, 64 environments reset in turn
2,000 times after one full reset; the module's path first, so that two checkouts compare.

    python tools/reset_speed.py
    git worktree add /tmp/before REV && PYTHONPATH=/tmp/before python tools/reset_speed.py
"""

import time

import gymnasium as gym

import uav_payload_env


def main() -> None:
    print(uav_payload_env.__file__)
    for env_id in ("UAVPayloadRandomized-v0", "UAVPayloadHover-v0", "UAVPayload-v0"):
        envs = gym.make_vec(env_id, num_envs=64, vectorization_mode="vector_entry_point")
        envs.reset(seed=0)
        venv = envs.unwrapped
        start = time.perf_counter()
        for k in range(2000):
            venv._reset_one(k % 64, None, None)
        print(f"{env_id}: {(time.perf_counter() - start) / 2000 * 1e6:,.0f} us per reset")


if __name__ == "__main__":
    main()
