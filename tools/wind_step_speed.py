"""The native vector env at N = 1024 with time-varying winds: what the sixth session's one-call
step gains, each variant timed in turns with the others in one process (the host's speed moved 2x
within minutes; neighbouring timings move alike).

    python tools/wind_step_speed.py

For UAVPayloadRandomized-v0 (random constant + gust + Dryden), UAVPayloadTurbulence-v0 (Dryden on
the paper's mean wind) and UAVPayloadHover-v0 (random constant + gust), with hover actions and no
time limit ("hover": few or no episode ends) and hover +- U(0.3) ("jitter": about ten episode
ends per step), three vector envs of the same seed:

- "default": the wind computed inside the compiled call (`wind.fused`), the rows that reset in a
  step skipped by the call;
- "wind in Python": the wind sampled by the batched sampler before the call (no fused view);
- "resets general": as the default, but a step in which any environment resets takes the general
  path (as before the sixth session).

50 warm-up steps each, then 7 rounds of 30 steps of each variant in turns; printed: the median
microseconds per step and the median over the rounds of each variant's time over the default's.
"""

import time
import types

import gymnasium as gym
import numpy as np

import uav_payload_env  # noqa: F401

ENVS = ("UAVPayloadRandomized-v0", "UAVPayloadTurbulence-v0", "UAVPayloadHover-v0")
VARIANTS = ("default", "wind in Python", "resets general")


def _make(env_id: str, variant: str, n: int):
    envs = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", max_episode_steps="never")
    venv = envs.unwrapped
    if variant == "wind in Python":
        venv._wind_sampler.fused = None  # every reset then marks its row as not fused
    if variant == "resets general":
        common = venv._common_case
        venv._common_case = types.MethodType(lambda self, resetting: not resetting.any() and common(resetting), venv)
    envs.reset(seed=0)
    assert venv._fused.any() == (variant != "wind in Python")
    return envs


def compare(env_id: str, jitter: float, n: int = 1024, rounds: int = 7, steps: int = 30) -> dict:
    """variant -> (median microseconds per step, median time ratio to the default)."""
    rng = np.random.default_rng(0)
    envs = {variant: _make(env_id, variant, n) for variant in VARIANTS}
    hover = envs["default"].unwrapped.hover_action
    actions = [(hover + rng.uniform(-jitter, jitter, (n, 4))).astype(np.float32) for _ in range(20)]
    for venv in envs.values():
        for k in range(50):
            venv.step(actions[k % 20])
    seconds = {variant: [] for variant in VARIANTS}
    for _ in range(rounds):
        for variant, venv in envs.items():
            start = time.perf_counter()
            for k in range(steps):
                venv.step(actions[k % 20])
            seconds[variant].append((time.perf_counter() - start) / steps)
    base = np.array(seconds["default"])
    return {
        variant: (1e6 * float(np.median(times)), float(np.median(np.array(times) / base)))
        for variant, times in seconds.items()
    }


def main() -> None:
    for env_id in ENVS:
        for label, jitter in (("hover", 0.0), ("jitter", 0.3)):
            result = compare(env_id, jitter)
            figures = ", ".join(f"{v} {us:,.0f} us ({ratio:.2f}x)" for v, (us, ratio) in result.items())
            print(f"{env_id}, {label}: {figures}")


if __name__ == "__main__":
    main()
