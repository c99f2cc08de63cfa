"""Steps per second of the SB3 adapter (`agents.vec_env`) over the native vector env: alone, with
the batched DOBC under a torque residual, and in train.py's default configuration (the setpoint
residual over DOBC-tuned, held for 5 control steps, d_hat and its rate observed); 16
environments, zero actions, 3,000 agent steps after 200 of warm-up.

    python tools/adapter_speed.py
"""

import time

import numpy as np

from agents.vec_env import make_sb3_vec_env

CASES = (
    ("no base", None, {}),
    ("dobc, torque residual", "dobc", {}),
    ("train.py default", "dobc-tuned",
     {"residual": "setpoint", "action_repeat": 5, "include_d_hat": True, "include_d_hat_rate": True}),
)  # fmt: skip


def main() -> None:
    for label, base, kwargs in CASES:
        venv = make_sb3_vec_env("UAVPayloadRandomized-v0", 16, base=base, seed=0, **kwargs)
        venv.reset()
        actions = np.zeros((16, venv.action_space.shape[0]), np.float32)
        for _ in range(200):
            venv.step(actions)
        steps = 3000
        start = time.perf_counter()
        for _ in range(steps):
            venv.step(actions)
        elapsed = time.perf_counter() - start
        repeat = kwargs.get("action_repeat", 1)
        print(f"{label}: {steps * 16 / elapsed:,.0f} agent steps/s, {steps * 16 * repeat / elapsed:,.0f} env steps/s")


if __name__ == "__main__":
    main()
