"""The poisoned-model probe through `train.py --resume`: a checkpoint whose every serialized item is
an `os.system` payload resumes without running any of them."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from test_untrusted_files import _entries, _serialized_keys, _serialized_payload, _zip

ROOT = Path(__file__).resolve().parents[1]


def _train(*args):
    command = [sys.executable, str(ROOT / "train.py"), "--base", "dobc", "--smoke", "--no-progress", *args]
    return subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_resume_from_a_poisoned_checkpoint_never_runs_its_payload(tmp_path):
    out = tmp_path / "run"
    assert _train("--out", str(out)).returncode == 0
    checkpoint = out / "checkpoints" / json.loads((out / "checkpoints" / "state.json").read_text())["model"]
    entries = _entries(checkpoint)
    data = json.loads(entries["data"])
    keys = _serialized_keys(checkpoint)
    assert {"ep_info_buffer", "ep_success_buffer"} <= set(keys)
    for key in keys:
        data[key] = _serialized_payload(tmp_path / f"pwned-{key}")
    checkpoint.write_bytes(_zip({**entries, "data": json.dumps(data).encode()}))
    (out / "result.json").unlink()  # the run is no longer complete: --resume loads the checkpoint
    resumed = _train("--out", str(out), "--resume")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert "wrote" in resumed.stdout
    assert sorted(p.name for p in tmp_path.glob("pwned-*")) == []
