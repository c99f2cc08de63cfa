"""Policies the benchmark scores: the baselines alone, and trained PPO policies read from a run dir.

A trained policy is a directory holding `model.zip` (or `best_model.zip`), its normalization
statistics (`vecnormalize.npz` / `best_vecnormalize.npz`) and `config.json` (written by train.py:
which baseline it sits on and its residual settings). Loading goes through `agents.model_io` and
`agents.normalization`: nothing is unpickled.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .model_io import ModelLoadError, load_model
from .normalization import load_stats

__all__ = ["PolicySpec", "TrainedPolicy", "baseline_policy", "load_trained_policy"]


@dataclass
class PolicySpec:
    """What the benchmark needs to run a policy on an `SB3VectorEnv`.

    Attributes:
        name: label in the tables.
        base: "dobc", "reference" or None (the agent commands the UAV directly).
        residual: keyword arguments of the residual (`residual_scale`, `include_d_hat`, ...).
        act: obs (n, d) -> actions (n, 4); None means zero residual (the baseline alone).
        source: where the policy comes from (for the run record).
    """

    name: str
    base: str | None
    residual: dict = field(default_factory=dict)
    act: object = None
    source: str = "baseline"


def baseline_policy(name: str, kind: str) -> PolicySpec:
    """The Reference or DOBC controller alone: a zero residual on top of it."""
    return PolicySpec(name=name, base=kind, residual={}, act=None, source=f"baselines ({kind})")


class TrainedPolicy:
    """A PPO or SAC model plus its observation normalization, as a deterministic act(obs) function."""

    def __init__(self, model, stats: dict) -> None:
        self.model = model
        self.mean = stats["obs_mean"]
        self.std = np.sqrt(stats["obs_var"] + stats["epsilon"])
        self.clip = stats["clip_obs"]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        normalized = np.clip((obs - self.mean) / self.std, -self.clip, self.clip).astype(np.float32)
        action, _ = self.model.predict(normalized, deterministic=True)
        return action


def load_trained_policy(run_dir: str | Path, name: str | None = None, best: bool = True) -> PolicySpec:
    """Read a run directory written by train.py (or a shipped policy under agents/pretrained)."""
    import gymnasium as gym

    run_dir = Path(run_dir)
    config_path = run_dir / "config.json"
    if not config_path.is_file():
        raise ModelLoadError(f"{run_dir} has no config.json (not a train.py run directory)")
    try:
        config = json.loads(config_path.read_text())
        args = config["args"]
        base = None if args["base"] == "none" else args["base"]
        algo = args.get("algo", "ppo")
        residual = config.get("residual", {})
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ModelLoadError(f"{config_path} is not a valid run record ({type(exc).__name__}: {exc})") from None
    prefix = "best_" if best and (run_dir / "best_model.zip").exists() else ""
    stats = load_stats(run_dir / f"{prefix}vecnormalize.npz")
    dim = stats["obs_mean"].shape[0]
    obs_space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)
    act_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    model = load_model(run_dir / f"{prefix}model.zip", algo, observation_space=obs_space, action_space=act_space)
    label = name or (f"residual-{args['base']}" if base else "ppo-scratch")
    return PolicySpec(
        name=label,
        base=base,
        residual=residual,
        act=TrainedPolicy(model, stats),
        source=str(run_dir / f"{prefix}model.zip"),
    )
