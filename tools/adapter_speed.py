"""Env steps per second of the SB3 adapter (`agents.vec_env`) over the native vector env, alone and
with the batched DOBC under the residual: 16 environments, zero actions, 3,000 steps after 200 of
warm-up.

    python tools/adapter_speed.py
"""

import time

import numpy as np

from agents.vec_env import make_sb3_vec_env


def main() -> None:
    for base in (None, "dobc"):
        venv = make_sb3_vec_env("UAVPayloadRandomized-v0", 16, base=base, seed=0)
        venv.reset()
        actions = np.zeros((16, 4), np.float32)
        for _ in range(200):
            venv.step(actions)
        steps = 3000
        start = time.perf_counter()
        for _ in range(steps):
            venv.step(actions)
        elapsed = time.perf_counter() - start
        print(f"base {base}: {steps * 16 / elapsed:,.0f} env steps/s")


if __name__ == "__main__":
    main()
