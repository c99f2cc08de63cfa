"""The speed benchmark (`python -m uav_payload_env.bench`) runs and writes its JSON."""

import json
import subprocess
import sys

import pytest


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
