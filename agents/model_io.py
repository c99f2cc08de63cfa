"""Loading stable-baselines3 PPO and SAC models from an allow-list, without unpickling anything.

A model file written by `PPO.save` / `SAC.save` is a zip: a JSON `data` entry, in which every item
that is not plain JSON is a cloudpickle blob (marked ":serialized:"), and torch files holding the
weights and optimizer states. `PPO.load` unpickles every blob it is not handed a replacement for,
so a file can run arbitrary code when it is loaded. `load_model` never calls it. It reads the zip
with a size bound per entry, takes only the plain values of `data` that it knows, builds a fresh
model with this project's constructors (`agents.ppo.make_ppo`, `agents.sac.make_sac`) from a
config (the run record's, or one read from those plain values), and loads the tensors into it with
`torch.load(weights_only=True)`, strictly: every key, every shape, finite values. A serialized
item is never decoded, whatever its key, so items stable-baselines3 adds later are safe too.

What a loaded model does not have: the episode statistics (`ep_info_buffer`, restarted empty),
the last observation (the environment is reset when training resumes, as `PPO.load` does with an
environment) and anything kept only as a pickle (the schedules: `clip_range` and SAC's
`train_freq` come from the config).

Trust model (docs/robustness.md): shipped models and user-supplied files are loaded the same way.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import operator
import zipfile
import zlib
from pathlib import Path

__all__ = ["MAX_DATA_BYTES", "MAX_TENSOR_BYTES", "ModelLoadError", "config_from_values", "load_model"]

MAX_FILE_BYTES = 2**30
# Hidden layers of a policy (the shipped ones: 2). A long list is refused before a network is built:
# building 50,000 small layers took 24 s and 1 GB for a 185 kB file.
MAX_LAYERS = 64
MAX_DATA_BYTES = 8 * 2**20  # the `data` entry, inflated (the shipped ones: 22 kB)
MAX_TENSOR_BYTES = 256 * 2**20  # each torch file, inflated (the shipped policies: 59 kB)
MAX_ENTRIES = 64  # SB3 writes 6 (PPO) or 8 (SAC)


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_real(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


# Rules for the plain values a config is read from: a description and a test.
_RULES = {
    "a positive integer": lambda v: _is_int(v) and v >= 1,
    "a non-negative integer": lambda v: _is_int(v) and v >= 0,
    "a positive integer or -1": lambda v: _is_int(v) and (v >= 1 or v == -1),
    "a positive finite number": lambda v: _is_real(v) and v > 0,
    "a non-negative finite number": lambda v: _is_real(v) and v >= 0,
    "a number in [0, 1]": lambda v: _is_real(v) and 0 <= v <= 1,
    "a finite number": _is_real,
    "a positive finite number or null": lambda v: v is None or (_is_real(v) and v > 0),
    "a boolean": lambda v: isinstance(v, bool),
    "a list of positive integers": lambda v: (
        isinstance(v, list) and len(v) <= MAX_LAYERS and all(_is_int(n) and n >= 1 for n in v)
    ),
}
_FIELD_RULES = {
    "n_envs": "a positive integer",
    "n_steps": "a positive integer",
    "batch_size": "a positive integer",
    "n_epochs": "a positive integer",
    "buffer_size": "a positive integer",
    "learning_starts": "a non-negative integer",
    "train_freq": "a positive integer",
    "gradient_steps": "a positive integer or -1",
    "learning_rate": "a positive finite number",
    "clip_range": "a positive finite number",
    "max_grad_norm": "a positive finite number",
    "ent_coef": "a non-negative finite number",
    "vf_coef": "a non-negative finite number",
    "gamma": "a number in [0, 1]",
    "gae_lambda": "a number in [0, 1]",
    "tau": "a number in [0, 1]",
    "target_kl": "a positive finite number or null",
    "log_std_init": "a finite number",
    "net_arch": "a list of positive integers",  # at most MAX_LAYERS of them
    "norm_reward": "a boolean",
}
# policy_kwargs keys whose effect the rebuilt policy reproduces: shapes (checked against the
# weights) or initial values (overwritten by them). Anything else, such as an activation function,
# would change what the network computes, so a file with it is refused.
_POLICY_KWARGS = {"net_arch", "log_std_init", "ortho_init", "use_sde"}
_COUNTERS = ("num_timesteps", "_n_updates", "_episode_num")
_ADAM_STATE = {"step", "exp_avg", "exp_avg_sq", "max_exp_avg_sq"}


class ModelLoadError(ValueError):
    """A model file is missing, corrupt, truncated, foreign, oversized or unsafe to load."""


def _is_serialized(value) -> bool:
    return isinstance(value, dict) and ":serialized:" in value


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0][:200] if text else ''}"


def config_from_values(algo: str, values: dict, source: str, strict: bool = True):
    """A `PPOConfig` / `SACConfig` from plain values, each checked; raises ModelLoadError.

    Args:
        algo: "ppo" or "sac".
        values: field name -> value (a run record's `hyperparameters`, or plain items of `data`).
        source: what `values` is, for the error messages.
        strict: refuse names that are not fields of the config (a run record); otherwise ignore them.
    """
    from .ppo import PPOConfig
    from .sac import SACConfig

    cls = PPOConfig if algo == "ppo" else SACConfig
    fields = {f.name: f for f in dataclasses.fields(cls)}
    if not isinstance(values, dict):
        raise ModelLoadError(f"{source} must be a JSON object, got {type(values).__name__}")
    unknown = sorted(set(values) - set(fields))
    if strict and unknown:
        raise ModelLoadError(f"{source} has unknown {algo.upper()} hyperparameter {unknown[0]!r}")
    chosen = {}
    for name, value in values.items():
        if name not in fields:
            continue
        rule = _FIELD_RULES.get(name)
        if rule is None:  # a field added to the config without a rule here: its default's type
            default = getattr(cls(), name)
            rule = f"a {type(default).__name__}"
            valid = type(value) is type(default) and (not isinstance(value, float) or math.isfinite(value))
        else:
            valid = _RULES[rule](value)
        if not valid:
            shown = repr(value) if len(repr(value)) <= 200 else repr(value)[:200] + " ..."
            limit = f" (at most {MAX_LAYERS})" if name == "net_arch" else ""
            raise ModelLoadError(f"{source}: {name} must be {rule}{limit}, got {shown}")
        chosen[name] = float(value) if "float" in str(fields[name].type) and value is not None else value
    return cls(**chosen)


class _Archive:
    """A model zip opened for bounded reads; every failure is a one-line ModelLoadError."""

    def __init__(self, path: Path) -> None:
        self.path = path
        if not path.is_file():
            raise ModelLoadError(f"model file {path} does not exist")
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ModelLoadError(f"{path} is larger than the {MAX_FILE_BYTES} byte limit for a model file")
        with open(path, "rb") as f:
            looks_like_zip = f.read(4) == b"PK\x03\x04"
        try:
            self.zip = zipfile.ZipFile(path)
        except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
            what = "is truncated or corrupt" if looks_like_zip else "is not a zip archive"
            raise ModelLoadError(f"{path} {what} ({_first_line(exc)})") from None
        infos = self.zip.infolist()
        if len(infos) > MAX_ENTRIES:
            self.close()
            raise ModelLoadError(f"{path} has {len(infos)} entries, more than a model's {MAX_ENTRIES}")
        start = min((info.header_offset for info in infos), default=0)
        if start > 0:
            # zipfile found the directory of an archive stored inside this one (a torch file):
            # the outer directory, at the very end of the file, was cut off.
            self.close()
            raise ModelLoadError(
                f"{path} is truncated or corrupt: its zip directory is missing "
                f"(the only one found belongs to an archive embedded at byte {start})"
            )
        self.infos = {info.filename: info for info in infos}
        if "data" not in self.infos or "policy.pth" not in self.infos:
            self.close()
            raise ModelLoadError(f"{path} is not a stable-baselines3 model (entries: {sorted(self.infos)[:6]})")

    def has(self, name: str) -> bool:
        return name in self.infos

    def read(self, name: str, limit: int) -> bytes:
        """The inflated entry, read with a bound: the size in the zip header is not trusted."""
        info = self.infos.get(name)
        if info is None:
            raise ModelLoadError(f"{self.path} has no entry {name!r}")
        if info.file_size > limit:
            raise ModelLoadError(f"{self.path}: entry {name!r} inflates beyond the {limit} byte limit")
        try:
            with self.zip.open(info) as f:
                content = f.read(limit + 1)
        except (
            zipfile.BadZipFile,
            OSError,
            EOFError,
            zlib.error,
            ValueError,
            NotImplementedError,
            RuntimeError,
        ) as exc:
            # RuntimeError: an entry flagged as encrypted ("password required")
            raise ModelLoadError(f"{self.path} is truncated or corrupt: entry {name!r} ({_first_line(exc)})") from None
        if len(content) > limit:
            raise ModelLoadError(f"{self.path}: entry {name!r} inflates beyond the {limit} byte limit")
        return content

    def close(self) -> None:
        self.zip.close()

    def __enter__(self) -> _Archive:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _read_data(archive: _Archive) -> dict:
    raw = archive.read("data", MAX_DATA_BYTES)
    try:
        data = json.loads(raw.decode("utf-8"))
    except RecursionError:
        raise ModelLoadError(f"{archive.path}: entry 'data' is nested too deeply to be a model's data") from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise ModelLoadError(f"{archive.path}: entry 'data' is not valid JSON ({_first_line(exc)})") from None
    if not isinstance(data, dict):
        raise ModelLoadError(f"{archive.path}: entry 'data' must be a JSON object, got {type(data).__name__}")
    return data


def _policy_net_arch(data: dict, path: Path) -> list[int] | None:
    """The hidden layer sizes from the plain `policy_kwargs` (None if absent); refuses the rest."""
    kwargs = data.get("policy_kwargs", {})
    if _is_serialized(kwargs):
        raise ModelLoadError(
            f"{path}: policy_kwargs is a pickled object (custom classes or functions), which this loader "
            "will not unpickle; load it with stable-baselines3 directly only if you trust it"
        )
    if not isinstance(kwargs, dict):
        raise ModelLoadError(f"{path}: policy_kwargs must be a JSON object, got {kwargs!r}")
    unknown = sorted(set(kwargs) - _POLICY_KWARGS)
    if unknown:
        raise ModelLoadError(f"{path}: policy_kwargs has {unknown[0]!r}, which the rebuilt policy cannot reproduce")
    if kwargs.get("use_sde", False) is not False or data.get("use_sde", False) is not False:
        raise ModelLoadError(f"{path}: use_sde must be false (gSDE policies are not supported)")
    net_arch = kwargs.get("net_arch")
    if isinstance(net_arch, dict):  # {"pi": [...], "vf" or "qf": [...]}: this project builds one list
        layers = list(net_arch.values())
        if not layers or any(layer != layers[0] for layer in layers):
            raise ModelLoadError(f"{path}: net_arch {net_arch!r} has different actor and critic layers")
        net_arch = layers[0]
    if net_arch is not None and not _RULES["a list of positive integers"](net_arch):
        shown = repr(net_arch) if len(repr(net_arch)) <= 200 else repr(net_arch)[:200] + " ..."
        raise ModelLoadError(f"{path}: net_arch must be a list of at most {MAX_LAYERS} positive integers, got {shown}")
    return net_arch


def _config_from_data(algo: str, data: dict, net_arch: list[int] | None, path: Path):
    """The config the file's plain values describe; the rest keeps the config's defaults."""
    values = {k: v for k, v in data.items() if not _is_serialized(v)}
    kwargs = data.get("policy_kwargs", {})
    if "log_std_init" in kwargs and algo == "ppo":
        values["log_std_init"] = kwargs["log_std_init"]
    if net_arch is not None:
        values["net_arch"] = net_arch
    return config_from_values(algo, values, f"{path}: data", strict=False)


def _check_network_size(algo: str, net_arch: list[int], observation_size: int, action_size: int) -> None:
    """Refuse an architecture whose weights could not fit in a policy file of the size limit.

    Building the network allocates and initializes it (orthogonal init factorizes each matrix), so
    a huge `net_arch` in a record or file would cost memory and time before any weight is read.
    """
    sizes = [observation_size + action_size, *net_arch, max(action_size, 1)]
    one_network = sum(a * b + b for a, b in zip(sizes[:-1], sizes[1:], strict=True))
    networks = 2 if algo == "ppo" else 5  # PPO: actor, critic; SAC: actor, 2 critics, 2 targets
    needed = 4 * networks * one_network  # float32
    if needed > MAX_TENSOR_BYTES:
        raise ModelLoadError(
            f"net_arch {net_arch} with {observation_size} observations needs about {needed} bytes of weights, "
            f"more than the {MAX_TENSOR_BYTES} byte limit of a policy file"
        )


def _spaces_only(observation_space, action_space):
    """The environment of a model built for prediction only: its spaces, and no dynamics."""
    import gymnasium as gym

    class SpacesOnly(gym.Env):
        def __init__(self) -> None:
            self.observation_space, self.action_space = observation_space, action_space

        def reset(self, *, seed=None, options=None):
            raise RuntimeError("a model loaded without an environment can only predict")

        def step(self, action):
            raise RuntimeError("a model loaded without an environment can only predict")

    return SpacesOnly()


def _build(algo: str, config, env, observation_space, action_space, seed):
    import warnings

    from stable_baselines3.common.vec_env import DummyVecEnv

    from .ppo import make_ppo
    from .sac import make_sac

    venv = env if env is not None else DummyVecEnv([lambda: _spaces_only(observation_space, action_space)])
    make = make_ppo if algo == "ppo" else make_sac
    with warnings.catch_warnings():
        if env is None:  # PPO warns that one stand-in environment does not fill its batch
            warnings.simplefilter("ignore", UserWarning)
        try:
            model = make(venv, config, seed=seed)
        except (AssertionError, ValueError, TypeError, MemoryError) as exc:  # MemoryError: buffer sizes
            raise ModelLoadError(
                f"the hyperparameters do not make a {algo.upper()} model ({_first_line(exc)})"
            ) from None
    if env is None:
        model.env = None  # prediction only: `learn` needs an environment
    return model


def _load_tensors(archive: _Archive, name: str, device):
    import torch

    raw = archive.read(name, MAX_TENSOR_BYTES)
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as inner:
            # torch stores its records uncompressed; a compressed one could inflate without bound
            packed = [i.filename for i in inner.infolist() if i.compress_type != zipfile.ZIP_STORED]
    except (zipfile.BadZipFile, EOFError, ValueError):
        raise ModelLoadError(f"{archive.path}: {name} is not a torch zip file") from None
    if packed:
        raise ModelLoadError(f"{archive.path}: {name} has compressed records ({packed[0]}), which torch never writes")
    try:
        return torch.load(io.BytesIO(raw), weights_only=True, map_location=device)
    except Exception as exc:  # noqa: BLE001 - torch's loader raises many types; all mean "bad file"
        raise ModelLoadError(f"{archive.path}: {name} is not a weights-only torch file ({_first_line(exc)})") from None


def _check_tensor(value, like, label: str) -> None:
    import torch

    if not isinstance(value, torch.Tensor):
        raise ModelLoadError(f"{label} is a {type(value).__name__}, not a tensor")
    if value.shape != like.shape or value.dtype != like.dtype:
        raise ModelLoadError(
            f"{label} has shape {tuple(value.shape)} {value.dtype}, the policy needs {tuple(like.shape)} {like.dtype}"
        )
    if value.is_floating_point() and not bool(torch.isfinite(value).all()):
        raise ModelLoadError(f"{label} holds non-finite values")


def _load_module(module, state, label: str, observation_size: int) -> None:
    expected = module.state_dict()
    if not isinstance(state, dict) or not all(isinstance(k, str) for k in state):
        raise ModelLoadError(f"{label} is not a state dict")
    missing, unexpected = sorted(set(expected) - set(state)), sorted(set(state) - set(expected))
    if missing or unexpected:
        raise ModelLoadError(f"{label} does not fit the policy (missing {missing[:3]}, unexpected {unexpected[:3]})")
    matrices = [v for v in state.values() if getattr(v, "ndim", 0) == 2]
    if matrices and matrices[0].shape[1] != observation_size:  # the first layer's input size
        raise ModelLoadError(
            f"{label} expects observations of size {matrices[0].shape[1]}, the environment gives {observation_size}"
        )
    for key, value in state.items():
        _check_tensor(value, expected[key], f"{label}: {key}")
    module.load_state_dict(state, strict=True)


def _load_optimizer(optimizer, state, label: str) -> None:
    """The saved moments and step counts; the hyperparameters stay those the config built."""
    groups = optimizer.param_groups
    saved = state.get("param_groups") if isinstance(state, dict) else None
    if (
        not isinstance(saved, list)
        or len(saved) != len(groups)
        or not all(isinstance(s, dict) and isinstance(s.get("params"), list) for s in saved)
        or any(len(s["params"]) != len(g["params"]) for s, g in zip(saved, groups, strict=True))
    ):
        raise ModelLoadError(f"{label} does not fit the optimizer (parameter groups differ)")
    params = {
        pid: p for s, g in zip(saved, groups, strict=True) for pid, p in zip(s["params"], g["params"], strict=True)
    }
    per_param = state.get("state")
    if not isinstance(per_param, dict) or not set(per_param) <= set(params):
        raise ModelLoadError(f"{label} holds state for parameters the optimizer does not have")
    for pid, values in per_param.items():
        if not isinstance(values, dict) or not set(values) <= _ADAM_STATE:
            raise ModelLoadError(f"{label}: parameter {pid} has state other than Adam's ({sorted(values)[:4]})")
        for key, value in values.items():
            like = value if key == "step" else params[pid].detach()
            _check_tensor(value, like, f"{label}: parameter {pid} {key}")
            if key == "step" and (value.numel() != 1 or float(value) < 0):
                raise ModelLoadError(f"{label}: parameter {pid} step must be one non-negative number")
    fresh = optimizer.state_dict()["param_groups"]
    optimizer.load_state_dict(
        {"state": per_param, "param_groups": [dict(f, params=s["params"]) for f, s in zip(fresh, saved, strict=True)]}
    )


def _load_weights(model, archive: _Archive, device, observation_size: int) -> None:
    import torch

    modules, variables = model._get_torch_save_params()
    for name in modules:
        entry = f"{name}.pth"
        if not archive.has(entry):
            raise ModelLoadError(f"{archive.path} has no entry {entry!r}, which a {type(model).__name__} model needs")
        target = operator.attrgetter(name)(model)
        state = _load_tensors(archive, entry, device)
        label = f"{archive.path}: {entry}"
        if isinstance(target, torch.optim.Optimizer):
            _load_optimizer(target, state, label)
        else:
            _load_module(target, state, label, observation_size)
    saved = _load_tensors(archive, "pytorch_variables.pth", device) if archive.has("pytorch_variables.pth") else {}
    label = f"{archive.path}: pytorch_variables.pth"
    if not isinstance(saved, dict) or set(saved) != set(variables):
        names = sorted(saved) if isinstance(saved, dict) else type(saved).__name__
        raise ModelLoadError(f"{label} holds {names}, the model needs {sorted(variables)}")
    for name, value in saved.items():
        target = operator.attrgetter(name)(model)
        _check_tensor(value, target.detach(), f"{label}: {name}")
        with torch.no_grad():
            target.copy_(value)  # in place: the optimizer keeps the same tensor


def _restore_counters(model, data: dict, path: Path) -> None:
    for name in _COUNTERS:
        if name in data:
            if not _RULES["a non-negative integer"](data[name]):
                raise ModelLoadError(f"{path}: {name} must be a non-negative integer, got {data[name]!r}")
            setattr(model, name, data[name])


def _spaces(env, observation_space, action_space):
    import gymnasium as gym

    if env is not None:
        observation_space, action_space = env.observation_space, env.action_space
    if observation_space is None or action_space is None:
        raise ModelLoadError("load_model needs the environment or its observation and action spaces")
    for label, space in (("observation", observation_space), ("action", action_space)):
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            raise ModelLoadError(f"the {label} space must be a 1-D Box, got {space}")
    return observation_space, action_space


def load_model(
    path,
    algo: str = "ppo",
    env=None,
    observation_space=None,
    action_space=None,
    device: str = "cpu",
    config=None,
    seed: int | None = None,
    learning_rate: float | None = None,
    clip_range: float | None = None,
    train_freq: int | None = None,
):
    """Load a PPO or SAC model from `path` without unpickling; raises ModelLoadError.

    Args:
        path: the .zip written by `PPO.save` or `SAC.save`.
        algo: "ppo" or "sac".
        env: the environment to resume training on (a VecEnv, already wrapped in VecNormalize);
            without it the model can only `predict`.
        observation_space, action_space: 1-D Boxes, used when `env` is None.
        device: "cpu" (this project's constructors build on the CPU).
        config: the `PPOConfig` / `SACConfig` of the run record, to rebuild the model with exactly
            those hyperparameters; default: the file's plain values, the config's defaults for the rest.
        seed: passed to the constructor (seeds the global RNGs); default: none.
        learning_rate, clip_range, train_freq: override the config's value; `clip_range` applies
            to PPO only, `train_freq` to SAC only, and each is ignored by the other algorithm.

    Returns:
        The model with the saved weights, optimizer states and step counters.
    """
    from .ppo import PPOConfig
    from .sac import SACConfig

    if algo not in ("ppo", "sac"):
        raise ModelLoadError(f"unknown algorithm {algo!r}; available: ppo, sac")
    if str(device) != "cpu":
        raise ModelLoadError(f"device must be 'cpu' (the model constructors build on the CPU), got {device!r}")
    wanted = PPOConfig if algo == "ppo" else SACConfig
    if config is not None and not isinstance(config, wanted):
        raise ModelLoadError(f"config for {algo} must be a {wanted.__name__}, got {type(config).__name__}")
    observation_space, action_space = _spaces(env, observation_space, action_space)
    path = Path(path)
    with _Archive(path) as archive:
        data = _read_data(archive)
        net_arch = _policy_net_arch(data, path)
        if config is None:
            config = _config_from_data(algo, data, net_arch, path)
        elif net_arch is not None and list(config.net_arch) != net_arch:
            raise ModelLoadError(f"{path} has net_arch {net_arch}, the config {list(config.net_arch)}")
        overrides = {"learning_rate": learning_rate, "clip_range": clip_range, "train_freq": train_freq}
        fields = {f.name for f in dataclasses.fields(config)}
        overrides = {k: v for k, v in overrides.items() if v is not None and k in fields}
        config = config_from_values(algo, {**config.to_dict(), **overrides}, "the config")
        _check_network_size(algo, list(config.net_arch), observation_space.shape[0], action_space.shape[0])
        model = _build(algo, config, env, observation_space, action_space, seed)
        _load_weights(model, archive, device, observation_space.shape[0])
    _restore_counters(model, data, path)
    return model
