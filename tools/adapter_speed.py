"""Steps per second of the SB3 adapter (`agents.vec_env`) over the native vector env: alone, with
the batched DOBC under a torque residual, and in train.py's default configuration (the setpoint
residual over DOBC-tuned, held for 5 control steps, d_hat and its rate observed), each with the
fused agent step (`agents.held_step`, the default) and with the general path (`fused=False`:
one vector-env step and two baseline calls per control step), and the default configuration
with numba's two threads; 16 environments, zero actions, 3,000 agent steps after 200 of warm-up,
the cases in turns, the median of 3 rounds. Then, for the default configuration on one and on two
threads, the share of the agent step spent in its compiled call (`agents.held_step.held_step_batch`
timed inside the same loop), and the wind work of `UAVPayloadRandomized-v0` (random constant +
gusts + Dryden) left in Python, for one hold of 16 environments (25 simulation steps) and for one
control step of 1,024 (5 steps).

    python tools/adapter_speed.py
"""

import time

import numpy as np

import agents.vec_env as held_step  # the adapter's own binding of held_step_batch, the one it calls
from agents.vec_env import make_sb3_vec_env

DEFAULT = {"residual": "setpoint", "action_repeat": 5, "include_d_hat": True, "include_d_hat_rate": True}
CASES = (
    ("no base", None, {}),
    ("dobc, torque residual, fused", "dobc", {}),
    ("dobc, torque residual, general path", "dobc", {"fused": False}),
    ("train.py default, fused", "dobc-tuned", DEFAULT),
    ("train.py default, general path", "dobc-tuned", {**DEFAULT, "fused": False}),
    ("train.py default, fused, 2 numba threads", "dobc-tuned", {**DEFAULT, "env_kwargs": {"num_threads": 2}}),
)  # fmt: skip


def _rate(base, kwargs, steps=3000) -> float:
    venv = make_sb3_vec_env("UAVPayloadRandomized-v0", 16, base=base, seed=0, **kwargs)
    venv.reset()
    actions = np.zeros((16, venv.action_space.shape[0]), np.float32)
    for _ in range(200):
        venv.step(actions)
    start = time.perf_counter()
    for _ in range(steps):
        venv.step(actions)
    elapsed = time.perf_counter() - start
    venv.close()
    return steps * 16 / elapsed


def _compiled_share(threads: int, steps: int = 3000) -> tuple[float, float]:
    """(ms per agent step, ms of it in held_step_batch) for the default configuration."""
    kernel = held_step.held_step_batch
    spent = [0.0]

    def timed(*args):
        start = time.perf_counter()
        try:
            return kernel(*args)  # its return code: the adapter checks it
        finally:
            spent[0] += time.perf_counter() - start

    held_step.held_step_batch = timed
    try:
        venv = make_sb3_vec_env("UAVPayloadRandomized-v0", 16, base="dobc-tuned", seed=0,
                                env_kwargs={"num_threads": threads}, **DEFAULT)  # fmt: skip
        venv.reset()
        actions = np.zeros((16, venv.action_space.shape[0]), np.float32)
        for _ in range(200):
            venv.step(actions)
        spent[0] = 0.0
        start = time.perf_counter()
        for _ in range(steps):
            venv.step(actions)
        total = time.perf_counter() - start
        venv.close()
    finally:
        held_step.held_step_batch = kernel
    return 1e3 * total / steps, 1e3 * spent[0] / steps


def _wind_block_us(n_envs: int, n_steps: int, calls: int = 300) -> float:
    """Microseconds per hold of the wind work left in Python: `sample_wind_block` (the rows whose
    wind structure `wind.fused` does not know: none here) and `fused_wind_arrays` (the Dryden
    noise drawn from each row's generator, a block at a time); the winds themselves are computed
    inside the compiled steps."""
    import gymnasium as gym

    venv = gym.make_vec("UAVPayloadRandomized-v0", num_envs=n_envs, vectorization_mode="vector_entry_point").unwrapped
    venv.reset(seed=0)
    out = np.zeros((n_envs, n_steps, 3))

    def hold():
        venv.sample_wind_block(n_steps, out)
        venv.fused_wind_arrays(n_steps)
        venv._wind_sampler._batch.parts[2].cursor += n_steps  # as the compiled steps advance it

    for _ in range(10):
        hold()
    start = time.perf_counter()
    for _ in range(calls):
        hold()
    return 1e6 * (time.perf_counter() - start) / calls


def main() -> None:
    rates = {label: [] for label, _, _ in CASES}
    for _ in range(3):
        for label, base, kwargs in CASES:
            rates[label].append(_rate(base, kwargs))
    for label, _, kwargs in CASES:
        rate = float(np.median(rates[label]))
        repeat = kwargs.get("action_repeat", 1)
        print(f"{label}: {rate:,.0f} agent steps/s, {rate * repeat:,.0f} env steps/s")
    for threads in (1, 2):
        total, compiled = _compiled_share(threads)
        print(
            f"train.py default, {threads} thread(s): {total:.3f} ms per agent step of 16 envs, {compiled:.3f} ms of it compiled"
        )
    for n_envs, n_steps in ((16, 25), (1024, 5)):
        us = _wind_block_us(n_envs, n_steps)
        print(f"wind of UAVPayloadRandomized-v0 left in Python, {n_envs} envs x {n_steps} steps: {us:,.1f} us per hold")


if __name__ == "__main__":
    main()
