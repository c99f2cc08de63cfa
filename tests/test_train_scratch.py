"""train.py for a policy without a controller (--base none): the training task (a mixture of
registered ids), the environment options it records, the agent's view, and the loader and
benchmark reading them back."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _train(tmp_path, *options, name="run"):
    out = tmp_path / name
    result = subprocess.run(
        [sys.executable, "train.py", "--base", "none", "--smoke", "--no-progress", "--out", str(out), *options],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    return out, result


@pytest.mark.parametrize(
    "options, message",
    [
        (["--base", "dobc", "--action-mode", "rates"], "--action-mode is for a policy without a controller"),
        (["--base", "dobc-tuned", "--agent-view", "rotation"], "--agent-view is for a policy without a controller"),
        (["--agent-view", "gravity"], "unknown agent-view extras ['gravity']"),
        (["--action-history", "40"], "--action-history must be in [0, 32], got 40"),
        (["--env", "no-such-task"], "neither a registered id nor a mixture"),
        (
            ["--eval-episodes", "2", "--timesteps", "1000"],
            "--eval-episodes 2 is fewer than the 3 parts of --env all-tasks",
        ),
    ],
)
def test_options_that_do_not_fit_are_refused(tmp_path, options, message, capsys):
    from agents.train import main

    with pytest.raises(SystemExit) as exc:
        main(["--out", str(tmp_path / "x"), "--base", "none", *options])
    assert exc.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_a_mixture_run_records_its_options_and_loads_with_its_view(tmp_path):
    out, result = _train(tmp_path, "--action-mode", "inputs", "--reward", "tracking", "--action-history", "2")
    assert result.returncode == 0, result.stderr[-2000:]
    record = json.loads((out / "config.json").read_text())
    assert record["args"]["env"] == "all-tasks"
    assert record["env_options"] == {}  # the environment's defaults are not written
    assert record["agent_view"] == {"extras": ["rotation", "body_rates"], "history": 2}
    assert record["hyperparameters"]["n_envs"] == 3  # one row of each part in a smoke run

    from agents.evaluation import run_block
    from agents.policies import load_trained_policy

    spec = load_trained_policy(out)
    assert spec.view == {"extras": ["rotation", "body_rates"], "history": 2} and spec.base is None
    episodes, _ = run_block("hover", spec, seeds=[2_000_000, 2_000_001], max_steps=30)
    assert len(episodes) == 2 and all(e["length"] <= 30 for e in episodes)
