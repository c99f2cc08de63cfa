"""Corrupt, truncated, foreign and malicious model or normalization files give clear errors and
never run code from a pickle."""

import base64
import io
import json
import pickle
import zipfile

import gymnasium as gym
import numpy as np
import pytest

from agents.model_io import ModelLoadError, load_model
from agents.normalization import NormalizationError, load_stats, save_stats

OBS = gym.spaces.Box(-np.inf, np.inf, (36,), np.float32)
ACT = gym.spaces.Box(-1, 1, (4,), np.float32)


@pytest.fixture(scope="module")
def model_zip(tmp_path_factory):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    class Tiny(gym.Env):
        observation_space, action_space = OBS, ACT

        def reset(self, seed=None, options=None):
            return np.zeros(36, np.float32), {}

        def step(self, a):
            return np.zeros(36, np.float32), 0.0, False, True, {}

    venv = VecNormalize(DummyVecEnv([Tiny]))
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=16, policy_kwargs={"net_arch": [8]})
    folder = tmp_path_factory.mktemp("model")
    model.save(folder / "model.zip")
    save_stats(folder / "stats.npz", venv)
    return folder


def test_good_files_load(model_zip):
    model = load_model(model_zip / "model.zip", "ppo", observation_space=OBS, action_space=ACT)
    assert model.policy.observation_space.shape == (36,)
    assert load_stats(model_zip / "stats.npz", 36)["obs_mean"].shape == (36,)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda good: b"not a zip at all" * 100, "not a readable model file"),
        (lambda good: good[: len(good) // 2], "not a readable model file|corrupt"),
        (lambda good: _zip({"readme.txt": b"hello"}), "not a stable-baselines3 model"),
    ],
)
def test_bad_model_files(model_zip, tmp_path, make, match):
    path = tmp_path / "bad.zip"
    path.write_bytes(make((model_zip / "model.zip").read_bytes()))
    with pytest.raises(ModelLoadError, match=match):
        load_model(path, "ppo", observation_space=OBS, action_space=ACT)


def test_missing_file_and_wrong_spaces(model_zip, tmp_path):
    with pytest.raises(ModelLoadError, match="does not exist"):
        load_model(tmp_path / "nothing.zip", "ppo", observation_space=OBS, action_space=ACT)
    with pytest.raises(ModelLoadError):
        load_model(model_zip / "model.zip", "ppo", observation_space=gym.spaces.Box(-1, 1, (5,)), action_space=ACT)


def _zip(entries: dict) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as z:
        for name, data in entries.items():
            z.writestr(name, data)
    return buffer.getvalue()


class _Exploit:
    """Unpickling this object would create a file."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_pickled_payload_is_refused_and_never_run(model_zip, tmp_path):
    marker = tmp_path / "pwned"
    with zipfile.ZipFile(model_zip / "model.zip") as z:
        entries = {name: z.read(name) for name in z.namelist()}
    data = json.loads(entries["data"])
    data["policy_kwargs"] = {
        ":type:": "x",
        ":serialized:": base64.b64encode(pickle.dumps(_Exploit(str(marker)))).decode(),
    }
    entries["data"] = json.dumps(data).encode()
    path = tmp_path / "evil.zip"
    path.write_bytes(_zip(entries))
    with pytest.raises(ModelLoadError, match="will not unpickle"):
        load_model(path, "ppo", observation_space=OBS, action_space=ACT)
    assert not marker.exists()
    # The usual serialized entries (spaces, schedules) are replaced, not unpickled, even if tampered.
    data = json.loads((lambda z: z.read("data"))(zipfile.ZipFile(model_zip / "model.zip")))
    data["lr_schedule"] = {
        ":type:": "x",
        ":serialized:": base64.b64encode(pickle.dumps(_Exploit(str(marker)))).decode(),
    }
    entries["data"] = json.dumps(data).encode()
    path.write_bytes(_zip(entries))
    load_model(path, "ppo", observation_space=OBS, action_space=ACT)
    assert not marker.exists()


def test_bad_normalization_files(model_zip, tmp_path):
    good = (model_zip / "stats.npz").read_bytes()
    cases = {
        "garbage.npz": b"\x00" * 64,
        "truncated.npz": good[: len(good) // 3],
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(NormalizationError, match="not a readable normalization file"):
            load_stats(tmp_path / name)
    np.savez(tmp_path / "pickled.npz", meta=np.array([_Exploit(str(tmp_path / "pwned2"))], dtype=object))
    with pytest.raises(NormalizationError):
        load_stats(tmp_path / "pickled.npz")
    assert not (tmp_path / "pwned2").exists()
    np.savez(tmp_path / "foreign.npz", meta=np.array(json.dumps({"format": "other"})), obs_mean=np.zeros(3))
    with pytest.raises(NormalizationError):
        load_stats(tmp_path / "foreign.npz")
    with pytest.raises(NormalizationError, match="size 36"):
        load_stats(model_zip / "stats.npz", obs_dim=29)
    with pytest.raises(NormalizationError, match="does not exist"):
        load_stats(tmp_path / "none.npz")
