"""`agents.policies.load_trained_policy`: the shipped policies act as they did with the loader that
called stable-baselines3's `PPO.load`, the best model in `best/` is preferred over the final one,
and a bad run record is a one-line ModelLoadError that names the field."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from agents.model_io import ModelLoadError
from agents.policies import MIN_FORWARD_BATCH, load_trained_policy

PRETRAINED = Path(__file__).resolve().parents[1] / "agents" / "pretrained"
SHIPPED_BASES = {
    "residual_dobc_tuned": "dobc-tuned",
    "residual_reference_tuned": "reference-tuned",
    "ppo_scratch": None,
}

# Actions of residual_dobc_tuned on `_observations(48)`, rows 0-2, recorded with `_sb3_actions`
# (stable-baselines3 2.9.2): they change only with the shipped files or stable-baselines3. Its best
# checkpoint is the step-0 policy (no checkpoint beat DOBC-tuned on every part of the held-out
# episodes; docs/training.md), whose mean action layer is zero: DOBC-tuned itself.
RECORDED_ACTIONS = {
    True: [[0.0] * 6] * 3,
    False: [
        [0.1345851719379425, -0.016571450978517532, 0.08831894397735596, 0.0067840805277228355, 0.014966951683163643,
         0.08982351422309875],
        [-0.03206385672092438, -0.0737878605723381, 0.0861925482749939, 0.013409782201051712, 0.0013493429869413376,
         0.0633196011185646],
        [0.06954874098300934, -0.05605538934469223, 0.010783577337861061, 0.07099199295043945, -0.002685433253645897,
         0.0029952600598335266],
    ],
}  # fmt: skip


def _observations(dim: int) -> np.ndarray:
    # MIN_FORWARD_BATCH rows: stable-baselines3 gets the batch size that the loaded policy computes
    # on (`agents.policies.batch_invariant`), so both give the same actions bit for bit.
    return np.random.default_rng(123).normal(size=(MIN_FORWARD_BATCH, dim)) * 2.0


def _sb3_actions(folder: Path, tmp_path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(observations, actions) of the model and statistics in `folder` as the loader before
    `agents.model_io` computed them: stable-baselines3's `PPO.load` of a copy of `model.zip`, and
    VecNormalize's normalization with the arrays of `vecnormalize.npz` read by `np.load`."""
    from stable_baselines3 import PPO

    copy = tmp_path / "sb3-copy.zip"
    shutil.copyfile(folder / "model.zip", copy)
    model = PPO.load(copy, device="cpu")
    with np.load(folder / "vecnormalize.npz", allow_pickle=False) as stats:
        mean, var, meta = stats["obs_mean"], stats["obs_var"], json.loads(str(stats["meta"]))
    obs = _observations(mean.shape[0])
    normalized = np.clip((obs - mean) / np.sqrt(var + meta["epsilon"]), -meta["clip_obs"], meta["clip_obs"])
    return obs, model.predict(normalized.astype(np.float32), deterministic=True)[0]


@pytest.mark.parametrize(
    "run, best",
    [("residual_dobc_tuned", True), ("residual_dobc_tuned", False), ("residual_reference_tuned", True),
     ("residual_reference_tuned", False), ("ppo_scratch", True), ("ppo_scratch", False)],
)  # fmt: skip
def test_shipped_policies_act_as_with_the_old_loader(run, best, tmp_path):
    folder = PRETRAINED / run / "best" if best else PRETRAINED / run
    spec = load_trained_policy(PRETRAINED / run, best=best)
    assert spec.base == SHIPPED_BASES[run]
    assert spec.source == str(folder / "model.zip")
    obs, expected = _sb3_actions(folder, tmp_path)
    np.testing.assert_array_equal(spec.act(obs), expected)
    np.testing.assert_array_equal(spec.act(obs[:3]), expected[:3])  # a few rows: the same actions


@pytest.mark.parametrize("best", [True, False])
def test_the_shipped_residual_over_dobc_tuned_acts_as_recorded(best, tmp_path):
    run = PRETRAINED / "residual_dobc_tuned"
    obs, actions = _sb3_actions(run / "best" if best else run, tmp_path)
    # atol: float32 matrix products may sum in another order on another BLAS build (~1e-7).
    np.testing.assert_allclose(actions[:3], RECORDED_ACTIONS[best], rtol=0, atol=1e-6)
    spec = load_trained_policy(run, best=best)
    np.testing.assert_allclose(spec.act(obs[:3]), RECORDED_ACTIONS[best], rtol=0, atol=1e-6)


@pytest.fixture
def run_copy(tmp_path):
    run = tmp_path / "run"
    shutil.copytree(PRETRAINED / "residual_dobc_tuned", run)
    return run


def test_best_directory_layout_is_preferred(run_copy, tmp_path):
    spec = load_trained_policy(run_copy)
    assert spec.source == str(run_copy / "best" / "model.zip")
    obs, best = _sb3_actions(run_copy / "best", tmp_path)
    np.testing.assert_array_equal(spec.act(obs), best)
    _, final = _sb3_actions(run_copy, tmp_path)
    assert not np.array_equal(best, final)  # two policies: which one is loaded shows
    spec = load_trained_policy(run_copy, best=False)
    assert spec.source == str(run_copy / "model.zip")
    np.testing.assert_array_equal(spec.act(obs), final)
    shutil.rmtree(run_copy / "best")  # no evaluation was kept as the best: the final model
    spec = load_trained_policy(run_copy)
    assert spec.source == str(run_copy / "model.zip")
    np.testing.assert_array_equal(spec.act(obs), final)


def _edit_record(run, edit) -> None:
    record = json.loads((run / "config.json").read_text())
    edit(record)
    (run / "config.json").write_text(json.dumps(record))


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda r: r["args"].update(base="bogus"), "args.base"),
        (lambda r: r["args"].update(algo="dqn"), "args.algo"),
        (lambda r: r.pop("args"), "no args"),
        (lambda r: r["residual"].update(residual_scale=5.0), "residual.residual_scale"),
        (lambda r: r["residual"].update(residual_scale="big"), "residual.residual_scale"),
        (lambda r: r["residual"].update(include_d_hat="yes"), "residual.include_d_hat"),
        (lambda r: r["residual"].update(exploit=1), "residual has unknown key 'exploit'"),
        (lambda r: r.update(residual=[1]), "residual must be a JSON object"),
        (lambda r: r["hyperparameters"].update(learning_rate="fast"), "learning_rate"),
        (lambda r: r["hyperparameters"].update(n_steps=-1), "n_steps"),
        (lambda r: r["hyperparameters"].update(gamma=float("nan")), "gamma"),
        (lambda r: r["hyperparameters"].update(policy_class="x"), "unknown PPO hyperparameter 'policy_class'"),
        (lambda r: r["hyperparameters"].update(net_arch=[32, 32]), "net_arch"),
    ],
)
def test_bad_run_record_fields_are_named(run_copy, edit, match):
    _edit_record(run_copy, edit)
    with pytest.raises(ModelLoadError, match=match) as error:
        load_trained_policy(run_copy)
    assert "\n" not in str(error.value)


@pytest.mark.parametrize(
    "content, match",
    [
        (b"{not json", "not a valid run record"),
        (b"[" * 200_000 + b"]" * 200_000, "nested too deeply"),
        (b'{"args": {"base": "dobc"}, "pad": "' + b" " * (2**20) + b'"}', "larger than"),
    ],
)
def test_unreadable_run_records(run_copy, content, match):
    (run_copy / "config.json").write_bytes(content)
    with pytest.raises(ModelLoadError, match=match):
        load_trained_policy(run_copy)


def test_missing_record(tmp_path):
    with pytest.raises(ModelLoadError, match="no config.json"):
        load_trained_policy(tmp_path)


def test_poisoned_run_directory_never_runs_its_payload(run_copy, tmp_path):
    """The poisoned-model probe through `load_trained_policy` (what benchmark.py calls): every model
    file of the run carries an `os.system` payload in `ep_info_buffer` and `ep_success_buffer`."""
    from test_untrusted_files import _entries, _serialized_payload, _zip

    unpoisoned = {best: _sb3_actions(run_copy / ("best" if best else ""), tmp_path) for best in (True, False)}
    marker = tmp_path / "pwned"
    for name in ("model.zip", "best/model.zip"):
        entries = _entries(run_copy / name)
        data = json.loads(entries["data"])
        data["ep_info_buffer"] = data["ep_success_buffer"] = _serialized_payload(marker)
        (run_copy / name).write_bytes(_zip({**entries, "data": json.dumps(data).encode()}))
    for best, (obs, actions) in unpoisoned.items():
        np.testing.assert_array_equal(load_trained_policy(run_copy, best=best).act(obs), actions)
    assert not marker.exists()


def _final_only(run: Path) -> Path:
    """The run with its final model and statistics only (no best pair to fall back on)."""
    shutil.rmtree(run / "best")
    return run


def _load_with_alarm(run: Path):
    """load_trained_policy, failing the test instead of hanging if a read blocks."""
    import signal

    def _timeout(signum, frame):
        raise AssertionError("the loader blocked")

    previous = signal.signal(signal.SIGALRM, _timeout)
    signal.alarm(30)
    try:
        return load_trained_policy(run)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


@pytest.mark.parametrize("kind", ["fifo", "device", "directory"])
def test_a_model_or_statistics_file_that_is_not_a_regular_file_is_refused_unread(run_copy, kind):
    import os

    run = _final_only(run_copy)
    target = run / ("model.zip" if kind != "device" else "vecnormalize.npz")
    target.unlink()
    if kind == "fifo":
        os.mkfifo(target)  # opening it would block until a writer comes
    elif kind == "device":
        target.symlink_to("/dev/zero")  # reading it would never end
    else:
        target.mkdir()
    with pytest.raises(ModelLoadError, match=f"{target} is not a regular file"):
        _load_with_alarm(run)


def test_size_limits_are_checked_before_reading_and_errors_name_the_users_file(run_copy):
    from agents.model_io import MAX_FILE_BYTES

    run = _final_only(run_copy)
    model = run / "model.zip"
    with model.open("r+b") as f:  # sparse: no 1 GiB is written or read
        f.truncate(MAX_FILE_BYTES + 1)
    with pytest.raises(ModelLoadError, match=f"{model} is larger than the {MAX_FILE_BYTES} byte limit"):
        _load_with_alarm(run)
    data = (PRETRAINED / "residual_dobc_tuned" / "model.zip").read_bytes()
    model.write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelLoadError) as error:
        _load_with_alarm(run)
    assert str(model) in str(error.value) and "uav-policy-" not in str(error.value)  # not the snapshot's copy


def _flag_encrypted(path: Path, entry: str) -> None:
    """Set the 'encrypted' bit of a zip entry in its local header and the central directory."""
    import struct

    raw = bytearray(path.read_bytes())
    name = entry.encode()
    for signature, flag_at, name_at in ((b"PK\x03\x04", 6, 30), (b"PK\x01\x02", 8, 46)):
        start = 0
        while (start := raw.find(signature, start)) != -1:
            length = struct.unpack_from("<H", raw, start + name_at - (2 if signature == b"PK\x03\x04" else 18))[0]
            if raw[start + name_at : start + name_at + length] == name:
                raw[start + flag_at] |= 0x01
            start += 4
    path.write_bytes(bytes(raw))


def test_an_entry_flagged_as_encrypted_is_a_model_load_error(run_copy):
    run = _final_only(run_copy)
    _flag_encrypted(run / "model.zip", "data")
    with pytest.raises(ModelLoadError, match="model.zip is truncated or corrupt: entry 'data'"):
        _load_with_alarm(run)


@pytest.mark.parametrize(
    "edit, match",
    [
        (
            lambda r: r["residual"].update(residual="setpoint", setpoint_scale=1e300),
            r"setpoint_scale must be a number in \(0, 10\]",
        ),
        (
            lambda r: r["residual"].update(residual="accel", accel_scale=21.0),
            r"accel_scale must be a number in \(0, 20\]",
        ),
        (
            lambda r: r.setdefault("hyperparameters", {}).update(net_arch=[8] * 50_000),
            r"net_arch must be .* \(at most 64\)",
        ),
    ],
)
def test_record_values_the_policy_would_refuse_later_are_refused_at_load(run_copy, edit, match):
    record = json.loads((run_copy / "config.json").read_text())
    edit(record)
    (run_copy / "config.json").write_text(json.dumps(record))
    with pytest.raises(ModelLoadError, match=match) as error:
        load_trained_policy(run_copy)
    assert len(str(error.value)) < 1000


def test_a_best_model_that_is_not_a_regular_file_is_refused_not_passed_over(run_copy):
    import os

    (run_copy / "best" / "model.zip").unlink()
    os.mkfifo(run_copy / "best" / "model.zip")  # the final model.zip is another policy: no silent fallback
    with pytest.raises(ModelLoadError, match="best/model.zip is not a regular file"):
        _load_with_alarm(run_copy)
