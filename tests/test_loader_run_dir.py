"""`agents.policies.load_trained_policy`: the shipped policies act as they did before the loader was
rewritten, both run-directory layouts load, and a bad run record is a one-line ModelLoadError that
names the field."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from agents.model_io import ModelLoadError
from agents.policies import load_trained_policy

PRETRAINED = Path(__file__).resolve().parents[1] / "agents" / "pretrained"

# Actions of the shipped policies on `_observations()`, rows 0-2, recorded with the loader that
# called PPO.load (commit 0fbb6c2), before it was replaced.
OLD_ACTIONS = {
    ("residual_dobc", True): [
        [-0.05790117010474205, -0.38185620307922363, 0.5652179718017578, 0.07296585291624069],
        [-0.0036319242790341377, 0.6347151398658752, -0.15781383216381073, -0.007508422713726759],
        [0.04468166455626488, 0.2586190104484558, -0.10143400728702545, 0.002804876770824194],
    ],
    ("residual_dobc", False): [
        [-0.05253306031227112, -0.3630419671535492, 0.5653367638587952, 0.09141344577074051],
        [-0.02890067547559738, 0.6045916676521301, -0.14701108634471893, -0.014102811925113201],
        [0.050912000238895416, 0.20514795184135437, -0.12788571417331696, 0.004237951710820198],
    ],
    ("residual_reference", True): [
        [0.006725805811583996, -0.47681447863578796, 0.8720592260360718, -0.02493416517972946],
        [-0.0011203414760529995, 0.674003541469574, -0.2583993375301361, 0.035425975918769836],
        [-0.012790171429514885, 0.415801078081131, -0.326692134141922, -0.009701861999928951],
    ],
    ("residual_reference", False): [
        [0.008725937455892563, -0.4855060279369354, 0.8875784873962402, -0.0016479380428791046],
        [0.011386537924408913, 0.6427116990089417, -0.24853666126728058, 0.021004414185881615],
        [-0.013003204949200153, 0.4210851788520813, -0.31813985109329224, -0.01658254861831665],
    ],
}


def _observations() -> np.ndarray:
    return np.random.default_rng(123).normal(size=(5, 36)) * 2.0


@pytest.mark.parametrize("run, best", sorted(OLD_ACTIONS))
def test_shipped_policies_act_as_with_the_old_loader(run, best):
    spec = load_trained_policy(PRETRAINED / run, best=best)
    assert spec.base == run.removeprefix("residual_")
    assert spec.source.endswith("best_model.zip" if best else "/model.zip")
    # atol: float32 matrix products may sum in another order on another BLAS build (~1e-7).
    np.testing.assert_allclose(spec.act(_observations())[:3], OLD_ACTIONS[run, best], rtol=0, atol=1e-6)


@pytest.fixture
def run_copy(tmp_path):
    run = tmp_path / "run"
    shutil.copytree(PRETRAINED / "residual_dobc", run)
    return run


def test_best_directory_layout_is_preferred(run_copy):
    (run_copy / "best").mkdir()
    (run_copy / "best_model.zip").rename(run_copy / "best" / "model.zip")
    (run_copy / "best_vecnormalize.npz").rename(run_copy / "best" / "vecnormalize.npz")
    spec = load_trained_policy(run_copy)
    assert spec.source == str(run_copy / "best" / "model.zip")
    np.testing.assert_allclose(spec.act(_observations())[:3], OLD_ACTIONS["residual_dobc", True], rtol=0, atol=1e-6)
    assert load_trained_policy(run_copy, best=False).source == str(run_copy / "model.zip")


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

    marker = tmp_path / "pwned"
    for name in ("model.zip", "best_model.zip"):
        entries = _entries(run_copy / name)
        data = json.loads(entries["data"])
        data["ep_info_buffer"] = data["ep_success_buffer"] = _serialized_payload(marker)
        (run_copy / name).write_bytes(_zip({**entries, "data": json.dumps(data).encode()}))
    for best in (True, False):
        spec = load_trained_policy(run_copy, best=best)
        np.testing.assert_allclose(spec.act(_observations())[:3], OLD_ACTIONS["residual_dobc", best], rtol=0, atol=1e-6)
    assert not marker.exists()


def _final_only(run: Path) -> Path:
    """The run with its final model and statistics only (no best pair to fall back on)."""
    for name in ("best_model.zip", "best_vecnormalize.npz"):
        (run / name).unlink()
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
    data = (PRETRAINED / "residual_dobc" / "model.zip").read_bytes()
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

    (run_copy / "best_model.zip").unlink()
    os.mkfifo(run_copy / "best_model.zip")  # the final model.zip is another policy: no silent fallback
    with pytest.raises(ModelLoadError, match="best_model.zip is not a regular file"):
        _load_with_alarm(run_copy)
