"""Corrupt, truncated, foreign, oversized and malicious model or normalization files give a one-line
`ModelLoadError` / `NormalizationError` and never run code from a pickle."""

import base64
import io
import json
import os
import pickle
import shlex
import struct
import tracemalloc
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from agents.model_io import ModelLoadError, load_model
from agents.normalization import NormalizationError, load_stats, save_stats

OBS = gym.spaces.Box(-np.inf, np.inf, (36,), np.float32)
ACT = gym.spaces.Box(-1, 1, (4,), np.float32)
PRETRAINED = Path(__file__).resolve().parents[1] / "agents" / "pretrained"
SHIPPED = [
    PRETRAINED / "residual_dobc_tuned" / "model.zip",
    PRETRAINED / "residual_dobc_tuned" / "best" / "model.zip",
    PRETRAINED / "residual_reference_tuned" / "model.zip",
    PRETRAINED / "residual_reference_tuned" / "best" / "model.zip",
]
# The shipped residuals' spaces: the 36 observations with the disturbance estimate and its rate
# (48), and the 6 entries of a setpoint residual.
SHIPPED_OBS = gym.spaces.Box(-np.inf, np.inf, (48,), np.float32)
SHIPPED_ACT = gym.spaces.Box(-1, 1, (6,), np.float32)


class Tiny(gym.Env):
    """An environment with the spaces of a torque residual (36 observations, 4 actions) and nothing else."""

    observation_space, action_space = OBS, ACT

    def reset(self, seed=None, options=None):
        return np.zeros(36, np.float32), {}

    def step(self, action):
        return np.zeros(36, np.float32), 0.0, False, True, {}


@pytest.fixture(scope="module")
def model_zip(tmp_path_factory):
    """A PPO model (saved after a little training, so every buffer is filled) and its statistics."""
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv = VecNormalize(DummyVecEnv([Tiny]))
    folder = tmp_path_factory.mktemp("model")
    ppo = PPO("MlpPolicy", venv, n_steps=16, batch_size=16, n_epochs=1, policy_kwargs={"net_arch": [8]})
    ppo.learn(16)
    ppo.save(folder / "model.zip")
    sac = SAC("MlpPolicy", DummyVecEnv([Tiny]), buffer_size=64, learning_starts=8, policy_kwargs={"net_arch": [8]})
    sac.learn(16)
    sac.save(folder / "sac.zip")
    save_stats(folder / "stats.npz", venv)
    return folder


def _zip(entries: dict, compression=zipfile.ZIP_STORED) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression) as z:
        for name, data in entries.items():
            z.writestr(name, data)
    return buffer.getvalue()


def _entries(path) -> dict:
    with zipfile.ZipFile(path) as z:
        return {name: z.read(name) for name in z.namelist()}


class _Exploit:
    """Unpickling this object runs a shell command that creates `path`."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (os.system, (f"touch {shlex.quote(self.path)}",))


def _serialized_payload(marker) -> dict:
    """The form stable-baselines3 gives a cloudpickled item of `data`, carrying `_Exploit`."""
    return {":type:": "<class 'x'>", ":serialized:": base64.b64encode(pickle.dumps(_Exploit(marker))).decode()}


def _serialized_keys(path) -> list[str]:
    data = json.loads(_entries(path)["data"])
    return sorted(k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v)


def test_good_files_load(model_zip):
    model = load_model(model_zip / "model.zip", "ppo", observation_space=OBS, action_space=ACT)
    assert model.policy.observation_space.shape == (36,)
    assert load_stats(model_zip / "stats.npz", 36)["obs_mean"].shape == (36,)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda good: b"not a zip at all" * 100, "not a zip archive"),
        (lambda good: good[: len(good) // 2], "truncated or corrupt"),
        (lambda good: _zip({"readme.txt": b"hello"}), "not a stable-baselines3 model"),
    ],
)
def test_bad_model_files(model_zip, tmp_path, make, match):
    path = tmp_path / "bad.zip"
    path.write_bytes(make((model_zip / "model.zip").read_bytes()))
    with pytest.raises(ModelLoadError, match=match):
        load_model(path, "ppo", observation_space=OBS, action_space=ACT)


def _shipped_name(path: Path) -> str:
    return str(path.relative_to(PRETRAINED))


@pytest.mark.parametrize("source", SHIPPED[:2], ids=_shipped_name)
def test_truncated_model_says_truncated_at_every_cut(source, tmp_path):
    """Most cuts leave the end of an embedded torch archive, which zipfile opens."""
    good = source.read_bytes()
    path = tmp_path / "cut.zip"
    for cut in range(0, len(good), 4099):
        path.write_bytes(good[:cut])
        with pytest.raises(ModelLoadError, match="truncated or corrupt|not a zip archive") as error:
            load_model(path, "ppo", observation_space=SHIPPED_OBS, action_space=SHIPPED_ACT)
        assert "\n" not in str(error.value)


def test_missing_file_and_wrong_spaces(model_zip, tmp_path):
    with pytest.raises(ModelLoadError, match="does not exist"):
        load_model(tmp_path / "nothing.zip", "ppo", observation_space=OBS, action_space=ACT)
    with pytest.raises(ModelLoadError, match="observations of size 36.*gives 5"):
        load_model(model_zip / "model.zip", "ppo", observation_space=gym.spaces.Box(-1, 1, (5,)), action_space=ACT)


def _poisoned_sources(model_zip):
    """name -> (model file, algorithm, observation space, action space)."""
    return {
        **{_shipped_name(p): (p, "ppo", SHIPPED_OBS, SHIPPED_ACT) for p in SHIPPED},
        "sb3-ppo": (model_zip / "model.zip", "ppo", OBS, ACT),
        "sb3-sac": (model_zip / "sac.zip", "sac", OBS, ACT),
    }


@pytest.mark.parametrize(
    "source", ["residual_dobc_tuned/model.zip", "residual_reference_tuned/best/model.zip", "sb3-ppo", "sb3-sac"]
)
def test_no_serialized_entry_is_ever_unpickled(model_zip, tmp_path, source):
    """Each serialized key of the file (plus policy_kwargs and a key SB3 might add later) replaced
    by a payload: the load either works or is refused, and no payload runs."""
    path, algo, observation_space, action_space = _poisoned_sources(model_zip)[source]
    keys = [*_serialized_keys(path), "policy_kwargs", "some_future_key"]
    assert "ep_info_buffer" in keys and "ep_success_buffer" in keys
    entries = _entries(path)
    fired, refused = [], {}
    for key in keys:
        marker = tmp_path / f"pwned-{key}"
        data = json.loads(entries["data"])
        data[key] = _serialized_payload(marker)
        poisoned = tmp_path / f"evil-{key}.zip"
        poisoned.write_bytes(_zip({**entries, "data": json.dumps(data).encode()}))
        try:
            load_model(poisoned, algo, observation_space=observation_space, action_space=action_space)
        except ModelLoadError as error:
            refused[key] = str(error)
        if marker.exists():
            fired.append(key)
    assert fired == []
    assert list(refused) == ["policy_kwargs"], refused  # its architecture is unknown without it
    assert "will not unpickle" in refused["policy_kwargs"]


def test_shipped_models_are_loaded_without_unpickling(monkeypatch):
    """Even untampered, no entry of a shipped model reaches a pickle loader."""
    import cloudpickle

    def refuse(*args, **kwargs):
        raise AssertionError("cloudpickle.loads was called")

    monkeypatch.setattr(cloudpickle, "loads", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    for path in SHIPPED:
        load_model(path, "ppo", observation_space=SHIPPED_OBS, action_space=SHIPPED_ACT)


def test_torch_pickle_in_weights_is_a_model_load_error(model_zip, tmp_path):
    import torch

    marker = tmp_path / "pwned"
    buffer = io.BytesIO()
    torch.save({"log_std": _Exploit(marker)}, buffer)
    entries = _entries(model_zip / "model.zip")
    path = tmp_path / "evil.zip"
    path.write_bytes(_zip({**entries, "policy.pth": buffer.getvalue()}))
    with pytest.raises(ModelLoadError, match="policy.pth") as error:
        load_model(path, "ppo", observation_space=OBS, action_space=ACT)
    assert "\n" not in str(error.value)
    assert not marker.exists()


@pytest.mark.parametrize(
    "entry, content, match",
    [
        ("policy.pth", b"garbage" * 10, "policy.pth"),
        ("policy.optimizer.pth", b"garbage" * 10, "policy.optimizer.pth"),
        ("data", b"[1, 2]", "data.*JSON object"),
        ("data", b"\xff\xfe not utf-8", "data"),
        ("data", json.dumps({"n_steps": "many"}).encode(), "n_steps"),
        ("data", json.dumps({"policy_kwargs": {"net_arch": [8], "activation_fn": "relu"}}).encode(), "activation_fn"),
        ("data", json.dumps({"policy_kwargs": {"net_arch": [10**6, 10**6]}}).encode(), "byte limit of a policy file"),
        ("data", json.dumps({"n_steps": 10**13}).encode(), "do not make a PPO model.*MemoryError"),
    ],
    ids=[
        "garbage-policy",
        "garbage-optimizer",
        "data-list",
        "data-not-utf8",
        "n_steps-string",
        "activation_fn",
        "huge-net_arch",
        "huge-rollout-buffer",
    ],
)
def test_bad_entries_are_model_load_errors(model_zip, tmp_path, entry, content, match):
    """A JSON object given as `data` content is merged into the file's real `data`."""
    entries = _entries(model_zip / "model.zip")
    if entry == "data" and content.startswith(b"{"):
        data = json.loads(entries["data"])
        data.update(json.loads(content))
        content = json.dumps(data).encode()
    path = tmp_path / "bad.zip"
    path.write_bytes(_zip({**entries, entry: content}))
    with pytest.raises(ModelLoadError, match=match) as error:
        load_model(path, "ppo", observation_space=OBS, action_space=ACT)
    assert "\n" not in str(error.value)


def test_weights_of_the_wrong_shape_or_not_finite(model_zip, tmp_path):
    import torch

    entries = _entries(model_zip / "model.zip")
    state = torch.load(io.BytesIO(entries["policy.pth"]), weights_only=True)
    for name, change in [("nan", lambda t: t * float("nan")), ("shape", lambda t: torch.zeros(3))]:
        bad = dict(state, log_std=change(state["log_std"]))
        buffer = io.BytesIO()
        torch.save(bad, buffer)
        path = tmp_path / f"{name}.zip"
        path.write_bytes(_zip({**entries, "policy.pth": buffer.getvalue()}))
        with pytest.raises(ModelLoadError, match="log_std"):
            load_model(path, "ppo", observation_space=OBS, action_space=ACT)


def test_deeply_nested_data_is_a_model_load_error(model_zip, tmp_path):
    entries = _entries(model_zip / "model.zip")
    depth = 200_000
    path = tmp_path / "deep.zip"
    path.write_bytes(_zip({**entries, "data": b'{"a": ' + b"[" * depth + b"]" * depth + b"}"}))
    with pytest.raises(ModelLoadError, match="nested too deeply"):
        load_model(path, "ppo", observation_space=OBS, action_space=ACT)


def _bomb(entries: dict, inflated_mib: int) -> bytes:
    """The model's entries with a `data` entry that deflates a JSON string of `inflated_mib` MiB."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as z:
        with z.open("data", "w") as f:
            f.write(b'{"padding": "')
            chunk = b" " * 2**20
            for _ in range(inflated_mib):
                f.write(chunk)
            f.write(b'"}')
        for name, data in entries.items():
            if name != "data":
                z.writestr(name, data)
    return buffer.getvalue()


def _lie_about_size(archive: bytes, size: int) -> bytes:
    """Rewrite the uncompressed size that the local and central headers declare for the first entry."""
    out = bytearray(archive)
    out[22:26] = struct.pack("<I", size)
    central = archive.index(b"PK\x01\x02")
    out[central + 24 : central + 28] = struct.pack("<I", size)
    return bytes(out)


@pytest.mark.parametrize("declared", [None, 1000], ids=["honest-header", "lying-header"])
def test_zip_bomb_is_refused_with_bounded_memory(model_zip, tmp_path, declared):
    bomb = _bomb(_entries(model_zip / "model.zip"), inflated_mib=300)
    assert len(bomb) < 2**20
    if declared is not None:
        bomb = _lie_about_size(bomb, declared)
    path = tmp_path / "bomb.zip"
    path.write_bytes(bomb)
    tracemalloc.start()
    try:
        with pytest.raises(ModelLoadError, match="entry 'data' inflates beyond|truncated or corrupt: entry 'data'"):
            load_model(path, "ppo", observation_space=OBS, action_space=ACT)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 64 * 2**20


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
    np.savez(tmp_path / "pickled.npz", meta=np.array([_Exploit(tmp_path / "pwned2")], dtype=object))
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


def _stats_arrays(path) -> dict:
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: np.array(data[k]) for k in data.files}
    arrays["meta"] = json.loads(str(arrays["meta"]))
    return arrays


def _write_stats(path, arrays: dict) -> None:
    arrays = dict(arrays, meta=np.array(json.dumps(arrays["meta"])))
    np.savez(path, **arrays)


@pytest.mark.parametrize(
    "field, value",
    [
        ("epsilon", -1e9),
        ("epsilon", 0.0),
        ("epsilon", float("inf")),
        ("clip_obs", float("nan")),
        ("clip_obs", "ten"),
        ("clip_obs", -1.0),
        ("clip_obs", 1e300),  # normalized observations beyond float32: NaN actions
        ("epsilon", 2.0),
        ("clip_reward", None),
        ("gamma", 1.5),
        ("obs_count", -3.0),
        ("ret_count", float("nan")),
        ("norm_obs", "yes"),
        ("obs_mean", np.full(36, np.nan)),
        ("obs_var", -np.ones(36)),
        ("obs_var", np.ones(35)),
        ("obs_var", np.ones((36, 1))),
        ("obs_mean", np.arange(36)),
        ("obs_mean", np.zeros(36, complex)),
        ("ret_var", np.array(-1.0)),
        ("ret_mean", np.array(np.inf)),
        ("ret_mean", np.zeros(3)),
        ("unexpected", 1.0),
    ],
    ids=lambda v: v if isinstance(v, str) else None,
)
def test_every_normalization_field_is_validated(model_zip, tmp_path, field, value):
    arrays = _stats_arrays(model_zip / "stats.npz")
    if isinstance(value, np.ndarray):
        arrays[field] = value
    else:
        arrays["meta"][field] = value  # json.dumps writes NaN and Infinity, which json.loads reads back
    path = tmp_path / "bad.npz"
    _write_stats(path, arrays)
    with pytest.raises(NormalizationError, match=field) as error:
        load_stats(path, obs_dim=36)
    assert "\n" not in str(error.value)


def test_normalization_file_size_and_members_are_capped(model_zip, tmp_path):
    arrays = _stats_arrays(model_zip / "stats.npz")
    path = tmp_path / "big.npz"
    arrays["meta"] = dict(arrays["meta"], note="x" * (20 * 2**20))
    arrays = dict(arrays, meta=np.array(json.dumps(arrays["meta"])))
    np.savez_compressed(path, **arrays)
    assert path.stat().st_size < 2**20
    tracemalloc.start()
    try:
        with pytest.raises(NormalizationError, match="meta.*inflates beyond"):
            load_stats(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 32 * 2**20
    path.write_bytes(b"\x00" * (17 * 2**20))
    with pytest.raises(NormalizationError, match="larger than"):
        load_stats(path)


def test_normalization_array_header_cannot_claim_more_than_it_holds(model_zip, tmp_path):
    arrays = _stats_arrays(model_zip / "stats.npz")
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (10**10,)})
    path = tmp_path / "liar.npz"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("meta.npy", _npy(np.array(json.dumps(arrays["meta"]))))
        z.writestr("obs_mean.npy", b"\x93NUMPY\x01\x00" + header.getvalue()[8:] + b"\x00" * 64)
        for name in ("obs_var", "ret_mean", "ret_var"):
            z.writestr(f"{name}.npy", _npy(arrays[name]))
    with pytest.raises(NormalizationError, match="obs_mean"):
        load_stats(path)


def _npy(array) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()
