"""RL Zoo (rl_zoo3) trains on the registered ids with the project's hyperparameter file, as its
users run it: `python -m rl_zoo3.train --algo ppo --env ID --gym-packages uav_payload_env
--conf-file agents/zoo/ppo.yml`, here for a few hundred steps."""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

import uav_payload_env

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "agents" / "zoo" / "ppo.yml"


def test_the_hyperparameter_file_covers_every_registered_id():
    yaml = pytest.importorskip("yaml")
    entries = yaml.safe_load(CONF.read_text())
    assert set(uav_payload_env.ENV_IDS) <= set(entries)
    for env_id in uav_payload_env.ENV_IDS:
        assert entries[env_id]["env_kwargs"] == {"action_mode": "attitude", "reward": "bounded"}
        assert entries[env_id]["env_wrapper"] == ["uav_payload_env.wrappers.AgentView"]


def test_rl_zoo_trains_on_a_registered_id(tmp_path):
    # Not imported here: rl_zoo3 patches gymnasium's TimeLimit when it is imported (its gym_patches),
    # which would change the infos every later test of this process sees.
    if importlib.util.find_spec("rl_zoo3") is None:
        pytest.skip("rl_zoo3 is not installed (the zoo extra)")
    result = subprocess.run(
        [
            sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "UAVPayloadHover-v0",
            "--gym-packages", "uav_payload_env", "--conf-file", str(CONF), "-n", "512", "--seed", "0",
            "--log-folder", str(tmp_path / "logs"), "--eval-freq", "-1", "--n-eval-envs", "1",
            "--hyperparams", "n_envs:2", "n_steps:128", "batch_size:64", "n_epochs:1",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=600,
        env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)},
    )  # fmt: skip
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-3000:]
    models = list((tmp_path / "logs" / "ppo").glob("UAVPayloadHover-v0_*/UAVPayloadHover-v0.zip"))
    assert models, list((tmp_path / "logs").rglob("*"))
    assert list((tmp_path / "logs" / "ppo").glob("UAVPayloadHover-v0_*/UAVPayloadHover-v0/vecnormalize.pkl"))
