"""Speed benchmark: prints the figures and writes them as JSON.

    python -m agents.bench [--out bench.json] [--quick]

Medians over repeated timings, on this machine:
- RK5 steps/s: the NumPy reference (`simulation.plant_step`) against the compiled kernel;
- `env.step` through `gym.make("UAVPayload-v0")` at the default 10 ms control period, with random
  actions and with the DOBC policy in the loop, and the real-time factor;
- the native vector env for N = 1, 16, 256, 1024, 4096 (env steps/s and RK5 steps/s), and the
  bare compiled `step_batch` at the same N (all threads, 10 substeps), and in turns with each
  vector env timing on that env's N, substeps and threads (`fraction_of_plant_kernel`);
- PPO (stable-baselines3) training throughput on this env against a trivial constant-time env with
  the same spaces and PPO settings, so the share of training time spent in the simulator is known;
  the runs are timed in turns and each ratio is the median of the rounds' ratios
  (`agents.bench_training.seconds_in_turns`).

Every `*steps_per_s` figure has a `*steps_per_s_ratio_to_numpy` beside it: the figure over the
NumPy reference's RK5 steps/s measured in the same run, so runs under different load compare
(tests/test_speed_bench.py asserts the targets on these ratios).

The figures of the controllers and of PPO are measured in `agents.bench_training`, imported only
inside the functions that run the benchmark.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from baselines.cli import DefaultsHelpFormatter, invoked_as, quiet_interrupt
from uav_payload_env.bench_rk5 import median_seconds

VECTOR_SIZES = (1, 16, 256, 1024, 4096)
QUICK_VECTOR_SIZES = (1, 16, 1024)  # 1024: the size of the speed targets (tests/test_speed_bench.py)
_TURN = 8  # bench_vector: calls per turn of the env and of the plant kernel


def bench_env(steps: int, repeats: int) -> dict:
    import gymnasium as gym

    import uav_payload_env  # noqa: F401
    from agents.bench_training import dobc_steps_per_s

    env = gym.make("UAVPayload-v0")
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 4)).astype(np.float32)
    actions[:, 0] = env.unwrapped.hover_action[0] + 0.05 * actions[:, 0]
    actions[:, 1:] *= 0.02

    def random_actions():
        env.reset(seed=0)
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()

    random_actions()  # warm up
    rate_random = steps / median_seconds(random_actions, repeats)
    rate_dobc = dobc_steps_per_s(env, steps, repeats)
    ctrl_dt = env.unwrapped.ctrl_dt
    return {
        "env_steps_per_s_random": rate_random,
        "env_steps_per_s_dobc": rate_dobc,
        "real_time_factor_random": rate_random * ctrl_dt,
        "real_time_factor_dobc": rate_dobc * ctrl_dt,
        "ctrl_dt": ctrl_dt,
    }


def bench_vector(total_steps: int, repeats: int, sizes=VECTOR_SIZES) -> dict:
    """Native vector env steps per second at each N, and the plant kernel alone in its conditions.

    The plant kernel alone is `step_batch` on the same N, substeps and numba threads as the
    vector env (a copy of its arrays), timed in turns with it 8 calls at a time (8 env steps, 8
    kernel calls, repeated; each block after one call not timed, so that each runs on its own
    data in the caches, as alone) after 1.5 s of warm-up steps, so that the host's drift hits
    both alike; `fraction_of_plant_kernel` is the median over the rounds of the ratio of their
    summed times. Timed a round at a time (33 env steps, then 33 kernel calls) the host's speed
    moved 1.6x between rounds and the rounds' ratios spread over 0.67-0.95 (median 0.87) at
    N = 1024; the ratio of the median rates of whole rounds moved over 0.73-0.89 between runs of
    the same code. Call by call (one env step, one kernel call, none
    untimed), each running on the other's data in the caches, gave 0.86-0.87 where this gave
    0.87 (N = 1024, twelve rounds of each in turns, twice).

    There are 3 x `repeats` rounds, each starting from a reset that is not timed: the hover
    actions end every episode of `UAVPayload-v0` in the same step (990, the position-error
    bound), and the 1,024 resets of that one step in a timed round made it an outlier (resets
    are timed apart: tools/reset_speed.py). That holds from N = 256 on; at N = 1 and 16 a round
    is longer than an episode (33,333 and 2,083 timed steps), so their figures include the
    resets of the episode ends in it, as before.
    """
    import gymnasium as gym
    import numba

    import uav_payload_env  # noqa: F401
    from uav_payload_env.kernels.dynamics import step_batch

    out = {}
    for n in sizes:
        envs = gym.make_vec("UAVPayload-v0", num_envs=n, vectorization_mode="vector_entry_point")
        envs.reset(seed=0)
        venv = envs.unwrapped
        hover = np.tile(venv.hover_action.astype(np.float32), (n, 1))
        rounds = 3 * repeats
        calls = max(20, total_steps // n // 3)
        # Warm-up: the kernels compiled, and num_threads="adaptive" past its first probes (they
        # thin out, from every 32 calls to every 4,096: steady state, as in a long run).
        warm_until = time.perf_counter() + 1.5
        while time.perf_counter() < warm_until:
            envs.step(hover)
        arrays = venv.kernel_arrays()
        plant = (venv.states.copy(), venv.last_inputs.copy(), arrays.substep_winds.copy(), arrays.params.copy())
        plant_out = np.empty_like(plant[0])
        status = np.empty(n, dtype=np.int8)

        def fresh(envs=envs, hover=hover):  # a reset, not timed, then one step (its resets done)
            envs.reset(seed=0)
            envs.step(hover)

        def round_seconds(
            envs=envs, hover=hover, plant=plant, plant_out=plant_out, status=status, venv=venv, calls=calls
        ):
            """One round: `calls` env steps and `calls` kernel calls, in turns a block of 8 of
            each, each block after one call not timed (its data back in the caches)."""
            env_s = kernel_s = 0.0
            caller_threads = numba.get_num_threads()
            try:
                for first in range(0, calls, _TURN):
                    block = min(_TURN, calls - first)
                    envs.step(hover)
                    start = time.perf_counter()
                    for _ in range(block):
                        envs.step(hover)
                    env_s += time.perf_counter() - start
                    numba.set_num_threads(venv.num_threads)  # the count the steps just ran on
                    step_batch(*plant, venv.sim_dt, venv.n_substeps, plant_out, status)
                    start = time.perf_counter()
                    for _ in range(block):
                        step_batch(*plant, venv.sim_dt, venv.n_substeps, plant_out, status)
                    kernel_s += time.perf_counter() - start
                    numba.set_num_threads(caller_threads)
            finally:
                numba.set_num_threads(caller_threads)
            return env_s, kernel_s

        step_batch(*plant, venv.sim_dt, venv.n_substeps, plant_out, status)  # warm up
        env_seconds, kernel_seconds = [], []
        for _ in range(rounds):
            fresh()
            env_s, kernel_s = round_seconds()
            env_seconds.append(env_s)
            kernel_seconds.append(kernel_s)
        rate = calls * n / float(np.median(env_seconds))
        kernel_rate = calls * n * venv.n_substeps / float(np.median(kernel_seconds))
        out[n] = {
            "env_steps_per_s": rate,
            "rk5_steps_per_s": rate * venv.n_substeps,
            "plant_kernel_rk5_steps_per_s": kernel_rate,
            # Round by round (the neighbouring timings), then the median.
            "fraction_of_plant_kernel": float(np.median(np.array(kernel_seconds) / np.array(env_seconds))),
            "num_threads": venv.num_threads,  # at the end (num_threads="adaptive": the count chosen)
            "thread_switches": venv.thread_switches,
        }
        envs.close()
    return out


def add_ratios_to_numpy(figures: dict, reference: float) -> dict:
    """Beside every figure whose key names steps per second (`*steps_per_s*`: a number, or a dict
    of numbers by N) in `figures` and its sub-dicts, `<key>_ratio_to_numpy`: the figure over
    `reference` (the NumPy reference's RK5 steps/s in the same run). Changes figures in place and
    returns it."""
    for key, value in list(figures.items()):
        if "steps_per_s" in str(key):
            ratio = {n: rate / reference for n, rate in value.items()} if isinstance(value, dict) else value / reference
            figures[f"{key}_ratio_to_numpy"] = ratio
        elif isinstance(value, dict):
            add_ratios_to_numpy(value, reference)
    return figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog=invoked_as(None, "agents.bench", "uav-bench"),
        description=__doc__.split("\n")[0],
        formatter_class=DefaultsHelpFormatter,
    )
    parser.add_argument("--out", type=Path, default=Path("bench.json"), help="JSON file to write")
    parser.add_argument("--quick", action="store_true", help="fewer repeats and steps (for tests)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    args = parser.parse_args(argv)
    if args.out.is_dir() or not args.out.name:  # checked before minutes of timing, not at the write
        parser.error(f"--out {args.out} is a directory; --out names the JSON file to write")
    for parent in args.out.parents:
        if parent.exists() and not parent.is_dir():
            parser.error(f"--out {args.out}: {parent} is not a directory")
    if args.out.exists() and not args.overwrite:
        parser.error(f"{args.out} exists; pass --overwrite to replace it")
    import numba

    # The training figures need agents (stable-baselines3), which builds on this package: imported
    # only when the benchmark runs, so that importing uav_payload_env never pulls it in.
    from agents.bench_training import bench_ppo
    from uav_payload_env.bench_rk5 import benchmark_rk5, reference_steps_per_s
    from uav_payload_env.io import atomic_write_text
    from uav_payload_env.kernels import dynamics

    repeats = 3 if args.quick else 5
    compile_s = dynamics.warmup()
    kernels = benchmark_rk5(
        n_steps=2000 if args.quick else 20000,
        n_reference_steps=300 if args.quick else 1000,
        batch_sizes=(1, 16) if args.quick else VECTOR_SIZES,
        repeats=repeats,
    )
    result = {
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "numba_threads": numba.get_num_threads(),
        },
        "first_call_compile_s_this_process": compile_s,
        "rk5": {
            "reference_numpy_steps_per_s": kernels["reference_plant_step"],
            "compiled_steps_per_s": kernels["compiled_rk5"],
            "compiled_one_call_per_step_steps_per_s": kernels["compiled_rk5_python_loop"],
            "ratio": kernels["compiled_rk5"] / kernels["reference_plant_step"],
            "step_batch_rk5_steps_per_s": kernels["batch"],
        },
        "env": bench_env(500 if args.quick else 10000, repeats),
        "vector_env": bench_vector(
            2000 if args.quick else 100_000, 7 if args.quick else 5, QUICK_VECTOR_SIZES if args.quick else VECTOR_SIZES
        ),
        "ppo": bench_ppo(2048 if args.quick else 32768, 1 if args.quick else 3),
    }
    # The reference again at the end: the ratios divide by the geometric mean of both, so that a
    # host whose speed drifts during the run (2x within minutes on the 2-core VM) shows in the
    # two figures instead of skewing every ratio one way.
    end = reference_steps_per_s(300 if args.quick else 1000, repeats)
    used = float(np.sqrt(kernels["reference_plant_step"] * end))
    result["rk5"]["reference_numpy_steps_per_s_end"] = end
    result["rk5"]["reference_numpy_steps_per_s_used"] = used
    add_ratios_to_numpy(result, used)
    atomic_write_text(args.out, json.dumps(result, indent=2) + "\n")
    r, e, p = result["rk5"], result["env"], result["ppo"]
    print(
        f"RK5 steps/s: reference {r['reference_numpy_steps_per_s']:,.0f} (at the end {r['reference_numpy_steps_per_s_end']:,.0f}; "
        f"the ratios use {r['reference_numpy_steps_per_s_used']:,.0f}), compiled {r['compiled_steps_per_s']:,.0f} (x{r['ratio']:.0f})"
    )
    print(
        f"gym.make('UAVPayload-v0').step: {e['env_steps_per_s_random']:,.0f}/s random actions "
        f"({e['real_time_factor_random']:.0f}x real time, {e['env_steps_per_s_random_ratio_to_numpy']:.1f}x NumPy), "
        f"{e['env_steps_per_s_dobc']:,.0f}/s with DOBC ({e['real_time_factor_dobc']:.0f}x, "
        f"{e['env_steps_per_s_dobc_ratio_to_numpy']:.1f}x NumPy)"
    )
    for n, v in result["vector_env"].items():
        print(
            f"vector env N={n:>5}: {v['env_steps_per_s']:>12,.0f} env steps/s, {v['rk5_steps_per_s']:>12,.0f} RK5 steps/s "
            f"({v['rk5_steps_per_s_ratio_to_numpy']:,.0f}x NumPy, {v['fraction_of_plant_kernel']:.2f} of the plant kernel alone)"
        )
    print(
        f"PPO: {p['ppo_steps_per_s_uav_env']:,.0f} steps/s on this env, {p['ppo_steps_per_s_trivial_env']:,.0f} on a "
        f"trivial env (ratio {p['ratio_uav_to_trivial']:.2f}); DOBC residual {p['ppo_steps_per_s_uav_env_dobc_residual']:,.0f} "
        f"(ratio {p['ratio_dobc_residual_to_trivial']:.2f}); train.py's default configuration "
        f"{p['ppo_steps_per_s_shipped_configuration']:,.0f} agent steps/s against "
        f"{p['ppo_steps_per_s_trivial_env_shipped_shapes']:,.0f} (ratio {p['ratio_shipped_configuration_to_trivial']:.2f})"
    )
    print(f"wrote {args.out}")
    return 0


main = quiet_interrupt(main, "nothing was written (the JSON file is written at the end)")

if __name__ == "__main__":
    raise SystemExit(main())
