"""VecNormalize statistics saved as plain arrays (npz + JSON), never as a pickle.

stable-baselines3's `VecNormalize.save` pickles the whole wrapper; loading a pickle runs whatever
code the file names. These functions keep only the running mean, variance and count of the
observations and returns and the clipping settings, and load them with `allow_pickle=False`.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from pathlib import Path

import numpy as np

from uav_payload_env.io import atomic_write_bytes

__all__ = ["NormalizationError", "apply_stats", "load_stats", "save_stats", "stats_of"]

FORMAT = "uav-payload-env/vecnormalize-stats/1"


class NormalizationError(ValueError):
    """A normalization file is missing, corrupt, truncated or of another format."""


def stats_of(vec_normalize) -> dict:
    """The statistics of a VecNormalize as arrays and scalars."""
    return {
        "obs_mean": np.asarray(vec_normalize.obs_rms.mean, dtype=np.float64),
        "obs_var": np.asarray(vec_normalize.obs_rms.var, dtype=np.float64),
        "obs_count": float(vec_normalize.obs_rms.count),
        "ret_mean": np.asarray(vec_normalize.ret_rms.mean, dtype=np.float64).reshape(()),
        "ret_var": np.asarray(vec_normalize.ret_rms.var, dtype=np.float64).reshape(()),
        "ret_count": float(vec_normalize.ret_rms.count),
        "clip_obs": float(vec_normalize.clip_obs),
        "clip_reward": float(vec_normalize.clip_reward),
        "epsilon": float(vec_normalize.epsilon),
        "gamma": float(vec_normalize.gamma),
        "norm_obs": bool(vec_normalize.norm_obs),
        "norm_reward": bool(vec_normalize.norm_reward),
    }


def save_stats(path: str | os.PathLike, vec_normalize) -> None:
    """Write the statistics atomically to `path` (.npz)."""
    stats = stats_of(vec_normalize)
    arrays = {k: v for k, v in stats.items() if isinstance(v, np.ndarray)}
    meta = {k: v for k, v in stats.items() if not isinstance(v, np.ndarray)}
    meta["format"] = FORMAT
    buffer = io.BytesIO()
    np.savez(buffer, meta=np.array(json.dumps(meta)), **arrays)
    atomic_write_bytes(path, buffer.getvalue())


def load_stats(path: str | os.PathLike, obs_dim: int | None = None) -> dict:
    """Read statistics written by `save_stats`, with checks; raises NormalizationError."""
    path = Path(path)
    if not path.is_file():
        raise NormalizationError(f"normalization file {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            stats = {k: np.array(data[k]) for k in ("obs_mean", "obs_var", "ret_mean", "ret_var")}
    except (
        OSError,
        ValueError,
        KeyError,
        zipfile.BadZipFile,
        EOFError,
        json.JSONDecodeError,
    ) as exc:
        raise NormalizationError(f"{path} is not a readable normalization file ({type(exc).__name__}: {exc})") from None
    if meta.get("format") != FORMAT:
        raise NormalizationError(f"{path} has format {meta.get('format')!r}, expected {FORMAT!r}")
    stats.update(meta)
    mean, var = stats["obs_mean"], stats["obs_var"]
    if mean.ndim != 1 or mean.shape != var.shape or not (np.all(np.isfinite(mean)) and np.all(var >= 0)):
        raise NormalizationError(f"{path} holds invalid observation statistics (shape {mean.shape}, {var.shape})")
    if obs_dim is not None and mean.shape != (obs_dim,):
        raise NormalizationError(f"{path} is for observations of size {mean.shape[0]}, the environment has {obs_dim}")
    return stats


def apply_stats(vec_normalize, stats: dict) -> None:
    """Load statistics into a VecNormalize (shapes must match)."""
    if vec_normalize.obs_rms.mean.shape != stats["obs_mean"].shape:
        raise NormalizationError(
            f"statistics for observations of shape {stats['obs_mean'].shape}, environment has {vec_normalize.obs_rms.mean.shape}"
        )
    vec_normalize.obs_rms.mean = stats["obs_mean"].copy()
    vec_normalize.obs_rms.var = stats["obs_var"].copy()
    vec_normalize.obs_rms.count = stats["obs_count"]
    vec_normalize.ret_rms.mean = stats["ret_mean"].copy()
    vec_normalize.ret_rms.var = stats["ret_var"].copy()
    vec_normalize.ret_rms.count = stats["ret_count"]
    vec_normalize.clip_obs = stats["clip_obs"]
    vec_normalize.clip_reward = stats["clip_reward"]
    vec_normalize.epsilon = stats["epsilon"]
    vec_normalize.gamma = stats["gamma"]
