"""train.py and benchmark.py end to end, on tiny configurations."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import benchmark
import train

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "smoke"
    assert train.main(["--smoke", "--out", str(out), "--no-progress"]) == 0
    return out


def test_smoke_run_writes_every_artefact(smoke_run):
    for name in (
        "model.zip",
        "vecnormalize.npz",
        "best_model.zip",
        "best_vecnormalize.npz",
        "config.json",
        "eval.csv",
        "learning_curve.png",
        "checkpoints/state.json",
    ):
        assert (smoke_run / name).is_file(), name
    config = json.loads((smoke_run / "config.json").read_text())
    assert config["args"]["base"] == "dobc" and config["seeds"]["evaluation"][0] == train.EVAL_SEED_BASE
    assert set(config["versions"]) >= {"torch", "stable_baselines3", "numpy"}
    with (smoke_run / "eval.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert int(rows[0]["timesteps"]) == 0 and int(rows[-1]["timesteps"]) >= 512
    assert all(np.isfinite(float(r["iae"])) for r in rows)


def test_smoke_run_is_warm_started_and_records_it(smoke_run):
    config = json.loads((smoke_run / "config.json").read_text())
    assert config["algo"] == "ppo" and config["args"]["warm_start"] == "pd"
    record = config["warm_start"]
    assert record["samples"] == 256 and record["mse_last_epoch"] < record["mse_first_epoch"]
    assert record["prior"] == {"kp": 1.5, "kd": 1.5} and np.isfinite(record["prior_alone"]["iae"])


def _policy_parameters(run_dir):
    from stable_baselines3 import PPO

    model = PPO.load(run_dir / "model.zip", device="cpu")
    return {k: v.numpy() for k, v in model.policy.state_dict().items()}


def test_same_command_and_seed_give_the_same_model(smoke_run, tmp_path):
    """Reproducibility: torch single-threaded, every stream seeded; another seed gives another model."""
    again, other = tmp_path / "again", tmp_path / "other"
    assert train.main(["--smoke", "--out", str(again), "--no-progress"]) == 0
    assert train.main(["--smoke", "--out", str(other), "--no-progress", "--seed", "1"]) == 0
    first, second, third = (_policy_parameters(d) for d in (smoke_run, again, other))
    for key in first:
        np.testing.assert_array_equal(first[key], second[key], err_msg=key)
    assert any(not np.array_equal(first[k], third[k]) for k in first)


@pytest.mark.parametrize("algo", ["sac"])
def test_other_algorithm_smoke_run(tmp_path, algo):
    out = tmp_path / algo
    assert train.main(["--smoke", "--algo", algo, "--out", str(out), "--no-progress"]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["args"]["warm_start"] == "none" and "warm_start" not in config
    assert (out / "model.zip").is_file()


def test_refuses_to_overwrite_and_resumes(smoke_run, tmp_path):
    with pytest.raises(SystemExit) as exc:
        train.main(["--smoke", "--out", str(smoke_run), "--no-progress"])
    assert exc.value.code == 2
    before = json.loads((smoke_run / "checkpoints" / "state.json").read_text())["timesteps"]
    assert train.main(["--smoke", "--out", str(smoke_run), "--no-progress", "--resume", "--timesteps", "1024"]) == 0
    after = json.loads((smoke_run / "checkpoints" / "state.json").read_text())["timesteps"]
    assert after > before


def test_saved_model_acts_identically_after_loading(smoke_run):
    import gymnasium as gym

    from agents.policies import load_trained_policy

    spec = load_trained_policy(smoke_run, best=False)
    again = load_trained_policy(smoke_run, best=False)
    obs = np.random.default_rng(0).normal(size=(16, spec.act.mean.shape[0])).astype(np.float32)
    np.testing.assert_array_equal(spec.act(obs), again.act(obs))
    from stable_baselines3 import PPO

    trusted = PPO.load(smoke_run / "model.zip", device="cpu")  # SB3's own loader (the file is ours)
    normalized = np.clip((obs - spec.act.mean) / spec.act.std, -spec.act.clip, spec.act.clip)
    np.testing.assert_array_equal(trusted.predict(normalized, deterministic=True)[0], spec.act(obs))
    assert isinstance(spec.act.model.observation_space, gym.spaces.Box)


@pytest.mark.parametrize(
    "args",
    [
        ["--timesteps", "0"],
        ["--seed", "-1"],
        ["--env", "Nope-v0"],
        ["--residual-scale", "2"],
        ["--net-arch", "a,b"],
        ["--prior-kp", "nan"],
        ["--bc-steps", "0"],
        ["--critic-warmup", "-1"],
        ["--warm-start", "pd", "--algo", "sac"],
        ["--warm-start", "pd", "--base", "none"],
    ],
)
def test_train_rejects_bad_arguments(tmp_path, args, capsys):
    with pytest.raises(SystemExit) as exc:
        train.main(["--out", str(tmp_path / "r"), *args])
    assert exc.value.code == 2
    assert "usage" in capsys.readouterr().err


def test_benchmark_tables_are_recomputed_from_the_episode_file(smoke_run, tmp_path):
    out = tmp_path / "bench"
    argv = ["--out", str(out), "--episodes", "3", "--max-episode-steps", "40", "--scenarios", "paper,gusts"]
    argv += ["--residual-dobc", str(smoke_run), "--residual-reference", ""]
    assert benchmark.main(argv) == 0
    with (out / "episodes.csv").open() as fh:
        lines = fh.read().splitlines()
    assert lines[0].startswith("# fingerprint ")
    episodes = list(csv.DictReader(lines[1:]))
    assert len(episodes) == 2 * 3 * 3  # scenarios x policies x episodes
    with (out / "summary.csv").open() as fh:
        summary = list(csv.DictReader(fh))
    assert {r["policy"] for r in summary} == {"Reference", "DOBC", "Residual-DOBC"}
    for row in summary:
        block = [e for e in episodes if e["scenario"] == row["scenario"] and e["policy"] == row["policy"]]
        for key in ("iae", "ise", "itae", "failed"):
            values = np.array([float(e[key]) for e in block])
            assert float(row[f"{key}_mean"]) == pytest.approx(values.mean(), rel=1e-5)
            assert float(row[f"{key}_ci95"]) == pytest.approx(benchmark.ci95(values), rel=1e-5, abs=1e-12)
        dobc = next(r for r in summary if r["scenario"] == row["scenario"] and r["policy"] == "DOBC")
        expected = 100 * (float(row["iae_mean"]) - float(dobc["iae_mean"])) / float(dobc["iae_mean"])
        # Means are written with 6 significant digits: the percentage is good to ~1e-4 (absolute).
        assert float(row["iae_vs_dobc_pct"]) == pytest.approx(expected, rel=1e-4, abs=2e-4)
    # Same seeds for every policy.
    seeds = {
        p: [e["seed"] for e in episodes if e["policy"] == p and e["scenario"] == "paper"] for p in ("DOBC", "Reference")
    }
    assert seeds["DOBC"] == seeds["Reference"]
    assert min(int(s) for s in seeds["DOBC"]) >= benchmark.BENCH_SEED_BASE
    for name in ("summary.md", "metrics_paper.png", "trajectory_gusts.png", "run.json"):
        assert (out / name).is_file()
    # Restart with the same arguments reuses the finished blocks; another configuration is refused.
    stamp = (out / "episodes.csv").read_text()
    assert benchmark.main(argv + ["--no-plots"]) == 0
    assert (out / "episodes.csv").read_text() == stamp
    with pytest.raises(SystemExit):
        benchmark.main([*argv[:4], "5", *argv[5:]])


def test_killed_training_resumes_from_its_checkpoint(tmp_path):
    """SIGKILL a real train.py process after its first checkpoint; --resume finishes the run."""
    out = tmp_path / "killed"
    cmd = [sys.executable, str(ROOT / "train.py"), "--out", str(out), "--no-progress", "--n-envs", "2",
           "--n-steps", "64", "--batch-size", "64", "--eval-episodes", "2", "--max-episode-steps", "100",
           "--checkpoint-freq", "128", "--eval-freq", "100000", "--timesteps", "100000",
           "--bc-steps", "512", "--critic-warmup", "256"]  # fmt: skip
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT, env={**os.environ, "MPLBACKEND": "Agg"}
    )
    state = out / "checkpoints" / "state.json"
    deadline = time.time() + 120
    while not state.exists() and time.time() < deadline:
        time.sleep(0.2)
    assert state.exists(), "no checkpoint within 120 s"
    time.sleep(float(np.random.default_rng().uniform(0.0, 1.5)))  # a random moment after it
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    saved = json.loads(state.read_text())
    assert (out / "checkpoints" / saved["model"]).is_file()
    resume = cmd[:2] + ["--out", str(out), "--no-progress", "--resume", "--timesteps", str(saved["timesteps"] + 256),
                        "--n-envs", "2", "--n-steps", "64", "--batch-size", "64", "--eval-episodes", "2",
                        "--max-episode-steps", "100", "--checkpoint-freq", "128", "--eval-freq", "100000",
                        "--bc-steps", "512", "--critic-warmup", "256"]  # fmt: skip
    result = subprocess.run(
        resume, capture_output=True, text=True, cwd=ROOT, timeout=300, env={**os.environ, "MPLBACKEND": "Agg"}
    )
    assert result.returncode == 0, result.stderr[-2000:]
    from agents.policies import load_trained_policy

    spec = load_trained_policy(out, best=False)
    assert np.all(np.isfinite(spec.act(np.zeros((1, spec.act.mean.shape[0]), np.float32))))
    assert json.loads(state.read_text())["timesteps"] >= saved["timesteps"] + 256


@pytest.mark.parametrize(
    "args",
    [["--episodes", "1"], ["--scenarios", "moon"], ["--max-episode-steps", "1"], ["--residual-dobc", "/nonexistent"]],
)
def test_benchmark_rejects_bad_arguments(tmp_path, args, capsys):
    with pytest.raises(SystemExit) as exc:
        benchmark.main(["--out", str(tmp_path / "b"), "--residual-reference", "", *args])
    assert exc.value.code == 2
    assert "usage" in capsys.readouterr().err


@pytest.mark.parametrize("script", ["train.py", "benchmark.py"])
def test_help_documents_every_option(script):
    result = subprocess.run([sys.executable, str(ROOT / script), "--help"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0
    parser = (train if script == "train.py" else benchmark).build_parser()
    for action in parser._actions:
        for flag in action.option_strings:
            assert flag in result.stdout
        assert action.help, f"{action.dest} has no help text"


@pytest.mark.slow
def test_speed_benchmark_writes_its_json(tmp_path):
    out = tmp_path / "bench.json"
    result = subprocess.run(
        [sys.executable, "-m", "uav_payload_env.bench", "--quick", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    data = json.loads(out.read_text())
    assert data["rk5"]["compiled_steps_per_s"] > 0 and data["ppo"]["ppo_steps_per_s_trivial_env"] > 0
