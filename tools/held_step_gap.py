"""Does the time between two agent steps slow the compiled call of the next one?

    python tools/held_step_gap.py [--rounds 4]

Inside PPO the adapter's compiled call (`agents.held_step.held_step_batch`) has about 1 ms of
other work between two calls (the policy, the rollout buffer); `tools/adapter_ab.py` times it with
nothing between them. If numba's worker threads went to sleep in the gap and woke late, the call
on two threads would be slower after a gap. Here: the adapter's default agent step (16 envs of
`UAVPayloadRandomized-v0`, the setpoint residual over DOBC-tuned held 5 control steps, actions
U(-0.3, 0.3) from a fixed seed) on one and on two numba threads, with a busy-wait of 0, 0.3 or
1.3 ms in Python after each step, and on two threads also with `numba.set_parallel_chunksize(1)`
(dynamic scheduling: the main thread takes rows while the worker wakes). Per setting and round:
ms per call of the compiled call over 200 agent steps; printed: the minimum and the median of the
rounds.
"""

from __future__ import annotations

import argparse
import time

import numba
import numpy as np

import agents.vec_env
from agents.vec_env import make_sb3_vec_env


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=4)
    args = parser.parse_args(argv)
    clock = [0.0]
    kernel = agents.vec_env.held_step_batch

    def timed(*a):
        start = time.perf_counter()
        try:
            return kernel(*a)
        finally:
            clock[0] += time.perf_counter() - start

    agents.vec_env.held_step_batch = timed  # the adapter's own binding, the one it calls
    kwargs = {"residual": "setpoint", "action_repeat": 5, "include_d_hat": True, "include_d_hat_rate": True}
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (200, 16, 6)).astype(np.float32)
    envs = {t: make_sb3_vec_env("UAVPayloadRandomized-v0", 16, base="dobc-tuned", seed=0,
                                env_kwargs={"num_threads": t}, **kwargs) for t in (1, 2)}  # fmt: skip
    for venv in envs.values():
        venv.reset()
        for a in actions:
            venv.step(a)

    def busy(ms: float) -> None:
        end = time.perf_counter() + 1e-3 * ms
        while time.perf_counter() < end:
            pass

    settings = [(gap, chunk, t) for gap in (0.0, 0.3, 1.3) for t in (1, 2) for chunk in (0, 1) if t == 2 or chunk == 0]
    results: dict[tuple, list[float]] = {s: [] for s in settings}
    for _ in range(args.rounds):
        for gap, chunk, t in settings:
            previous = numba.get_parallel_chunksize()
            numba.set_parallel_chunksize(chunk)
            clock[0] = 0.0
            try:
                for a in actions:
                    envs[t].step(a)
                    if gap:
                        busy(gap)
            finally:
                numba.set_parallel_chunksize(previous)
            results[(gap, chunk, t)].append(1e3 * clock[0] / len(actions))
    print(f"ms per compiled call (16 envs x 5 control steps), min / median of {args.rounds} rounds of 200 calls:")
    for (gap, chunk, t), values in results.items():
        schedule = "static" if chunk == 0 else "chunksize 1"
        print(f"  gap {gap:3.1f} ms, {t} thread(s), {schedule:11s}: {min(values):.3f} / {np.median(values):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
