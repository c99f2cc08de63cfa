"""agents.tune (PPO hyperparameter search), the 64-seed model selection and interface round trips."""

import csv
import json
import re

import numpy as np
import pytest

from agents import train, tune
from agents.evaluation import evaluate_episodes
from agents.policies import load_trained_policy
from agents.vec_env import make_sb3_vec_env
from uav_payload_env.scenarios import EVAL_SEED_BASE


def _trials(out):
    with (out / "trials.csv").open() as fh:
        return list(csv.DictReader(fh))


def test_tuning_smoke_run_resumes_its_study(tmp_path):
    out = tmp_path / "tune"
    assert tune.main(["--smoke", "--n-trials", "2", "--out", str(out)]) == 0
    first = _trials(out)
    assert [int(r["number"]) for r in first] == [0, 1]
    # Trial 0 is train.py's defaults (PPOConfig), so the study never reports less than them.
    assert float(first[0]["learning_rate"]) == tune.DEFAULTS["learning_rate"]
    assert (out / "trials" / "0000" / "eval.csv").is_file()
    assert tune.main(["--smoke", "--n-trials", "1", "--out", str(out)]) == 0
    again = _trials(out)
    assert [int(r["number"]) for r in again] == [0, 1, 2]
    assert again[:2] == first  # the same study, continued: earlier trials untouched
    best = json.loads((out / "best.json").read_text())
    assert best["trial"] in (0, 1, 2) and "python train.py" in best["retrain"]
    assert "--env UAVPayloadRandomized-v0" in best["retrain"]  # the task of the study, not the default's
    assert np.isfinite(best["value_iae_over_baseline"])
    # Another fixed setting is refused, naming it, instead of mixing two studies.
    with pytest.raises(SystemExit, match="residual"):
        tune.main(["--smoke", "--n-trials", "1", "--out", str(out), "--residual", "torque",
                   "--study-name", "ppo-dobc-tuned-setpoint"])  # fmt: skip


def test_search_space_maps_to_train_options():
    params = dict(tune.DEFAULTS)
    argv = tune.train_options(params)
    parsed = train.build_parser().parse_args([*argv, "--out", "x"])
    for name, value in params.items():
        assert getattr(parsed, name) == value
    config = train.algo_config(parsed)
    assert config.learning_rate == params["learning_rate"] and config.gae_lambda == params["gae_lambda"]


def test_default_model_selection_uses_64_fixed_seeds():
    parsed = train.build_parser().parse_args(["--out", "x"])
    assert parsed.eval_episodes == 64 and parsed.warm_start is None
    train.check_args(train.build_parser(), parsed)
    assert parsed.warm_start == "none"  # the residual learns from zero by default


@pytest.fixture(scope="module")
def setpoint_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "setpoint"
    argv = ["--smoke", "--base", "dobc-tuned", "--residual", "setpoint", "--action-repeat", "2",
            "--obs-extras", "dhat-rate", "--out", str(out), "--no-progress"]  # fmt: skip
    assert train.main(argv) == 0
    return out


def test_a_residual_starts_at_exactly_zero(setpoint_run):
    """Step 0's policy is the baseline alone: the same metrics as the baseline's evaluation."""
    rows = list(csv.DictReader((setpoint_run / "eval.csv").open()))
    record = json.loads((setpoint_run / "config.json").read_text())
    assert record["residual"] == {"residual_scale": 0.1, "include_d_hat": True, "include_base_action": False,
                                  "residual": "setpoint", "setpoint_scale": 0.1, "action_repeat": 2,
                                  "include_d_hat_rate": True}  # fmt: skip
    spec = load_trained_policy(setpoint_run)
    venv = make_sb3_vec_env("UAVPayloadRandomized-v0", 2, base=spec.base, env_kwargs={"max_episode_steps": 100},
                            **spec.residual)  # fmt: skip
    zero = evaluate_episodes(venv, None, [EVAL_SEED_BASE, EVAL_SEED_BASE + 1])
    assert float(rows[0]["iae"]) == pytest.approx(np.mean([e["iae"] for e in zero]), rel=1e-12)


def test_64_seed_evaluation_is_deterministic(setpoint_run):
    spec = load_trained_policy(setpoint_run)
    seeds = [EVAL_SEED_BASE + i for i in range(64)]
    results = []
    for _ in range(2):
        venv = make_sb3_vec_env("UAVPayloadRandomized-v0", 64, base=spec.base,
                                env_kwargs={"max_episode_steps": 60}, **spec.residual)  # fmt: skip
        results.append(evaluate_episodes(venv, spec.act, seeds))
    assert results[0] == results[1]
    assert len({round(e["iae"], 12) for e in results[0]}) == 64  # 64 different episodes


@pytest.mark.parametrize(
    "args, message",
    [
        (["--action-repeat", "0"], "--action-repeat must be positive"),
        (["--action-repeat", "101"], "--action-repeat must be at most 100"),
        (["--setpoint-scale", "-0.1"], "--setpoint-scale must be positive"),
        (["--setpoint-scale", "nan"], "--setpoint-scale must be finite"),
        (["--base", "none", "--residual", "setpoint"], "--residual setpoint needs a baseline"),
        (["--warm-start", "pd", "--residual", "accel"], "--warm-start pd needs"),
        (["--gae-lambda", "1.5"], "--gae-lambda must be in (0, 1]"),
        (["--algo", "sac", "--n-epochs", "3"], "are PPO options"),
        (["--termination-penalty", "-1"], "--termination-penalty must be in"),
    ],
)
def test_bad_interface_options_are_refused_by_name(tmp_path, args, message, capsys):
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as exc:
        train.main([*args, "--out", str(out)])
    assert exc.value.code == 2 and message in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize(
    "residual, message",
    [
        ({"residual": "gains"}, "residual.residual must be one of"),
        ({"residual": "setpoint", "setpoint_scale": -1}, "residual.setpoint_scale must be a number in (0, 10]"),
        ({"action_repeat": 0}, "residual.action_repeat must be an integer in [1, 100]"),
        ({"action_repeat": 2.5}, "residual.action_repeat must be an integer"),
        ({"include_d_hat_rate": "yes"}, "residual.include_d_hat_rate must be a boolean"),
    ],
)
def test_bad_residual_records_are_named(setpoint_run, tmp_path, residual, message):
    import shutil

    from agents.model_io import ModelLoadError

    run = tmp_path / "edited"
    shutil.copytree(setpoint_run, run)
    record = json.loads((run / "config.json").read_text())
    record["residual"] = {**record["residual"], **residual}
    (run / "config.json").write_text(json.dumps(record))
    with pytest.raises(ModelLoadError, match=re.escape(message)):
        load_trained_policy(run)


def test_nan_residuals_are_refused_by_the_environment():
    venv = make_sb3_vec_env("UAVPayload-v0", 2, base="dobc-tuned", seed=0, residual="setpoint")
    venv.reset()
    bad = np.zeros((2, 6))
    bad[1, 3] = np.nan
    with pytest.raises(ValueError, match=r"actions must be finite; rows \[1\]"):
        venv.step(bad)


@pytest.mark.parametrize("run, base", [("residual_dobc_tuned", "dobc-tuned"), ("residual_reference_tuned", "reference-tuned"),
                                       ("ppo_scratch", None)])  # fmt: skip
def test_shipped_policies_load_and_fly(run, base):
    from pathlib import Path

    from agents.evaluation import run_block

    folder = Path(__file__).resolve().parents[1] / "agents" / "pretrained" / run
    spec = load_trained_policy(folder)
    assert spec.base == base
    if base is not None:
        assert spec.residual["residual"] == "setpoint" and spec.residual["action_repeat"] == 5
    seeds = json.loads((folder / "seeds.json").read_text()) if (folder / "seeds.json").exists() else None
    if seeds is not None:  # the shipped seed is the median of the three by the selection score
        values = sorted(r["score"] for r in seeds["median_of"])
        assert len(values) == 3 and seeds["shipped"]["score"] == values[1]
    episodes, _ = run_block("paper", spec, seeds=[2_000_000], max_steps=50)
    assert np.isfinite(episodes[0]["iae"])


def test_two_workers_share_one_study(tmp_path):
    out = tmp_path / "two"
    assert tune.main(["--smoke", "--n-trials", "3", "--n-workers", "2", "--out", str(out)]) == 0
    rows = _trials(out)
    assert sorted(int(r["number"]) for r in rows) == [0, 1, 2]  # 3 trials between the 2 processes
    assert all(r["state"] in ("COMPLETE", "PRUNED") for r in rows)


@pytest.mark.parametrize(
    "option, message",
    [
        (["--obs-extras", "bogus"], "--obs-extras"),
        (["--env", "CartPole-v1"], "CartPole-v1"),
        (["--max-episode-steps", "-1"], "--max-episode-steps"),
    ],  # fmt: skip
)
def test_a_bad_trial_option_is_refused_before_the_study_records_it(tmp_path, option, message):
    out = tmp_path / "tune"
    with pytest.raises(SystemExit, match=message):
        tune.main(["--smoke", "--n-trials", "1", "--out", str(out), *option])
    assert not out.exists()  # so the corrected command starts a fresh study
