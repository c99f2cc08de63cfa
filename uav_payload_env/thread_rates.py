"""Native vector env steps per second with one numba thread against several, per batch size: the
measurement behind `vector_env.AUTO_THREADS_MIN_ENVS`.

    python -m uav_payload_env.thread_rates [--sizes 1 2 4 ...] [--threads 1 2] [--seconds 1.5]

prints a Markdown table (median of `--repeats` runs of `--seconds` each, hover actions on
`UAVPayload-v0`, the runs of each size interleaved so that a change of load hits all counts).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from .vector_env import UAVPayloadVectorEnv

__all__ = ["measure"]

DEFAULT_SIZES = (1, 2, 4, 8, 16, 32, 64, 128, 256, 1024, 2048, 4096, 8192, 16384)


def _rate(num_envs: int, num_threads: int, seconds: float) -> float:
    envs = UAVPayloadVectorEnv(num_envs=num_envs, max_episode_steps=2000, num_threads=num_threads)
    envs.reset(seed=0)
    actions = np.tile(envs.hover_action, (num_envs, 1))
    for _ in range(5):  # compile or load the kernels, warm the caches
        envs.step(actions)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        envs.step(actions)
        steps += 1
    return num_envs * steps / (time.perf_counter() - start)


def measure(sizes=DEFAULT_SIZES, threads=(1, 2), seconds: float = 1.5, repeats: int = 3) -> dict:
    """{num_threads: {num_envs: median env steps per second}}."""
    samples = {t: {n: [] for n in sizes} for t in threads}
    for n in sizes:
        for _ in range(repeats):
            for t in threads:
                samples[t][n].append(_rate(n, t, seconds))
    return {t: {n: float(np.median(v)) for n, v in by_size.items()} for t, by_size in samples.items()}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=list(DEFAULT_SIZES))
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--seconds", type=float, default=1.5)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    rates = measure(args.sizes, args.threads, args.seconds, args.repeats)
    print("| N | " + " | ".join(str(n) for n in args.sizes) + " |")
    print("|---|" + "---|" * len(args.sizes))
    for t in args.threads:
        label = f"{t} thread" + ("s" if t > 1 else "")
        print(f"| {label} | " + " | ".join(f"{rates[t][n]:,.0f}" for n in args.sizes) + " |")


if __name__ == "__main__":
    main()
