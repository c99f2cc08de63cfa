"""The gains tuner (baselines/tune.py), tuned-gains files (baselines/gains.py) and the oracle bound.

Equality checks here are exact (array_equal): a gains file stores each float as the shortest repr
that reads back to the same double, and the policies compared run the same code on the same
inputs, so there is no round-off to allow for.
"""

import copy
import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from postgres_server import PostgresServer

import uav_payload_env  # noqa: F401  (registers the ids)
from agents.vec_env import SB3VectorEnv
from baselines import study as study_tools
from baselines import tune
from baselines.controllers import ControllerGains
from baselines.gains import GainsFileError, ObserverDesign, TunedGains, load_tuned_gains, tuned_gains_path
from baselines.observer import PAPER_L, design_gain
from baselines.policy import BASES, BaselinePolicy

REPO = Path(__file__).resolve().parent.parent
optuna = pytest.importorskip("optuna")


def _study(out: Path, base: str = "dobc"):
    from optuna.storages.journal import JournalFileBackend

    storage = optuna.storages.JournalStorage(JournalFileBackend(str(out / "study.journal")))
    return optuna.load_study(study_name=f"{base}-gains", storage=storage)


def _episode(base, env_id="UAVPayloadRandomized-v0", n=2, steps=150, seed=3_000_000, **env_kwargs):
    """States of n episodes of `steps` control steps under a base (name or BaselinePolicy)."""
    vec = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **env_kwargs)
    env = vec.unwrapped
    venv = SB3VectorEnv(env, base=base if not callable(base) else base(env))
    venv.seed(seed)
    venv.reset()
    states = [env.states.copy()]
    for _ in range(steps):
        venv.step(np.zeros((n, 4), dtype=np.float32))
        states.append(env.states.copy())
    return np.array(states)


# ---------------------------------------------------------------------------------------------
# The tuner.


def test_smoke_run_writes_study_and_gains_and_resumes(tmp_path):
    out = tmp_path / "run"
    args = ["--smoke", "--out", str(out), "--no-progress", "--n-trials", "3"]
    assert tune.main(args) == 0
    study = _study(out)
    assert len(study.trials) == 3
    assert study.trials[0].params == tune.default_params("dobc")  # trial 0 is the default
    tuned = load_tuned_gains(out / "dobc.json")
    best = tune.choose_best(study)
    assert tuned.gains == tune.params_to_gains(best.params)
    assert tuned.record["best"]["trial"] == best.number
    assert tuned.record["study"]["command"] == "python -m baselines.tune " + " ".join(args)
    for key in ("iae", "ise", "itae", "max_swing_deg", "control_effort", "failures"):
        assert key in study.trials[0].user_attrs
    assert (out / "dobc_study.png").stat().st_size > 0
    assert tune.main(args) == 0  # the same command again: the same study, three more trials
    study = _study(out)
    assert len(study.trials) == 6
    assert [t.number for t in study.trials] == list(range(6))
    assert sum(t.params == tune.default_params("dobc") for t in study.trials) == 1


def test_default_params_give_the_default_gains_exactly():
    assert tune.params_to_gains(tune.default_params("dobc")) == ControllerGains()
    assert tune.params_to_observer("dobc", tune.default_params("dobc")) == ObserverDesign("paper")
    assert tune.params_to_observer("reference", tune.default_params("reference")) is None


def test_study_refuses_other_settings(tmp_path):
    out = tmp_path / "run"
    assert tune.main(["--smoke", "--out", str(out), "--no-progress", "--n-trials", "1"]) == 0
    with pytest.raises(SystemExit, match="episodes"):
        tune.main(["--smoke", "--out", str(out), "--no-progress", "--n-trials", "1", "--episodes", "3"])


@pytest.mark.parametrize(
    "args, message",
    [
        (["--episodes", "0"], "--episodes and --n-workers >= 1"),  # was silently 32
        (["--timeout", "nan"], "--timeout must be a number"),  # ran no trial and exited 0
        (["--max-episode-steps", "-5"], "--max-episode-steps must be >= 2"),
    ],
)
def test_bad_tuner_arguments_are_refused_before_a_study_is_made(tmp_path, args, message, capsys):
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as exc:
        tune.main(["--smoke", "--out", str(out), "--no-progress", *args])
    assert exc.value.code == 2 and message in capsys.readouterr().err  # a usage error, as row 22's
    assert not out.exists() or not any(out.iterdir())


def test_choose_best_keeps_the_constraints():
    """Best return among trials with no failure and a swing at most 2 deg above trial 0's."""
    study = optuna.create_study(direction="maximize")
    for value, rate, swing in (
        (-400.0, 0.0, 12.0),
        (-10.0, 0.25, 12.0),
        (-20.0, 0.0, 14.5),
        (-50.0, 0.0, 13.9),
        (-60.0, 0.0, 11.0),
    ):
        trial = study.ask()
        trial.set_user_attr("failure_rate", rate)
        trial.set_user_attr("max_swing_deg", swing)
        study.tell(trial, value)
    assert tune.choose_best(study).number == 3  # 1 had failures, 2 swings 2.5 deg more than 0


# ---------------------------------------------------------------------------------------------
# Tuned gains files.


@pytest.mark.parametrize("base", ["dobc", "reference"])
def test_shipped_gains_load_and_equal_the_explicit_gains(base):
    data = json.loads(tuned_gains_path(base).read_text())
    explicit = ControllerGains(**{k: tuple(v) if isinstance(v, list) else v for k, v in data["gains"].items()})
    kwargs = {}
    if base == "dobc":
        obs = data["observer"]
        L = PAPER_L if obs["design"] == "paper" else design_gain(bandwidth=np.array(obs["bandwidth"]))
        kwargs["observer_gain"] = L
    loaded = _episode(f"{base}-tuned")
    written_out = _episode(lambda env: BaselinePolicy(base, env, gains=explicit, **kwargs))
    assert np.array_equal(loaded, written_out)
    also = _episode(lambda env: BaselinePolicy(base, env, gains="tuned"))
    assert np.array_equal(loaded, also)
    assert not np.array_equal(loaded, _episode(base))  # the tuned gains are not the default


def test_tuned_bases_are_accepted_everywhere():
    from agents.vec_env import make_sb3_vec_env

    for base in BASES:
        venv = make_sb3_vec_env("UAVPayload-v0", 2, base=base, env_kwargs={"max_episode_steps": 3})
        venv.reset()
        venv.step(np.zeros((2, 4), dtype=np.float32))
    with pytest.raises(ValueError, match="unknown baseline"):
        BaselinePolicy("dobc-tunned")
    with pytest.raises(ValueError, match="uses the tuned gains"):
        BaselinePolicy("dobc-tuned", gains="default")


def _good_file() -> dict:
    return TunedGains("dobc", ControllerGains(), ObserverDesign("bandwidth", (5.0,) * 6)).to_dict()


def _without(data, *keys):
    data = copy.deepcopy(data)
    target = data
    for k in keys[:-1]:
        target = target[k]
    del target[keys[-1]]
    return data


def _with(data, value, *keys):
    data = copy.deepcopy(data)
    target = data
    for k in keys[:-1]:
        target = target[k]
    target[keys[-1]] = value
    return data


BAD_FILES = {
    "missing gains key": (lambda d: _without(d, "gains", "kd4_passive"), "gains.kd4_passive"),
    "missing observer": (lambda d: _without(d, "observer"), "'observer'"),
    "negative gain": (lambda d: _with(d, -1.0, "gains", "kp3_passive", 1), r"gains.kp3_passive\[1\] must be positive"),
    "zero gain": (lambda d: _with(d, 0, "gains", "kp1_active", 0), r"gains.kp1_active\[0\] must be positive"),
    "NaN gain": (lambda d: _with(d, float("nan"), "gains", "kd2_active", 2), r"gains.kd2_active\[2\] must be finite"),
    "infinite tilt": (lambda d: _with(d, float("inf"), "gains", "max_tilt"), "gains.max_tilt must be finite"),
    "tilt beyond 90 deg": (lambda d: _with(d, 2.0, "gains", "max_tilt"), "gains.max_tilt must be below"),
    "string gain": (lambda d: _with(d, "6.0", "gains", "kp1_active", 0), r"gains.kp1_active\[0\] must be a number"),
    "bool gain": (lambda d: _with(d, True, "gains", "kp4_passive", 0), r"gains.kp4_passive\[0\] must be a number"),
    "wrong length": (lambda d: _with(d, [1.0, 2.0], "gains", "kp1_active"), "gains.kp1_active must be a list of 4"),
    "not a list": (lambda d: _with(d, 3.0, "gains", "kp3_passive"), "gains.kp3_passive must be a list of 2"),
    "unknown gain": (lambda d: _with(d, [1.0], "gains", "kp5"), "unknown field 'gains.kp5'"),
    "negative bandwidth": (
        lambda d: _with(d, -5.0, "observer", "bandwidth", 3),
        r"observer.bandwidth\[3\] must be positive",
    ),
    "missing bandwidth": (lambda d: _without(d, "observer", "bandwidth"), "observer.bandwidth"),
    "huge gain": (lambda d: _with(d, 1e308, "gains", "kp2_active", 1), "gains.kp2_active must be at most 10000"),
    "huge bandwidth": (
        lambda d: _with(d, 1e300, "observer", "bandwidth", 0),
        "observer.bandwidth must be at most 1000 rad/s",
    ),
    "unknown design": (lambda d: _with(d, "lqr", "observer", "design"), "observer.design"),
    "wrong base": (lambda d: _with(d, "pid", "base"), "base must be"),
    "wrong format": (lambda d: _with(d, "something else", "format"), "format must be"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_gains_file_is_refused_naming_the_field(tmp_path, case):
    edit, message = BAD_FILES[case]
    path = tmp_path / "gains.json"
    path.write_text(json.dumps(edit(_good_file())))  # Python writes NaN and Infinity, as a hand edit might
    with pytest.raises(GainsFileError, match=message):
        load_tuned_gains(path)
    with pytest.raises(GainsFileError, match=message):
        BaselinePolicy("dobc", gains=path)


def test_unreadable_gains_files_are_refused(tmp_path):
    with pytest.raises(GainsFileError, match="cannot read"):
        load_tuned_gains(tmp_path / "absent.json")
    (tmp_path / "cut.json").write_text(json.dumps(_good_file())[:50])
    with pytest.raises(GainsFileError, match="not valid JSON"):
        load_tuned_gains(tmp_path / "cut.json")
    (tmp_path / "list.json").write_text("[1, 2]")
    with pytest.raises(GainsFileError, match="JSON object"):
        load_tuned_gains(tmp_path / "list.json")
    for name, content, message in (
        ("binary.json", b"\xff\xfe\x00garbage", "not valid JSON"),
        ("deep.json", b"[" * 100_000 + b"]" * 100_000, "nested too deeply"),
        ("digits.json", b"1" * 5000, "not valid JSON"),
        ("big.json", b" " * (2**20 + 1), "larger than"),
    ):
        (tmp_path / name).write_bytes(content)
        with pytest.raises(GainsFileError, match=message):
            load_tuned_gains(tmp_path / name)
    (tmp_path / "zero.json").symlink_to("/dev/zero")  # a read that never ends
    with pytest.raises(GainsFileError, match="is not a regular file"):
        load_tuned_gains(tmp_path / "zero.json")


def test_gains_file_round_trips(tmp_path):
    tuned = TunedGains("dobc", tune.params_to_gains(tune.default_params("dobc") | {"xy_omega": 3.3}))
    tuned = TunedGains(tuned.base, tuned.gains, ObserverDesign("bandwidth", (7.1, 7.1, 3.0, 7.1, 7.1, 3.0)))
    back = load_tuned_gains(tuned.write(tmp_path / "g.json"))
    assert back == tuned


# ---------------------------------------------------------------------------------------------
# The oracle bound.


CALM = {"wind": "none", "params": {"C_d_v": 0.0, "C_d_p": 0.0}}


def test_oracle_in_a_disturbance_free_env_equals_dobc_tuned_without_estimate():
    """No wind and zero drag: the true disturbance is 0, so the oracle is the DOBC-tuned control
    law with d = 0, bit for bit. DOBC-tuned itself differs slightly: its observer is linear
    (Eq. 17), so on a manoeuvre it reads the model's nonlinearity as a (small) disturbance."""
    tuned = load_tuned_gains("dobc")
    oracle = _episode("dobc-oracle", "UAVPayload-v0", steps=300, **CALM)
    law_without_estimate = _episode(
        lambda env: BaselinePolicy("reference", env, gains=tuned.gains), "UAVPayload-v0", steps=300, **CALM
    )
    assert np.array_equal(oracle, law_without_estimate)
    dobc_tuned = _episode("dobc-tuned", "UAVPayload-v0", steps=300, **CALM)
    # Same flight to within centimetres over 3 s (the estimate of the nonlinearity is small).
    assert np.max(np.abs(oracle[:, :, :3] - dobc_tuned[:, :, :3])) < 0.05


def test_oracle_at_hover_without_disturbance_equals_dobc_tuned():
    """At the hover equilibrium the linear observer is exact, its estimate stays 0 to round-off and
    DOBC-tuned and the oracle fly the same (to 1e-9 m: round-off over 2 s)."""
    hover = {"trajectory": {"type": "hover", "duration": 2.0}}
    oracle = _episode("dobc-oracle", "UAVPayload-v0", steps=200, **CALM, **hover)
    dobc = _episode("dobc-tuned", "UAVPayload-v0", steps=200, **CALM, **hover)
    np.testing.assert_allclose(oracle, dobc, rtol=0, atol=1e-9)


def test_oracle_uses_the_environments_disturbance():
    vec = gym.make_vec("UAVPayload-v0", num_envs=2, vectorization_mode="vector_entry_point")
    env = vec.unwrapped
    venv = SB3VectorEnv(env, base="dobc-oracle")
    venv.seed(5)
    venv.reset()
    for _ in range(20):
        venv.step(np.zeros((2, 4), dtype=np.float32))
    assert np.array_equal(venv.base.d_hat, env.disturbances)
    assert np.all(np.abs(env.disturbances[:, :2]) > 0.1)  # the paper's wind: a real drag
    with pytest.raises(ValueError, match="needs the true disturbance"):
        BaselinePolicy("dobc-oracle", env).predict(np.zeros((2, *env.single_observation_space.shape), np.float32))


# ---------------------------------------------------------------------------------------------
# Two workers on one PostgreSQL study.


@pytest.fixture
def postgres_url():
    """A throwaway PostgreSQL server on loopback (tests/postgres_server.py)."""
    server = PostgresServer()
    try:
        yield server.url
    finally:
        server.close()


def test_two_workers_share_one_postgresql_study(postgres_url, tmp_path):
    out = tmp_path / "run"
    n_trials = 8
    cmd = [
        sys.executable, "-m", "baselines.tune", "--smoke", "--no-progress", "--storage", postgres_url,
        "--study-name", "shared", "--n-workers", "2", "--n-trials", str(n_trials), "--out", str(out),
    ]  # fmt: skip
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    study = optuna.load_study(study_name="shared", storage=study_tools.open_storage(postgres_url))
    trials = study.trials
    assert [t.number for t in trials] == list(range(n_trials))  # none lost
    assert all(t.state.is_finished() and t.state.name != "FAIL" for t in trials)
    workers = [json.loads(p.read_text()) for p in sorted((out / "workers").glob("*.json"))]
    assert len(workers) == 2
    ran = [n for w in workers for n in w["trials"]]
    assert sorted(ran) == list(range(n_trials))  # each trial run by exactly one worker: none duplicated
    assert all(w["trials"] for w in workers)  # both worked on the study
    assert {t.user_attrs["worker"] for t in trials} == {w["worker"] for w in workers}
    best = tune.choose_best(study).number
    assert [w["best_trial"] for w in workers] == [best, best]  # the best trial is seen by both
    assert load_tuned_gains(out / "dobc.json").record["best"]["trial"] == best
    assert "postgresql://postgres@127.0.0.1" in load_tuned_gains(out / "dobc.json").record["study"]["storage"]


@pytest.mark.parametrize("module", ["baselines.tune", "agents.tune"])
def test_tuner_help_documents_every_option(module):
    import importlib
    import re

    parser = importlib.import_module(module).build_parser()
    for action in parser._actions:
        assert action.help, f"{module}: {action.option_strings} has no help text"
    text = " ".join(parser.format_help().split())
    assert (
        "(default: None)" not in text
        and "(default: False)" not in text
        and not re.search(r"\(default: [^()]*\) \(default:", text)
    )


def test_tuners_keep_a_users_files_in_a_directory_that_is_not_a_study(tmp_path):
    from agents import tune as ppo_tune

    for module, names in ((tune, ("trials.csv", "dobc.json")), (ppo_tune, ("trials.csv", "best.json"))):
        out = tmp_path / module.__name__
        out.mkdir()
        for name in names:
            (out / name).write_text(f"the user's {name}")
        with pytest.raises(SystemExit, match=f"holds no study .* but holds {names[0]}"):
            module.main(["--smoke", "--n-trials", "1", "--out", str(out)])
        assert all((out / n).read_text() == f"the user's {n}" for n in names)
        assert not (out / "study.journal").exists()
        (tmp_path / "file").write_text("x")
        with pytest.raises(SystemExit, match="is not a directory"):
            module.main(["--smoke", "--n-trials", "1", "--out", str(tmp_path / "file")])


def test_plot_only_without_a_study_is_refused(tmp_path):
    with pytest.raises(SystemExit, match="--plot-only: .* holds no study"):
        tune.main(["--plot-only", "--out", str(tmp_path / "typo")])
    assert not (tmp_path / "typo").exists()


@pytest.mark.parametrize("content", ["garbage{{\n", "[" * 100_000 + "]" * 100_000 + "\n"])
def test_a_study_journal_that_cannot_be_read_is_named(tmp_path, content):
    from agents import tune as ppo_tune

    for module in (tune, ppo_tune):
        out = tmp_path / module.__name__
        out.mkdir()
        (out / "study.journal").write_text(content)
        with pytest.raises(SystemExit, match=f"cannot open the study storage journal:{out / 'study.journal'}"):
            module.main(["--smoke", "--n-trials", "0", "--out", str(out)])


def test_one_output_directory_holds_one_study(tmp_path):
    """A second study in an --out (another --study-name, base or residual, or any --storage) replaced
    the first one's outputs; agents.tune retrained the first study's trial directories (named by
    their number in a study) over its models. Found by a black-box review (2026-12-19)."""
    import hashlib

    from agents import tune as ppo_tune

    out = tmp_path / "ppo"
    assert ppo_tune.main(["--smoke", "--n-trials", "1", "--out", str(out)]) == 0
    model = out / "trials" / "0000" / "model.zip"
    digest = hashlib.md5(model.read_bytes()).hexdigest()
    for other in (["--residual", "torque"], ["--study-name", "other"]):
        with pytest.raises(SystemExit, match="holds the outputs of study 'ppo-dobc-tuned-setpoint'"):
            ppo_tune.main(["--smoke", "--n-trials", "1", "--out", str(out), *other])
    assert hashlib.md5(model.read_bytes()).hexdigest() == digest
    gains = tmp_path / "gains"
    assert tune.main(["--smoke", "--no-progress", "--n-trials", "1", "--out", str(gains)]) == 0
    before = (gains / "dobc.json").read_bytes()
    url = f"sqlite:///{tmp_path / 'shared.db'}"
    for other in (["--study-name", "other"], ["--storage", url]):
        with pytest.raises(SystemExit, match="holds the outputs of study 'dobc-gains'"):
            tune.main(["--smoke", "--no-progress", "--n-trials", "1", "--out", str(gains), *other])
    assert (gains / "dobc.json").read_bytes() == before
    assert tune.main(["--smoke", "--no-progress", "--n-trials", "1", "--out", str(gains)]) == 0  # its own study


def test_a_users_files_are_kept_with_a_storage_url_too(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "trials.csv").write_text("the user's")
    url = f"sqlite:///{tmp_path / 'shared.db'}"
    with pytest.raises(SystemExit, match="holds no study .* but holds trials.csv"):
        tune.main(["--smoke", "--no-progress", "--n-trials", "1", "--out", str(out), "--storage", url])
    assert (out / "trials.csv").read_text() == "the user's"


def test_plot_only_never_creates_a_study(tmp_path):
    url = f"sqlite:///{tmp_path / 'shared.db'}"
    out = tmp_path / "run"
    assert tune.main(["--smoke", "--no-progress", "--n-trials", "1", "--out", str(out), "--storage", url]) == 0
    with pytest.raises(SystemExit, match="holds no study 'typo'"):
        tune.main(["--plot-only", "--storage", url, "--study-name", "typo", "--out", str(tmp_path / "plot")])
    assert [s.study_name for s in optuna.get_all_study_summaries(study_tools.open_storage(url))] == ["dobc-gains"]


def test_a_directory_of_an_earlier_version_is_taken_when_its_journal_holds_only_this_study(tmp_path):
    out = tmp_path / "run"
    assert tune.main(["--smoke", "--no-progress", "--n-trials", "1", "--out", str(out)]) == 0
    (out / study_tools.STUDY_RECORD).unlink()  # as an earlier version left it: a journal, no record
    assert tune.main(["--smoke", "--no-progress", "--n-trials", "1", "--out", str(out)]) == 0
    assert len(_study(out).trials) == 2
    (out / study_tools.STUDY_RECORD).unlink()
    with pytest.raises(SystemExit, match="holds the studies"):
        tune.main(["--smoke", "--no-progress", "--n-trials", "1", "--out", str(out), "--study-name", "b"])


def test_empty_study_names_and_smoke_zeros_are_refused(tmp_path, capsys):
    from agents import tune as ppo_tune

    for module in (tune, ppo_tune):
        with pytest.raises(SystemExit) as exc:
            module.main(["--smoke", "--study-name", "", "--out", str(tmp_path / "x")])
        assert exc.value.code == 2 and "--study-name must not be empty" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="--max-episode-steps must be positive, got 0"):
        ppo_tune.main(["--smoke", "--max-episode-steps", "0", "--out", str(tmp_path / "y")])
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_the_same_study_resumes_whatever_the_spelling_of_its_directory(tmp_path, monkeypatch):
    # Found by a review of the record (2026-12-19): the default journal was compared as the text
    # of --out, so the same command from another directory, or with a/../a, was refused.
    out = tmp_path / "run"
    assert tune.main(["--smoke", "--no-progress", "--n-trials", "1", "--out", str(out)]) == 0
    monkeypatch.chdir(tmp_path)
    assert tune.main(["--smoke", "--no-progress", "--n-trials", "1", "--out", "run"]) == 0
    assert tune.main(["--smoke", "--no-progress", "--n-trials", "1", "--out", "run/../run/"]) == 0
    assert len(_study(out).trials) == 3


def test_a_command_that_fails_before_its_study_opens_leaves_no_record(tmp_path):
    out = tmp_path / "run"
    good = f"sqlite:///{tmp_path / 'shared.db'}"
    with pytest.raises(SystemExit, match="cannot open the study storage"):
        tune.main(["--smoke", "--no-progress", "--n-trials", "1", "--out", str(out),
                   "--storage", f"sqlite:///{tmp_path / 'no' / 'dir' / 'x.db'}"])  # fmt: skip
    assert not (out / study_tools.STUDY_RECORD).exists()
    assert tune.main(["--smoke", "--no-progress", "--n-trials", "1", "--out", str(out), "--storage", good]) == 0
    plot = tmp_path / "plot"
    with pytest.raises(SystemExit, match="holds no study 'typo'"):
        tune.main(["--smoke", "--plot-only", "--storage", good, "--study-name", "typo", "--out", str(plot)])
    assert tune.main(["--smoke", "--plot-only", "--storage", good, "--out", str(plot)]) == 0  # the real one: plotted
    assert (plot / "trials.csv").is_file()
