"""Throughput of the plant step: numpy reference against the compiled kernels (``kernels.dynamics``).

Run ``python -m uav_payload_env.bench_rk5``; it prints RK5 steps per second. Timings are
medians over repeats of ``time.perf_counter``; the flight is a hover in a steady wind with the
payload swinging, which stays finite for any number of steps (checked).
"""

from __future__ import annotations

import time

import numba
import numpy as np

from .kernels import dynamics as plant
from .params import UAVParams
from .simulation import plant_step
from .state import N_STATE

__all__ = ["benchmark_rk5", "median_seconds"]

_H = 0.002  # the paper's step [s]
_SUBSTEPS = 10  # RK5 steps per step_batch call: a 20 ms control step at h = 2 ms


def median_seconds(run, repeats: int) -> float:
    """Median wall time of `repeats` calls of `run()` [s] (time.perf_counter)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def reference_steps_per_s(n_reference_steps: int = 1000, repeats: int = 5) -> float:
    """RK5 steps per second of the NumPy reference (`simulation.plant_step`, one Python call per
    step; the median of repeats), on the flight of `benchmark_rk5`."""
    params = UAVParams()
    u = np.array([params.hover_thrust, 0.0, 0.0, 0.0])
    wind = np.array(params.wind)
    x0 = np.zeros(N_STATE)
    x0[6], x0[7] = 0.1, -0.2  # swinging payload: every term of the model is exercised

    def reference():
        x = x0
        for _ in range(n_reference_steps):
            x = plant_step(x, u, wind, wind, params, _H)

    return n_reference_steps / median_seconds(reference, repeats)


def benchmark_rk5(
    n_steps: int = 20000,
    n_reference_steps: int = 1000,
    batch_sizes: tuple[int, ...] = (1, 16, 256, 1024, 4096),
    repeats: int = 5,
) -> dict:
    """RK5 steps per second of each path.

    Args:
        n_steps: RK5 steps per timing of the compiled paths (per environment count for batches,
            rounded up to whole calls of 10 substeps).
        n_reference_steps: steps per timing of the numpy ``plant_step`` (about 0.3 ms each).
        batch_sizes: numbers of environments N for ``step_batch``.
        repeats: timings per figure; the median is reported.

    Returns:
        ``reference_plant_step``: numpy path, one Python call per step;
        ``compiled_rk5_python_loop``: ``rk5_plant_step`` called once per step from Python;
        ``compiled_rk5``: ``step_single`` running all steps in one call (no Python per step);
        ``batch``: {N: total RK5 steps per second of ``step_batch``}; ``threads``: numba threads.
    """
    plant.warmup()
    params = UAVParams()
    p = params.as_array()
    u = np.array([params.hover_thrust, 0.0, 0.0, 0.0])
    wind = np.array(params.wind)
    x0 = np.zeros(N_STATE)
    x0[6], x0[7] = 0.1, -0.2  # swinging payload: every term of the model is exercised

    work = np.empty(plant.WORK_SHAPE)
    out = np.empty(N_STATE)

    def python_loop():
        x = x0.copy()
        for _ in range(n_steps):
            plant.rk5_plant_step(x, u, wind, wind, p, _H, work, x)

    winds = np.broadcast_to(wind, (n_steps, 2, 3)).copy()

    def single():
        if plant.step_single(x0, u, winds, p, _H, n_steps, work, out) != plant.STATUS_OK:
            raise RuntimeError("benchmark flight became non-finite")

    result = {
        "reference_plant_step": reference_steps_per_s(n_reference_steps, repeats),
        "compiled_rk5_python_loop": n_steps / median_seconds(python_loop, repeats),
        "compiled_rk5": n_steps / median_seconds(single, repeats),
        "batch": {},
        "threads": numba.get_num_threads(),
    }
    for n_env in batch_sizes:
        X = np.tile(x0, (n_env, 1))
        U = np.tile(u, (n_env, 1))
        W = np.broadcast_to(wind, (n_env, _SUBSTEPS, 2, 3)).copy()
        P = np.tile(p, (n_env, 1))
        out_batch = np.empty_like(X)
        status = np.empty(n_env, dtype=np.int8)
        n_calls = -(-n_steps // (n_env * _SUBSTEPS))

        def batch(X=X, U=U, W=W, P=P, out_batch=out_batch, status=status, n_calls=n_calls):
            for _ in range(n_calls):
                plant.step_batch(X, U, W, P, _H, _SUBSTEPS, out_batch, status)
            if status.any():
                raise RuntimeError("benchmark flight became non-finite")

        seconds = median_seconds(batch, repeats)
        result["batch"][n_env] = n_calls * n_env * _SUBSTEPS / seconds
    return result


if __name__ == "__main__":
    figures = benchmark_rk5()
    print(f"numba threads: {figures['threads']}")
    for key in ("reference_plant_step", "compiled_rk5_python_loop", "compiled_rk5"):
        print(f"{key:>26}: {figures[key]:>12,.0f} RK5 steps/s")
    for n_env, rate in figures["batch"].items():
        print(f"{'step_batch N=' + str(n_env):>26}: {rate:>12,.0f} RK5 steps/s")
