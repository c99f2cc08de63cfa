"""VecNormalize statistics saved as plain arrays (npz + JSON), never as a pickle.

stable-baselines3's `VecNormalize.save` pickles the whole wrapper; loading a pickle runs whatever
code the file names. These functions keep only the running mean, variance and count of the
observations and returns and the clipping settings. `load_stats` reads each member with a size
bound, parses the .npy headers itself (no object arrays, no pickles, the header must describe
exactly the bytes that follow) and checks every field, so a bad file fails here, in one line that
names the field, and not later inside torch.
"""

from __future__ import annotations

import io
import json
import math
import os
import zipfile
import zlib
from pathlib import Path

import numpy as np

from uav_payload_env.io import atomic_write_bytes

__all__ = ["NormalizationError", "apply_stats", "load_stats", "save_stats", "stats_of"]

FORMAT = "uav-payload-env/vecnormalize-stats/1"


MAX_FILE_BYTES = 16 * 2**20
MAX_MEMBER_BYTES = 4 * 2**20  # each member, inflated (the shipped 36-entry mean: 416 bytes)
_ARRAYS = {"obs_mean": 1, "obs_var": 1, "ret_mean": 0, "ret_var": 0}  # name -> number of dimensions


def _is_real(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


# The scalars of `stats_of`: a description and a test.
_META = {
    "obs_count": ("a non-negative finite number", lambda v: _is_real(v) and v >= 0),
    "ret_count": ("a non-negative finite number", lambda v: _is_real(v) and v >= 0),
    # At most 1e6 (SB3's default: 10): the clipped observations must fit the policy's float32.
    "clip_obs": ("a number in (0, 1e6]", lambda v: _is_real(v) and 0 < v <= 1e6),
    "clip_reward": ("a positive finite number", lambda v: _is_real(v) and v > 0),
    "epsilon": ("a number in (0, 1]", lambda v: _is_real(v) and 0 < v <= 1),
    "gamma": ("a number in [0, 1]", lambda v: _is_real(v) and 0 <= v <= 1),
    "norm_obs": ("a boolean", lambda v: isinstance(v, bool)),
    "norm_reward": ("a boolean", lambda v: isinstance(v, bool)),
}


class NormalizationError(ValueError):
    """A normalization file is missing, corrupt, truncated, oversized, invalid or of another format."""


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


def _fail(path, message: str) -> NormalizationError:
    return NormalizationError(f"{path}: {message}")


def _read_members(path: Path) -> dict[str, bytes]:
    """The inflated .npy members, each read with a bound (the zip header's sizes are not trusted)."""
    if not path.is_file():
        raise NormalizationError(f"normalization file {path} does not exist")
    if path.stat().st_size > MAX_FILE_BYTES:
        raise _fail(path, f"larger than the {MAX_FILE_BYTES} byte limit for a normalization file")
    members = {}
    try:
        with zipfile.ZipFile(path) as archive:
            infos = archive.infolist()
            if len(infos) > len(_ARRAYS) + 1:
                raise _fail(path, f"has {len(infos)} members, expected {len(_ARRAYS) + 1}")
            for info in infos:
                with archive.open(info) as f:
                    members[info.filename] = f.read(MAX_MEMBER_BYTES + 1)
                if len(members[info.filename]) > MAX_MEMBER_BYTES:
                    raise _fail(path, f"member {info.filename} inflates beyond the {MAX_MEMBER_BYTES} byte limit")
    except NormalizationError:
        raise
    except (OSError, EOFError, ValueError, zipfile.BadZipFile, zlib.error, NotImplementedError, RuntimeError) as exc:
        reason = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
        raise NormalizationError(f"{path} is not a readable normalization file ({reason})") from None
    return members


def _parse_npy(path: Path, name: str, raw: bytes) -> np.ndarray:
    """A .npy array parsed by hand: the header must describe exactly the bytes that follow."""
    stream = io.BytesIO(raw)
    try:
        version = np.lib.format.read_magic(stream)
        if version == (1, 0):
            shape, fortran_order, dtype = np.lib.format.read_array_header_1_0(stream)
        elif version == (2, 0):
            shape, fortran_order, dtype = np.lib.format.read_array_header_2_0(stream)
        else:
            raise ValueError(f"unsupported .npy version {version}")
    except ValueError as exc:
        raise _fail(path, f"{name} is not a .npy array ({str(exc).splitlines()[0]})") from None
    if dtype.hasobject:
        raise _fail(path, f"{name} holds Python objects (dtype {dtype}), which are never unpickled")
    body = raw[stream.tell() :]
    expected = math.prod(shape) * dtype.itemsize
    if len(body) != expected:
        raise _fail(path, f"{name} declares shape {shape} {dtype} ({expected} bytes) but holds {len(body)} bytes")
    return np.frombuffer(body, dtype=dtype).reshape(shape, order="F" if fortran_order else "C")


def _parse_meta(path: Path, members: dict) -> dict:
    if "meta.npy" not in members:
        raise _fail(path, "has no meta member (not a normalization file)")
    meta = _parse_npy(path, "meta", members["meta.npy"])
    if meta.dtype.kind != "U" or meta.shape != ():
        raise _fail(path, f"meta must be one string, got shape {meta.shape} {meta.dtype}")
    try:
        meta = json.loads(str(meta[()]))
    except RecursionError:
        raise _fail(path, "meta is nested too deeply") from None
    except ValueError as exc:
        raise _fail(path, f"meta is not valid JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise _fail(path, f"meta must be a JSON object, got {type(meta).__name__}")
    if meta.get("format") != FORMAT:
        raise _fail(path, f"has format {meta.get('format')!r}, expected {FORMAT!r}")
    for key, value in meta.items():
        if key == "format":
            continue
        if key not in _META:
            raise _fail(path, f"meta has unknown field {key!r}")
        description, valid = _META[key]
        if not valid(value):
            raise _fail(path, f"{key} must be {description}, got {value!r}")
    missing = sorted(set(_META) - set(meta))
    if missing:
        raise _fail(path, f"meta lacks {missing[0]}")
    return meta


def _parse_array(path: Path, name: str, members: dict) -> np.ndarray:
    if f"{name}.npy" not in members:
        raise _fail(path, f"has no {name} member")
    array = _parse_npy(path, name, members[f"{name}.npy"])
    if array.dtype.kind != "f" or array.dtype.itemsize not in (4, 8):
        raise _fail(path, f"{name} must be float32 or float64, got {array.dtype}")
    if array.ndim != _ARRAYS[name]:
        raise _fail(path, f"{name} must have {_ARRAYS[name]} dimension(s), got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise _fail(path, f"{name} holds non-finite values")
    if name.endswith("_var") and np.any(array < 0):
        raise _fail(path, f"{name} holds negative variances")
    return array.astype(np.float64)


def load_stats(path: str | os.PathLike, obs_dim: int | None = None) -> dict:
    """Read statistics written by `save_stats`, checking every field; raises NormalizationError.

    Args:
        path: the .npz file.
        obs_dim: the observation size the statistics must have (None: any).

    Returns:
        The arrays `obs_mean`, `obs_var` (shape (d,)), `ret_mean`, `ret_var` (shape ()), float64,
        and the scalars of `stats_of` (plus `format`).
    """
    path = Path(path)
    members = _read_members(path)
    stats = _parse_meta(path, members)
    unknown = sorted(set(members) - {"meta.npy"} - {f"{name}.npy" for name in _ARRAYS})
    if unknown:
        raise _fail(path, f"has unknown member {unknown[0]!r}")
    stats.update({name: _parse_array(path, name, members) for name in _ARRAYS})
    if stats["obs_mean"].shape[0] == 0:
        raise _fail(path, "obs_mean is empty")
    if stats["obs_var"].shape != stats["obs_mean"].shape:
        raise _fail(path, f"obs_var has shape {stats['obs_var'].shape}, obs_mean {stats['obs_mean'].shape}")
    if obs_dim is not None and stats["obs_mean"].shape != (obs_dim,):
        raise NormalizationError(
            f"{path} is for observations of size {stats['obs_mean'].shape[0]}, the environment has {obs_dim}"
        )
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
