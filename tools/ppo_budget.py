"""The time budget of the PPO target of issue 15, measured: what the environment may cost per agent
step for PPO in train.py's default configuration to run at 0.8 of its speed on a trivial env.

    python tools/ppo_budget.py [--threads 1|2]   # about 30 s; numba threads of the env, default
                                                 # its own (num_threads="adaptive")

PPO (train.py's `PPOConfig`: 16 envs, n_steps 512, batch 4,096, 10 epochs) learns 4 rollouts on
the default configuration (the setpoint residual over DOBC-tuned on UAVPayloadRandomized-v0,
held for 5 control steps) and on `agents.bench_training._TrivialEnv` of the same shapes, in turns,
3 rounds; the time of every `step_wait` is summed inside the same runs (figures: medians of the
runs). With T_trivial the trivial run's time per agent step and E_trivial its env's share, a
ratio of 0.8 allows our env E = E_trivial + 0.25 T_trivial per agent step, if the rest of PPO
(T - E, printed for both: `target_kl` may stop an update's epochs early on one and not on the
other) is the same work. Beside it: our env's measured time per agent step, its compiled call
(`agents.held_step.held_step_batch`, averaged over all agent steps) alone, and the plant alone
(`kernels.dynamics.step_batch`: 16 envs x 25 RK5 steps, the physics of one agent step without
wind, observer, controller or Python) on one and on two numba threads, each with the ratio it
would give: ratio = T_trivial / (T_trivial - E_trivial + E). The PPO runs use no VecNormalize
(train.py wraps one), as `python -m uav_payload_env.bench` times them.
"""

import argparse
import time

import numba
import numpy as np
import torch
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

import agents.vec_env as held_step  # the adapter's own binding of held_step_batch, the one it calls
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


def _plant_ms(venv, n_envs: int, substeps: int, threads: int, calls: int = 2000) -> float:
    """ms per `step_batch` call of n_envs environments over `substeps` RK5 steps of the env's
    sim_dt and with its tilt and swing bounds (hover, no wind, nominal parameters)."""
    from uav_payload_env.params import UAVParams

    params = UAVParams()
    X = np.zeros((n_envs, 16))
    U = np.tile([params.hover_thrust, 0.0, 0.0, 0.0], (n_envs, 1))
    W = np.zeros((n_envs, substeps, 2, 3))
    P = np.tile(params.as_array(), (n_envs, 1))
    out, status = np.empty_like(X), np.empty(n_envs, dtype=np.int8)
    step = (venv.sim_dt, substeps, out, status, venv.max_tilt, venv.max_swing)
    caller = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        step_batch(X, U, W, P, *step)
        times = []
        for _ in range(5):
            start = time.perf_counter()
            for _ in range(calls):
                step_batch(X, U, W, P, *step)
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
    env_kwargs = {} if threads is None else {"env_kwargs": {"num_threads": threads}}
    made = []

    def ours():
        venv = make_sb3_vec_env(args.env, config.n_envs, base=args.base, seed=0, **env_kwargs, **kwargs)
        made.append(venv)
        return venv

    probe = ours()
    shapes = {"obs_dim": probe.observation_space.shape[0], "act_dim": probe.action_space.shape[0]}
    plant = probe.venv  # the native vector env under the adapter: its sim_dt, substeps and bounds
    probe.close()

    def trivial():
        return make_vec_env(_TrivialEnv, n_envs=config.n_envs,
                            env_kwargs={**shapes, "episode_steps": 2048 // kwargs["action_repeat"]})  # fmt: skip

    originals = (SB3VectorEnv.step_wait, DummyVecEnv.step_wait, held_step.held_step_batch)
    runs = {"ours": [], "trivial": []}  # per run: ms per agent step of PPO, its step_wait, the compiled call
    try:
        for _ in range(3):
            for name, make in (("ours", ours), ("trivial", trivial)):
                clocks = {"env": _Clock(), "compiled": _Clock()}
                SB3VectorEnv.step_wait = clocks["env"].wrap(originals[0])
                DummyVecEnv.step_wait = clocks["env"].wrap(originals[1])
                held_step.held_step_batch = clocks["compiled"].wrap(originals[2])
                venv = make()
                model = make_ppo(venv, config, seed=0)
                start = time.perf_counter()
                model.learn(4 * rollout)
                seconds = time.perf_counter() - start
                venv.close()
                agent_steps = clocks["env"].calls  # step_wait calls: one per agent step
                runs[name].append(
                    [
                        1e3 * seconds / agent_steps,
                        1e3 * clocks["env"].seconds / agent_steps,
                        1e3 * clocks["compiled"].seconds / agent_steps,
                    ]  # fmt: skip
                )
    finally:
        SB3VectorEnv.step_wait, DummyVecEnv.step_wait, held_step.held_step_batch = originals
    ours_ms, trivial_ms = np.array(runs["ours"]), np.array(runs["trivial"])
    t_trivial, e_trivial = np.median(trivial_ms[:, 0]), np.median(trivial_ms[:, 1])
    t_ours, e_ours, compiled = np.median(ours_ms[:, 0]), np.median(ours_ms[:, 1]), np.median(ours_ms[:, 2])

    def ratio(env_ms: float) -> float:
        """The ratio PPO would reach with env_ms for our env's step_wait, the rest of PPO as on the trivial env."""
        return t_trivial / (t_trivial - e_trivial + env_ms)

    substeps = kwargs["action_repeat"] * plant.n_substeps  # RK5 steps per agent step
    one, two = (_plant_ms(plant, config.n_envs, substeps, count) for count in (1, 2))
    rows = [
        ("PPO on the trivial env, per agent step", t_trivial, None),
        ("  of it the trivial env's step_wait", e_trivial, None),
        ("  the rest of PPO", t_trivial - e_trivial, None),
        ("PPO on our env, per agent step", t_ours, float(np.median(trivial_ms[:, 0] / ours_ms[:, 0]))),
        ("  of it our env's step_wait (the adapter's Python and compiled call)", e_ours, ratio(e_ours)),
        ("    of that the compiled call (held_step_batch)", compiled, ratio(compiled)),
        ("  the rest of PPO", t_ours - e_ours, None),
        (f"the plant alone, {config.n_envs} envs x {substeps} RK5 steps, 1 thread", one, ratio(one)),
        (f"the plant alone, {config.n_envs} envs x {substeps} RK5 steps, 2 threads", two, ratio(two)),
        ("allowed for our env's step_wait at a ratio of 0.8", e_trivial + 0.25 * t_trivial, 0.8),
    ]
    held = [venv._held_threads for venv in made[1:]]  # made[0]: the probe for the shapes
    counts = sorted({chooser.current for chooser in held if chooser is not None})
    print(f"numba threads of the held step at the end of each run: {counts} (--threads {threads})")
    print(f"ms per agent step ({config.n_envs} envs; medians of 3 runs; the ratio to the trivial env it gives):")
    for label, ms, r in rows:
        print(f"  {label:72s} {ms:7.3f} ms" + ("" if r is None else f"   ratio {r:.2f}"))


if __name__ == "__main__":
    main()
