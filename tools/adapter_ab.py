"""The adapter's agent step in train.py's default configuration, in two checkouts timed in turns:
ms per agent step of its compiled call and of the Python around it, on one and on two threads.

    git worktree add /tmp/before HEAD~3
    python tools/adapter_ab.py /tmp/before . [--rounds 4]

Each round runs one process per checkout (PYTHONPATH set to it, so it imports its own packages
and uses its own numba cache; the first round of a fresh worktree compiles), one after the
other, so that a host whose speed drifts (2x within minutes on the 2-core VM) moves both alike.
In each process: 16 environments of `UAVPayloadRandomized-v0` under the setpoint residual over
DOBC-tuned, held 5 control steps, actions U(-0.3, 0.3) from a fixed seed, 200 agent steps of
warm-up on each thread count, then 12 blocks of 200 agent steps alternating the two counts; per
block the time inside `held_step_batch` and the rest of `step_wait`. Printed per round and
checkout: the minimum and the median of the blocks (the minimum is the least disturbed by the
host). The same figures as `tools/ppo_budget.py` gives inside PPO, without PPO's own work between
the steps (which leaves the step's code and data out of the caches: there it takes longer).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

_CHILD = r"""
import json, sys, time
import numpy as np
import agents.held_step, agents.vec_env
from agents.vec_env import make_sb3_vec_env

clock = [0.0]
kernel = agents.held_step.held_step_batch

def timed(*args):
    start = time.perf_counter()
    try:
        return kernel(*args)
    finally:
        clock[0] += time.perf_counter() - start

agents.held_step.held_step_batch = timed  # the adapter imports it at its call or at module level
if hasattr(agents.vec_env, "held_step_batch"):
    agents.vec_env.held_step_batch = timed
kwargs = {"residual": "setpoint", "action_repeat": 5, "include_d_hat": True, "include_d_hat_rate": True}
actions = np.random.default_rng(0).uniform(-0.3, 0.3, (200, 16, 6)).astype(np.float32)
envs = {t: make_sb3_vec_env("UAVPayloadRandomized-v0", 16, base="dobc-tuned", seed=0,
                            env_kwargs={"num_threads": t}, **kwargs) for t in (1, 2)}
out = {t: {"compiled": [], "python": []} for t in envs}
for t, venv in envs.items():
    venv.reset()
    for a in actions:
        venv.step(a)
for _ in range(12):
    for t, venv in envs.items():
        clock[0] = 0.0
        start = time.perf_counter()
        for a in actions:
            venv.step(a)
        total = time.perf_counter() - start
        out[t]["compiled"].append(1e3 * clock[0] / len(actions))
        out[t]["python"].append(1e3 * (total - clock[0]) / len(actions))
print(json.dumps({"file": agents.__file__, "figures": out}))
"""


def _run(tree: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    done = subprocess.run([sys.executable, "-c", _CHILD], cwd=tree, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{tree}: {done.stderr[-2000:]}")
    result = json.loads(done.stdout.strip().splitlines()[-1])
    if not Path(result["file"]).resolve().is_relative_to(tree.resolve()):
        raise RuntimeError(f"{tree}: imported {result['file']}, not the checkout's own packages")
    return result["figures"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("trees", nargs=2, type=Path, help="two checkouts (e.g. a git worktree and .)")
    parser.add_argument("--rounds", type=int, default=4)
    args = parser.parse_args(argv)
    print("ms per agent step (16 envs x 5 control steps): min / median of 12 blocks of 200")
    for r in range(args.rounds):
        for tree in args.trees:
            figures = _run(tree)
            cells = []
            for t, parts in figures.items():
                c, p = np.array(parts["compiled"]), np.array(parts["python"])
                cells.append(
                    f"{t} thread(s): compiled {c.min():.3f} / {np.median(c):.3f}, Python {p.min():.3f} / {np.median(p):.3f}"
                )
            print(f"round {r + 1} {str(tree):24s} " + "; ".join(cells), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
