"""Scoring policies on fixed episodes: the evaluation loop, benchmark blocks, summary statistics.

    from agents.evaluation import run_block
    from agents.policies import PolicySpec
    from uav_payload_env.scenarios import BENCH_SEED_BASE

    spec = PolicySpec(name="mine", base=None, act=my_controller)
    episodes, _ = run_block("paper", spec, seeds=[BENCH_SEED_BASE + i for i in range(20)])

`evaluate_episodes` runs one episode per seed on an `agents.vec_env.SB3VectorEnv` (all episodes in
one batch) with any policy: a function obs -> actions, or an object with stable-baselines3's
`predict(obs, deterministic=True)` (an SB3 model, `baselines.BaselinePolicy`), as
`stable_baselines3.common.evaluation.evaluate_policy` accepts. Train.py's model selection and the
benchmark both use it, so a hand-written controller and a learned policy are scored by the same code.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np

__all__ = [
    "as_action_function",
    "ci95",
    "evaluate_episodes",
    "failure_interval",
    "file_digest",
    "run_block",
    "summarize",
]


def as_action_function(policy, action_dim: int = 4):
    """A function obs (n, d) -> actions (n, action_dim) from a callable, an SB3-style `predict`
    (`agents.policies.batch_invariant`), or None (zeros)."""
    if policy is None:
        return lambda obs: np.zeros((obs.shape[0], action_dim), dtype=np.float32)
    if hasattr(policy, "predict"):  # a network: its forward pass made independent of the batch size
        from agents.policies import batch_invariant

        def act(obs):
            return batch_invariant(lambda batch: policy.predict(batch, deterministic=True)[0], obs)

        return act
    if callable(policy):
        return policy
    raise TypeError(f"a policy must be callable or have a predict method, got {type(policy).__name__}")


def evaluate_episodes(venv, policy, seeds, max_steps: int | None = None, on_step=None) -> list[dict]:
    """Run one episode per seed on an `agents.vec_env.SB3VectorEnv` with len(seeds) environments.

    Args:
        venv: SB3VectorEnv (its residual base, if any, is part of what is evaluated).
        policy: obs (n, d) -> actions (n, 4), an object with `predict(obs, deterministic=True)`, or
            None for a zero action (the base alone).
        seeds: one seed per environment (episode i runs with seeds[i]); the same seeds give the same
            episodes (winds, payloads, initial states) at every evaluation.
        max_steps: safety bound on the number of steps (default: 10x the time limit).
        on_step: optional function (venv, dones) called after the reset (dones None) and after
            every step, for example to record a trajectory.

    Returns:
        For each seed, the episode's metrics (the keys of `TrackingMetrics`), with `seed`,
        `termination_code`, `return` and `length`.
    """
    n = venv.num_envs
    seeds = [int(s) for s in seeds]
    if len(seeds) != n:
        raise ValueError(f"need {n} seeds, got {len(seeds)}")
    act = as_action_function(policy, venv.action_space.shape[0])
    _assign_seeds(venv, seeds)
    obs = venv.reset()
    if on_step is not None:
        on_step(venv, None)
    finished = np.zeros(n, dtype=bool)
    results: list[dict | None] = [None] * n
    limit = max_steps or 10 * _episode_steps(venv)
    for _ in range(limit):
        obs, _, dones, infos = venv.step(act(obs))
        if on_step is not None:
            on_step(venv, dones)
        for i in np.flatnonzero(dones & ~finished):
            info = infos[i]
            record = {k: v for k, v in info.items() if isinstance(v, float)}
            record.update(seed=seeds[i], termination_code=info["termination_code"])
            record["return"] = info["episode"]["r"]
            record["length"] = info["episode"]["l"]
            results[i] = record
            finished[i] = True
        if finished.all():
            return results
    raise RuntimeError(f"evaluation did not finish within {limit} steps")


def _adapters(venv) -> list:
    """The SB3 adapters (`agents.vec_env.SB3VectorEnv`) under `venv`, in row order: through
    VecEnvWrappers (VecNormalize, the agent's view) and the parts of a mixture."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    while isinstance(venv, VecEnvWrapper):
        venv = venv.venv
    parts = getattr(venv, "parts", None)
    return [a for part in parts for a in _adapters(part)] if parts is not None else [venv]


def _assign_seeds(venv, seeds: list[int]) -> None:
    """Environment i of `venv` resets with seeds[i] at its next reset (SB3's VecEnv seeds)."""
    start = 0
    for adapter in _adapters(venv):
        own = seeds[start : start + adapter.num_envs]
        start += adapter.num_envs
        if own == list(range(own[0], own[0] + len(own))):
            adapter.seed(own[0])  # SB3's VecEnv.seed: environment i resets with seed + i
        else:
            adapter._seeds = own  # SB3's VecEnv attribute: the per-environment seeds of the next reset


def _episode_steps(venv) -> int:
    """The longest time limit of the vector envs under `venv` [control steps]."""
    return max(adapter.venv.max_episode_steps or 10_000 for adapter in _adapters(venv))


def run_block(
    scenario: str, spec, seeds: list[int], max_steps: int | None = None, trace: bool = False, num_threads="adaptive"
):
    """Episodes of one policy on one benchmark scenario (`uav_payload_env.scenarios.SCENARIOS`).

    Args:
        scenario: a key of SCENARIOS.
        spec: `agents.policies.PolicySpec` (base controller, residual settings and the policy).
        seeds: one seed per episode.
        max_steps: shorten the episodes (tests); default: the registered time limit.
        trace: also record the first episode's states and reference.
        num_threads: numba threads of the vector env ("adaptive", "auto" or a count; results do not
            depend on it).

    Returns:
        (episode records, trace dict {"t", "x", "ref"} or None).
    """
    from uav_payload_env.scenarios import SCENARIOS

    from .model_io import ModelLoadError
    from .vec_env import make_sb3_vec_env

    scene = SCENARIOS[scenario]
    env_kwargs = {**scene.kwargs, **spec.env_kwargs, "num_threads": num_threads}
    if max_steps is not None:
        env_kwargs["max_episode_steps"] = max_steps
    venv = make_sb3_vec_env(scene.env_id, len(seeds), base=spec.base, env_kwargs=env_kwargs, **spec.residual)
    if spec.view is not None:  # a policy without a base: the view of the observation it learnt from
        from .mixture import AgentViewVecEnv

        venv = AgentViewVecEnv(venv, spec.view["extras"], spec.view["history"])
    expected = getattr(spec.act, "mean", None)
    if expected is not None and expected.shape != venv.observation_space.shape:
        raise ModelLoadError(
            f"{spec.source} was trained on observations of size {expected.shape[0]}, "
            f"the environment gives {venv.observation_space.shape[0]}: retrain it with this version"
        )
    samples: list[tuple] = []
    open_episode = [bool(trace)]

    def record_first(env, dones) -> None:  # the first episode (env 0), while it runs
        if not open_episode[0]:
            return
        if dones is not None and dones[0]:
            open_episode[0] = False
            return
        inner = _adapters(env)[0].venv
        t = 0.0 if dones is None else float(inner.kernel_arrays().ctrl_step[0] * inner.ctrl_dt)
        samples.append((t, inner.states[0].copy(), inner.references[0, 0].copy()))

    records = evaluate_episodes(venv, spec.act, seeds, on_step=record_first if trace else None)
    venv.close()
    trajectory = None
    if trace:
        trajectory = {
            "t": np.array([s[0] for s in samples]),
            "x": np.array([s[1] for s in samples]),
            "ref": np.array([s[2] for s in samples]),
        }
    return records, trajectory


def ci95(values) -> float:
    """Half-width of the 95% confidence interval of the mean (Student t); NaN for fewer than 2 values."""
    from scipy import stats

    values = np.asarray(values, dtype=float)
    n = len(values)
    if n < 2:
        return float("nan")
    return float(stats.t.ppf(0.975, n - 1) * np.std(values, ddof=1) / math.sqrt(n))


def failure_interval(failures: int, n: int) -> tuple[float, float]:
    """Wilson 95% interval of a failure rate (stays inside [0, 1], unlike mean +- t s / sqrt(n))."""
    if n == 0:
        return float("nan"), float("nan")
    z = 1.959963984540054
    p = failures / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


METRICS = ("iae", "iae_mission", "ise", "itae", "rmse", "max_swing_deg", "control_effort", "failed", "return")


def summarize(rows: list[dict], baselines: tuple[str, ...] = ("Reference", "DOBC", "DOBC-tuned")) -> list[dict]:
    """One entry per (scenario, policy) of `rows`, in the order they first appear.

    Each entry has `episodes`, `<metric>_mean` and `<metric>_ci95` for METRICS (where present),
    the Wilson interval of the failure rate (`failed_low`, `failed_high`), the change in % of IAE,
    ISE and ITAE against each policy of `baselines` on the same scenario (`iae_vs_dobc_pct`, ...),
    and `rank`: the order of the policies on the scenario by failure rate first, then mission IAE
    (IAE with a crashed episode's remaining mission time charged at the error bound), so that a
    policy that crashes never ranks above one that flies the mission.
    """
    table: list[dict] = []
    blocks: dict[tuple[str, str], list[dict]] = {}
    for row in rows:
        blocks.setdefault((row["scenario"], row["policy"]), []).append(row)
    for (scenario, policy), block in blocks.items():
        entry = {"scenario": scenario, "policy": policy, "episodes": len(block)}
        for key in METRICS:
            if key not in block[0] or block[0][key] in ("", None):
                continue
            values = np.array([float(r[key]) for r in block])
            entry[f"{key}_mean"] = float(values.mean())
            entry[f"{key}_ci95"] = ci95(values)
        failures = int(round(sum(float(r["failed"]) for r in block)))
        entry["failed_low"], entry["failed_high"] = failure_interval(failures, len(block))
        table.append(entry)
    for scenario in dict.fromkeys(e["scenario"] for e in table):
        entries = [e for e in table if e["scenario"] == scenario]
        means = {e["policy"]: e for e in entries}
        for entry in entries:
            for ref_name in baselines:
                tag = "vs_" + ref_name.lower().replace("-", "_")
                for key in ("iae", "ise", "itae"):
                    base = means.get(ref_name, {}).get(f"{key}_mean")
                    value = entry.get(f"{key}_mean")
                    entry[f"{key}_{tag}_pct"] = (
                        100.0 * (value - base) / base if base and value is not None else float("nan")
                    )
        order = sorted(entries, key=_rank_key)
        for rank, entry in enumerate(order, start=1):
            entry["rank"] = rank
    return table


def _rank_key(entry: dict) -> tuple[float, float]:
    """Failure rate, then mission IAE; a NaN (unknown) ranks last."""

    def finite_or_inf(value) -> float:
        return value if value is not None and math.isfinite(value) else math.inf

    iae = entry.get("iae_mission_mean", entry.get("iae_mean"))
    return finite_or_inf(entry.get("failed_mean")), finite_or_inf(iae)


def file_digest(paths) -> str:
    """SHA-256 over the bytes of `paths` (in the given order), for result fingerprints."""
    h = hashlib.sha256()
    for path in paths:
        path = Path(path)
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def stable_hash(value) -> str:
    """SHA-256 of a JSON-serializable value (keys sorted)."""
    return hashlib.sha256(json.dumps(value, sort_keys=True, default=str).encode()).hexdigest()
