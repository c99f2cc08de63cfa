"""The time budget of the PPO target of issue 15, measured: what the environment may cost per agent
step for PPO in train.py's default configuration to run at 0.8 of its speed on a trivial env.

    python tools/ppo_budget.py [--threads 1|2]   # about 30 s; numba threads of the env, default
                                                 # its own (num_threads="adaptive")

PPO (train.py's `PPOConfig`: 16 envs, n_steps 512, batch 4,096, 10 epochs) learns 4 rollouts on
the default configuration (the setpoint residual over DOBC-tuned on UAVPayloadRandomized-v0,
held for 5 control steps) and on `agents.bench_training._TrivialEnv` of the same shapes, in turns,
3 rounds; the time of every `step_wait` is summed inside the same runs. With T_trivial the
trivial run's time per agent step and E_trivial its env's share, a ratio of 0.8 allows our env
E = E_trivial + 0.25 T_trivial per agent step (all the rest of PPO being the same work). Beside
it: our env's measured time per agent step, its compiled call (`agents.held_step.held_step_batch`)
alone, and the plant alone (`kernels.dynamics.step_batch`: 16 envs x 25 RK5 steps, the
physics of one agent step without wind, observer, controller or Python) on one and on two
numba threads, each with the ratio it would give on its own: ratio = T_trivial /
(T_trivial - E_trivial + E).
"""

import argparse
import time

import numba
import numpy as np
import torch
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

import agents.held_step as held_step
from agents.bench_training import _TrivialEnv
from agents.ppo import PPOConfig, make_ppo
from agents.train import build_parser, check_args
from agents.training import residual_kwargs_of
from agents.vec_env import SB3VectorEnv, make_sb3_vec_env
from uav_payload_env.kernels.dynamics import step_batch


class _Clock:
    """Summed seconds and calls of a wrapped function."""

    def __init__(self) -> None:
        self.seconds, self.calls = 0.0, 0

    def wrap(self, function):
        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - start
                self.calls += 1

        return timed


def _plant_ms(n_envs: int, substeps: int, threads: int, calls: int = 2000) -> float:
    """ms per `step_batch` call of n_envs environments over `substeps` RK5 steps (hover, no wind)."""
    from uav_payload_env.params import UAVParams

    params = UAVParams()
    X = np.zeros((n_envs, 16))
    U = np.tile([params.hover_thrust, 0.0, 0.0, 0.0], (n_envs, 1))
    W = np.zeros((n_envs, substeps, 2, 3))
    P = np.tile(params.as_array(), (n_envs, 1))
    out, status = np.empty_like(X), np.empty(n_envs, dtype=np.int8)
    caller = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        step_batch(X, U, W, P, 0.002, substeps, out, status)
        times = []
        for _ in range(5):
            start = time.perf_counter()
            for _ in range(calls):
                step_batch(X, U, W, P, 0.002, substeps, out, status)
            times.append((time.perf_counter() - start) / calls)
    finally:
        numba.set_num_threads(caller)
    return 1e3 * float(np.median(times))


def main() -> None:
    cli = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    cli.add_argument("--threads", type=int, default=None, help="the env's numba threads (default: adaptive)")
    threads = cli.parse_args().threads
    torch.set_num_threads(1)
    args = build_parser().parse_args(["--out", "unused"])
    check_args(argparse.ArgumentParser(), args)
    kwargs = residual_kwargs_of(args)
    config = PPOConfig()
    rollout = config.n_envs * config.n_steps
    agent_steps = 4 * config.n_steps  # per env: 4 rollouts

    env_kwargs = {} if threads is None else {"env_kwargs": {"num_threads": threads}}
    chosen = []

    def ours():
        venv = make_sb3_vec_env(args.env, config.n_envs, base=args.base, seed=0, **env_kwargs, **kwargs)
        chosen.append(venv)
        return venv

    probe = ours()
    shapes = {"obs_dim": probe.observation_space.shape[0], "act_dim": probe.action_space.shape[0]}
    probe.close()

    def trivial():
        return make_vec_env(_TrivialEnv, n_envs=config.n_envs,
                            env_kwargs={**shapes, "episode_steps": 2048 // kwargs["action_repeat"]})  # fmt: skip

    clocks = {"ours": _Clock(), "trivial": _Clock(), "compiled": _Clock()}
    originals = (SB3VectorEnv.step_wait, DummyVecEnv.step_wait, held_step.held_step_batch)
    SB3VectorEnv.step_wait = clocks["ours"].wrap(originals[0])
    DummyVecEnv.step_wait = clocks["trivial"].wrap(originals[1])
    held_step.held_step_batch = clocks["compiled"].wrap(originals[2])
    total = {"ours": [], "trivial": []}
    try:
        for _ in range(3):
            for name, make in (("ours", ours), ("trivial", trivial)):
                venv = make()
                model = make_ppo(venv, config, seed=0)
                start = time.perf_counter()
                model.learn(4 * rollout)
                total[name].append(time.perf_counter() - start)
                venv.close()
    finally:
        SB3VectorEnv.step_wait, DummyVecEnv.step_wait, held_step.held_step_batch = originals
    calls = 3 * agent_steps
    t_trivial = 1e3 * float(np.median(total["trivial"])) / agent_steps  # ms per agent step
    t_ours = 1e3 * float(np.median(total["ours"])) / agent_steps
    e_trivial = 1e3 * clocks["trivial"].seconds / clocks["trivial"].calls
    allowed = e_trivial + 0.25 * t_trivial

    def ratio(env_ms: float) -> float:
        return t_trivial / (t_trivial - e_trivial + env_ms)

    substeps = kwargs["action_repeat"] * 5  # control steps per agent step x RK5 steps per control step
    rows = [
        ("PPO on the trivial env, per agent step", t_trivial, None),
        ("  of it the trivial env's step_wait", e_trivial, None),
        ("PPO on our env, per agent step", t_ours, t_trivial / t_ours),
        ("our env's step_wait (the adapter, Python and compiled)", 1e3 * clocks["ours"].seconds / calls, None),
        ("  of it the compiled held step", 1e3 * clocks["compiled"].seconds / calls, None),
        (
            f"the plant alone, {config.n_envs} envs x {substeps} RK5 steps, 1 thread",
            _plant_ms(config.n_envs, substeps, 1),
            None,
        ),  # fmt: skip
        (
            f"the plant alone, {config.n_envs} envs x {substeps} RK5 steps, 2 threads",
            _plant_ms(config.n_envs, substeps, 2),
            None,
        ),  # fmt: skip
        ("allowed for our env's step_wait at a ratio of 0.8", allowed, 0.8),
    ]
    rows[3] = (rows[3][0], rows[3][1], ratio(rows[3][1]))
    rows[4] = (rows[4][0], rows[4][1], ratio(rows[4][1]))
    rows[5] = (rows[5][0], rows[5][1], ratio(rows[5][1]))
    rows[6] = (rows[6][0], rows[6][1], ratio(rows[6][1]))
    held = [venv._held_threads for venv in chosen[1:]]  # chosen[0]: the probe for the shapes
    counts = sorted({chooser.current for chooser in held if chooser is not None})
    print(f"numba threads of the held step at the end of each run: {counts} (--threads {threads})")
    print(f"ms per agent step ({config.n_envs} envs; the ratio to the trivial env it gives alone):")
    for label, ms, r in rows:
        print(f"  {label:64s} {ms:7.3f} ms" + ("" if r is None else f"   ratio {r:.2f}"))


if __name__ == "__main__":
    main()
