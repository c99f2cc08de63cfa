"""The native vector env at N = 1024 against the bare plant kernel on a fixed numba thread count.

    python tools/vector_fraction.py THREADS     # 1, 2, ... or adaptive

`python -m uav_payload_env.bench` reports this fraction for the vector env's default thread count
(num_threads="adaptive"); this prints it for a given count: hover actions on `UAVPayload-v0`,
after 100 warm-up steps, 5 rounds of 100 env steps and 100 `kernels.dynamics.step_batch` calls in
turns, the medians' ratio.
"""

import sys
import time

import gymnasium as gym
import numba
import numpy as np

import uav_payload_env  # noqa: F401
from uav_payload_env.kernels.dynamics import step_batch


def main(mode: str) -> None:
    n = 1024
    setting = int(mode) if mode.isdigit() else mode
    envs = gym.make_vec("UAVPayload-v0", num_envs=n, vectorization_mode="vector_entry_point", num_threads=setting)
    envs.reset(seed=0)
    venv = envs.unwrapped
    hover = np.tile(venv.hover_action.astype(np.float32), (n, 1))
    for _ in range(100):
        envs.step(hover)
    plant = (venv.states.copy(), venv.last_inputs.copy(), venv._W.copy(), venv._P.copy())
    out, status = np.empty_like(plant[0]), np.empty(n, dtype=np.int8)
    numba.set_num_threads(venv.num_threads)
    env_rates, kernel_rates = [], []
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(100):
            envs.step(hover)
        env_rates.append(100 * n * venv.n_substeps / (time.perf_counter() - start))
        start = time.perf_counter()
        for _ in range(100):
            step_batch(*plant, venv.sim_dt, venv.n_substeps, out, status)
        kernel_rates.append(100 * n * venv.n_substeps / (time.perf_counter() - start))
    env_rate, kernel_rate = float(np.median(env_rates)), float(np.median(kernel_rates))
    print(
        f"num_threads={mode} ({venv.num_threads} in use): vector env {env_rate:,.0f} RK5 steps/s, "
        f"plant kernel {kernel_rate:,.0f}, fraction {env_rate / kernel_rate:.3f}"
    )


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "adaptive")
