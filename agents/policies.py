"""Policies the benchmark scores: the baselines alone, and trained PPO policies read from a run dir.

A trained policy is a directory holding `config.json` (written by train.py: which baseline it sits
on, its residual settings and hyperparameters), the final `model.zip` with its normalization
statistics `vecnormalize.npz`, and the best evaluated pair in `best/` (`best/model.zip`,
`best/vecnormalize.npz`). Loading goes through `agents.model_io` and `agents.normalization`: every
field is checked and nothing is unpickled.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from baselines.rundir import MAX_RECORD_BYTES, read_json_file

from .limits import MAX_ACCEL_SCALE, MAX_ACTION_REPEAT, MAX_SETPOINT_SCALE
from .model_io import MAX_FILE_BYTES as MODEL_FILE_BYTES
from .model_io import ModelLoadError, config_from_values, load_model
from .normalization import MAX_FILE_BYTES as STATS_FILE_BYTES
from .normalization import NormalizationError, load_stats
from .residual import RESIDUALS

__all__ = ["PolicySpec", "TrainedPolicy", "baseline_policy", "load_trained_policy"]


@dataclass
class PolicySpec:
    """What the benchmark needs to run a policy on an `SB3VectorEnv`.

    Attributes:
        name: label in the tables.
        base: "dobc", "reference" or None (the agent commands the UAV directly).
        residual: keyword arguments of the residual (`residual_scale`, `include_d_hat`, ...).
        act: obs (n, d) -> actions (n, 4); None means zero residual (the baseline alone). An
            object with `predict` and `observation_space` (a stable-baselines3 model) must take the
            observations and give the actions of `base` with `residual`, or it is refused at once: a
            train.py run directory is loaded with `load_trained_policy(run_dir)`, which reads its
            residual settings and normalization statistics, none of which a bare model holds.
        env_kwargs: environment options the policy needs to act (its `action_mode`), applied on top of
            every scenario's.
        view: for a policy without a base, the agent's view of the observation it learnt from
            ({"extras": [...], "history": k}, `uav_payload_env.wrappers.AgentView`), or None.
        source: where the policy comes from (for the run record).
        digest: SHA-256 of the exact bytes the policy was loaded from (record, model, statistics),
            for result fingerprints; None for a baseline.

    Raises:
        ValueError: `act` is a model whose spaces are not those of `base` with `residual`.
    """

    name: str
    base: str | None
    residual: dict = field(default_factory=dict)
    act: object = None
    source: str = "baseline"
    digest: str | None = None
    env_kwargs: dict = field(default_factory=dict)
    view: dict | None = None

    def __post_init__(self) -> None:
        model_obs = getattr(getattr(self.act, "observation_space", None), "shape", None)
        if model_obs is None or not hasattr(self.act, "predict"):
            return
        from uav_payload_env.observation import OBS_DIM

        from .residual import extra_size

        flags = {k: bool(self.residual.get(k, False)) for k in _RESIDUAL_FLAGS}
        obs = (OBS_DIM + extra_size(**flags),) if self.base else (OBS_DIM,)
        if self.view is not None and not self.base:
            from uav_payload_env.observation import agent_view_dim

            obs = (agent_view_dim(self.view["extras"], self.view["history"]),)
        actions = (RESIDUALS.get(self.residual.get("residual", "torque"), 4),) if self.base else (4,)
        model_actions = getattr(getattr(self.act, "action_space", None), "shape", None)
        if tuple(model_obs) != obs or (model_actions is not None and tuple(model_actions) != actions):
            raise ValueError(
                f"PolicySpec {self.name!r}: act takes observations of shape {tuple(model_obs)} and gives actions of "
                f"shape {tuple(model_actions or ())}, but base={self.base!r} with residual={self.residual!r} gives "
                f"observations of shape {obs} and takes actions of shape {actions}. Load a train.py run directory "
                "with agents.policies.load_trained_policy(run_dir): it reads the run's residual settings and "
                "normalization statistics, which a bare model (PPO.load) does not hold"
            )


def baseline_policy(name: str, kind: str) -> PolicySpec:
    """The Reference or DOBC controller alone: a zero residual on top of it."""
    return PolicySpec(name=name, base=kind, residual={}, act=None, source=f"baselines ({kind})")


# A batch of observations is passed to a network's forward pass at least this many rows at a time
# (zero rows added, their actions dropped): torch's CPU matrix products take other code paths for a
# few rows, whose last bits differ (the shipped residual over DOBC-tuned: batches of 1-3, 5-7 and
# 9-11 rows gave other actions than 12 or more, by up to 4e-8), and the closed loop can amplify
# that (9 % of one episode's IAE). So an episode's result does not depend on how many run beside it.
MIN_FORWARD_BATCH = 64


def batch_invariant(forward, obs: np.ndarray) -> np.ndarray:
    """forward(obs) for an (n, d) batch, computed on at least MIN_FORWARD_BATCH rows."""
    obs = np.asarray(obs)
    if obs.ndim != 2 or obs.shape[0] >= MIN_FORWARD_BATCH:
        return forward(obs)
    padded = np.zeros((MIN_FORWARD_BATCH, obs.shape[1]), dtype=obs.dtype)
    padded[: obs.shape[0]] = obs
    return forward(padded)[: obs.shape[0]]


class TrainedPolicy:
    """A PPO or SAC model plus its observation normalization, as a deterministic act(obs) function
    (`batch_invariant`: a row's action does not depend on the batch it comes in)."""

    def __init__(self, model, stats: dict) -> None:
        self.model = model
        self.mean = stats["obs_mean"]
        self.std = np.sqrt(stats["obs_var"] + stats["epsilon"])
        self.clip = stats["clip_obs"]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        normalized = np.clip((obs - self.mean) / self.std, -self.clip, self.clip).astype(np.float32)
        return batch_invariant(lambda batch: self.model.predict(batch, deterministic=True)[0], normalized)


_BASES = {"dobc": "dobc", "reference": "reference", "dobc-tuned": "dobc-tuned", "reference-tuned": "reference-tuned",
          "none": None}  # fmt: skip
SNAPSHOT_ATTEMPTS = 20
_RESIDUAL_FLAGS = ("include_d_hat", "include_base_action", "include_d_hat_rate")


def _read_record(config_path: Path) -> dict:
    if not config_path.is_file():
        raise ModelLoadError(f"{config_path.parent} has no config.json (not a train.py run directory)")
    try:
        record = read_json_file(config_path, MAX_RECORD_BYTES, "run record")
    except ValueError as exc:
        raise ModelLoadError(str(exc)) from None
    if not isinstance(record, dict) or not isinstance(record.get("args"), dict):
        raise ModelLoadError(f"{config_path} is not a valid run record (no args object)")
    return record


def _check_residual(residual, base, config_path: Path) -> dict:
    """The residual keyword arguments of the record, each checked (`agents.residual.ResidualWrapper`)."""
    if not isinstance(residual, dict):
        raise ModelLoadError(f"{config_path}: residual must be a JSON object, got {residual!r}")
    if base is None and set(residual) - {"action_repeat"}:
        raise ModelLoadError(
            f"{config_path}: residual may only hold action_repeat for args.base 'none', got {residual!r}"
        )
    for key, value in residual.items():
        if key == "residual_scale":
            scales = value if isinstance(value, list) and len(value) == 4 else [value]
            if not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and 0 < v <= 1
                for v in scales
            ):
                raise ModelLoadError(f"{config_path}: residual.residual_scale must be in (0, 1], got {value!r}")
        elif key == "residual":
            if value not in RESIDUALS:
                raise ModelLoadError(
                    f"{config_path}: residual.residual must be one of {sorted(RESIDUALS)}, got {value!r}"
                )
        elif key in ("residual_penalty", "residual_rate_penalty"):
            if not (
                isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value >= 0
            ):
                raise ModelLoadError(f"{config_path}: residual.{key} must be a number >= 0, got {value!r}")
        elif key in ("setpoint_scale", "accel_scale"):
            upper = MAX_SETPOINT_SCALE if key == "setpoint_scale" else MAX_ACCEL_SCALE  # ResidualInterface's
            if not (
                isinstance(value, (int, float))
                and not isinstance(value, bool)
                and math.isfinite(value)
                and 0 < value <= upper
            ):
                raise ModelLoadError(f"{config_path}: residual.{key} must be a number in (0, {upper:g}], got {value!r}")
        elif key == "action_repeat":
            if not (isinstance(value, int) and not isinstance(value, bool) and 1 <= value <= MAX_ACTION_REPEAT):
                raise ModelLoadError(
                    f"{config_path}: residual.action_repeat must be an integer in [1, {MAX_ACTION_REPEAT}], got {value!r}"
                )
        elif key in _RESIDUAL_FLAGS:
            if not isinstance(value, bool):
                raise ModelLoadError(f"{config_path}: residual.{key} must be a boolean, got {value!r}")
        else:
            raise ModelLoadError(f"{config_path}: residual has unknown key {key!r}")
    return residual


def _model_files(run_dir: Path, best: bool) -> tuple[Path, Path]:
    """The model and its statistics: best/ (one directory) or the final pair."""
    # lexists, not is_file: a best model that is not a regular file is refused (`_read_regular`),
    # not silently passed over for the final one, which is another policy.
    if best and os.path.lexists(run_dir / "best" / "model.zip"):
        return run_dir / "best" / "model.zip", run_dir / "best" / "vecnormalize.npz"
    return run_dir / "model.zip", run_dir / "vecnormalize.npz"


def load_trained_policy(run_dir: str | Path, name: str | None = None, best: bool = True) -> PolicySpec:
    """Read a run directory written by train.py (or a shipped policy under agents/pretrained).

    Args:
        run_dir: holds config.json and the model with its statistics: `best/model.zip` and
            `best/vecnormalize.npz`, and the final `model.zip` and `vecnormalize.npz`.
        name: label in the tables (default: from the baseline).
        best: the best evaluated model if the run has one, else the final one.

    Raises:
        ModelLoadError: a missing or invalid record (naming the field) or model file.
        NormalizationError: a missing or invalid statistics file.
    """
    import gymnasium as gym

    run_dir = Path(run_dir)
    config_path = run_dir / "config.json"
    record = _read_record(config_path)
    args = record["args"]
    if args.get("base") not in _BASES:
        raise ModelLoadError(f"{config_path}: args.base must be one of {sorted(_BASES)}, got {args.get('base')!r}")
    base = _BASES[args["base"]]
    algo = args.get("algo", "ppo")
    if algo not in ("ppo", "sac"):
        raise ModelLoadError(f"{config_path}: args.algo must be 'ppo' or 'sac', got {algo!r}")
    residual = _check_residual(record.get("residual", {}), base, config_path)
    config = None
    if "hyperparameters" in record:
        config = config_from_values(algo, record["hyperparameters"], f"{config_path}: hyperparameters")
    with tempfile.TemporaryDirectory(prefix="uav-policy-") as tmp:
        model_path, stats_path, digest = _snapshot(run_dir, best, config_path, Path(tmp))
        copies = {str(Path(tmp) / p.name): str(p) for p in (model_path, stats_path)}
        try:
            stats = load_stats(Path(tmp) / stats_path.name)
            dim = stats["obs_mean"].shape[0]
            obs_space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)
            act_dim = RESIDUALS[residual.get("residual", "torque")] if base else 4
            act_space = gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32)
            model = load_model(Path(tmp) / model_path.name, algo, observation_space=obs_space,
                               action_space=act_space, config=config)  # fmt: skip
        except (ModelLoadError, NormalizationError) as exc:  # name the user's file, not the snapshot's copy
            message = str(exc)
            for copy, original in copies.items():
                message = message.replace(copy, original)
            raise type(exc)(message) from None
    label = name or (f"residual-{args['base']}" if base else f"{algo}-scratch")
    return PolicySpec(
        name=label,
        base=base,
        residual=residual,
        act=TrainedPolicy(model, stats),
        source=str(model_path),
        digest=digest,
        env_kwargs=_policy_env_kwargs(_check_env_options(record.get("env_options", {}), config_path)),
        view=_check_view(record.get("agent_view"), base, config_path),
    )


_ENV_OPTIONS = {"action_mode": ("inputs", "rates", "attitude"), "reward": ("tracking", "bounded")}


def _check_env_options(options, config_path: Path) -> dict:
    """A run record's `env_options` (the environment options it trained with), checked."""
    if not isinstance(options, dict):
        raise ModelLoadError(f"{config_path}: env_options must be a mapping, got {type(options).__name__}")
    for key, value in options.items():
        if key == "reward_weights":
            scale = (
                value.get("position_scale") if isinstance(value, dict) and set(value) == {"position_scale"} else None
            )
            if not (isinstance(scale, (int, float)) and not isinstance(scale, bool) and 0 < scale <= 10):
                raise ModelLoadError(f"{config_path}: env_options.reward_weights must be {{position_scale: (0, 10]}}, "
                                     f"got {value!r}")  # fmt: skip
        elif key not in _ENV_OPTIONS:
            raise ModelLoadError(f"{config_path}: env_options has unknown key {key!r}")
        elif value not in _ENV_OPTIONS[key]:
            raise ModelLoadError(f"{config_path}: env_options.{key} must be one of {_ENV_OPTIONS[key]}, got {value!r}")
    return dict(options)


def _policy_env_kwargs(options: dict) -> dict:
    """What a trained policy needs of the environment to act: its action mode. Its training reward
    is not applied, so that every policy of a benchmark is scored with the same reward."""
    return {"action_mode": options["action_mode"]} if "action_mode" in options else {}


def _check_view(view, base, config_path: Path) -> dict | None:
    """A run record's `agent_view` ({"extras": [...], "history": k}, only without a base), checked."""
    from uav_payload_env.observation import AGENT_VIEW_EXTRAS

    if view is None:
        return None
    if base is not None or not isinstance(view, dict) or set(view) != {"extras", "history"}:
        raise ModelLoadError(
            f"{config_path}: agent_view must be {{extras, history}} of a run without a base, got {view!r}"
        )
    extras, history = view["extras"], view["history"]
    if (
        not isinstance(extras, list)
        or any(e not in AGENT_VIEW_EXTRAS for e in extras)
        or len(set(extras)) != len(extras)
    ):
        raise ModelLoadError(
            f"{config_path}: agent_view.extras must be names of {list(AGENT_VIEW_EXTRAS)}, got {extras!r}"
        )
    if isinstance(history, bool) or not isinstance(history, int) or not 0 <= history <= 32:
        raise ModelLoadError(f"{config_path}: agent_view.history must be an integer in [0, 32], got {history!r}")
    return {"extras": list(extras), "history": history}


def _identity(path: Path):
    """What changes when a file or its directory is replaced: inode, size and mtime of both."""
    try:
        own, parent = path.stat(), path.parent.stat()
    except FileNotFoundError:
        return None
    return own.st_ino, own.st_size, own.st_mtime_ns, parent.st_ino


def _read_regular(path: Path, limit: int) -> bytes:
    """The bytes of a regular file of at most `limit` bytes (a FIFO or a device, which could block
    or never end, and a file over the limit are refused before they are read)."""
    import stat

    info = path.stat()
    if not stat.S_ISREG(info.st_mode):
        raise ModelLoadError(f"{path} is not a regular file")
    if info.st_size > limit:
        raise ModelLoadError(f"{path} is larger than the {limit} byte limit for its kind of file")
    with open(path, "rb") as f:
        data = f.read(limit + 1)
    if len(data) > limit:
        raise ModelLoadError(f"{path} is larger than the {limit} byte limit for its kind of file")
    return data


def _snapshot(run_dir: Path, best: bool, config_path: Path, folder: Path) -> tuple[Path, Path, str]:
    """Copy the record, the model and its statistics into `folder` as one consistent set.

    Returns (model path, statistics path, SHA-256 of the copied bytes). A run that is being
    trained replaces its best model and statistics (one directory, two renames) while we read:
    the files are chosen and copied again if any of them (or its directory) changed or vanished
    meanwhile, so the model and the statistics always come from the same step and the digest
    describes exactly the bytes that are loaded.
    """
    import hashlib
    import time

    missing = None
    for attempt in range(SNAPSHOT_ATTEMPTS):
        if attempt:
            time.sleep(0.01 * attempt)
        model_path, stats_path = _model_files(run_dir, best)
        paths = [config_path, model_path, stats_path]
        before = [_identity(p) for p in paths]
        missing = next((p for p, ident in zip(paths, before, strict=True) if ident is None), None)
        if missing is not None:
            continue
        h = hashlib.sha256()
        try:
            for path, limit in zip(paths, (MAX_RECORD_BYTES, MODEL_FILE_BYTES, STATS_FILE_BYTES), strict=True):
                data = _read_regular(path, limit)
                (folder / path.name).write_bytes(data)
                h.update(path.name.encode())
                h.update(data)
        except FileNotFoundError:
            continue
        if [_identity(p) for p in paths] == before:
            return model_path, stats_path, h.hexdigest()
    if missing is not None:
        raise ModelLoadError(f"{run_dir}: {missing.name} does not exist (looked for {missing})")
    raise ModelLoadError(f"{run_dir} changed while it was read {SNAPSHOT_ATTEMPTS} times; is it being written?")
