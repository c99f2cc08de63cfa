"""Loading PPO models without unpickling anything from the file.

stable-baselines3's `PPO.load` reads a zip: a JSON `data` entry (some of whose items are
cloudpickle blobs, marked ":serialized:") and the network weights (`torch.load(weights_only=True)`).
Unpickling a blob can run arbitrary code. `load_ppo` reads the JSON itself, and hands SB3 a safe
replacement for every serialized item through `custom_objects`, so SB3 never unpickles: the
policy class is `ActorCriticPolicy`, the spaces come from the environment, the schedules are
constants from the JSON's plain numbers. A file with a pickled item we do not know how to replace
(for example custom policy classes or activation functions) is refused with a clear error.

Trust model (docs/robustness.md): the shipped models under agents/pretrained are produced by
train.py in this repository; user-supplied files are treated as untrusted and loaded the same way.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

__all__ = ["ModelLoadError", "load_model", "load_ppo"]


class ModelLoadError(ValueError):
    """A model file is missing, corrupt, truncated, foreign or unsafe to load."""


_REPLACEABLE = {"policy_class", "observation_space", "action_space", "lr_schedule", "clip_range", "clip_range_vf",
                "rollout_buffer_class", "rollout_buffer_kwargs", "replay_buffer_class", "replay_buffer_kwargs",
                "action_noise", "train_freq", "_last_obs", "_last_episode_starts", "_last_original_obs", "ep_info_buffer",
                "ep_success_buffer"}  # fmt: skip


def _read_data(path: Path) -> dict:
    if not path.is_file():
        raise ModelLoadError(f"model file {path} does not exist")
    try:
        with zipfile.ZipFile(path) as archive:
            names = set(archive.namelist())
            if "data" not in names or "policy.pth" not in names:
                raise ModelLoadError(f"{path} is not a stable-baselines3 model (entries: {sorted(names)[:6]})")
            bad = archive.testzip()
            if bad is not None:
                raise ModelLoadError(f"{path} is corrupt: entry {bad} fails its CRC check")
            return json.loads(archive.read("data").decode("utf-8"))
    except ModelLoadError:
        raise
    except (
        zipfile.BadZipFile,
        OSError,
        EOFError,
        UnicodeDecodeError,
        json.JSONDecodeError,
        ValueError,
    ) as exc:
        raise ModelLoadError(f"{path} is not a readable model file ({type(exc).__name__}: {exc})") from None


def load_ppo(path, env=None, observation_space=None, action_space=None, **kwargs):
    """`load_model` for PPO."""
    return load_model(path, "ppo", env, observation_space, action_space, **kwargs)


def load_model(
    path,
    algo: str = "ppo",
    env=None,
    observation_space=None,
    action_space=None,
    device: str = "cpu",
    learning_rate=None,
    clip_range=None,
    train_freq: int = 1,
):
    """Load a PPO or SAC model from `path` without unpickling; raises ModelLoadError.

    Args:
        path: the .zip written by `PPO.save` or `SAC.save`.
        algo: "ppo" or "sac".
        env: optional environment (its spaces are used and checked).
        observation_space, action_space: the spaces to use when `env` is None.
        learning_rate, clip_range: constants for the schedules (to resume training); default: the
            plain values stored in the file, else SB3's defaults.
        train_freq: SAC's update period in steps (to resume training).
    """
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit
    from stable_baselines3.sac.policies import SACPolicy

    if algo not in ("ppo", "sac"):
        raise ModelLoadError(f"unknown algorithm {algo!r}; available: ppo, sac")

    path = Path(path)
    data = _read_data(path)
    if env is not None:
        observation_space, action_space = env.observation_space, env.action_space
    if observation_space is None or action_space is None:
        raise ModelLoadError("load_ppo needs the environment or its observation and action spaces")
    serialized = {k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v}
    unknown = serialized - _REPLACEABLE
    if "policy_kwargs" in data and isinstance(data["policy_kwargs"], dict) and ":serialized:" in data["policy_kwargs"]:
        unknown.add("policy_kwargs")
    if unknown:
        raise ModelLoadError(
            f"{path} contains pickled objects {sorted(unknown)} that this loader will not unpickle "
            "(custom classes or functions); load it with stable-baselines3 directly only if you trust it"
        )
    if learning_rate is None:
        learning_rate = data.get("learning_rate", 3e-4)
        if not isinstance(learning_rate, (int, float)):
            learning_rate = 3e-4
    if clip_range is None:
        clip_range = 0.2
    custom = {
        "policy_class": ActorCriticPolicy if algo == "ppo" else SACPolicy,
        "observation_space": observation_space,
        "action_space": action_space,
        "lr_schedule": lambda _: float(learning_rate),
        "clip_range": lambda _: float(clip_range),
        "clip_range_vf": None,
        "rollout_buffer_class": None,
        "rollout_buffer_kwargs": {},
        "replay_buffer_class": None,
        "replay_buffer_kwargs": {},
        "action_noise": None,
        "train_freq": TrainFreq(int(train_freq), TrainFrequencyUnit.STEP),
        "_last_obs": None,
        "_last_episode_starts": None,
        "_last_original_obs": None,
    }
    try:
        model = (PPO if algo == "ppo" else SAC).load(path, env=env, device=device, custom_objects=custom)
    except (
        ValueError,
        KeyError,
        RuntimeError,
        TypeError,
        AttributeError,
        zipfile.BadZipFile,
        OSError,
        EOFError,
    ) as exc:
        raise ModelLoadError(
            f"{path} could not be loaded as a {algo.upper()} model ({type(exc).__name__}: {exc})"
        ) from None
    obs_shape = model.policy.observation_space.shape
    if obs_shape != observation_space.shape:
        raise ModelLoadError(
            f"{path} expects observations of shape {obs_shape}, the environment gives {observation_space.shape}"
        )
    return model
