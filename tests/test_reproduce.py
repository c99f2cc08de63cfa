import csv
import json

import pytest

from baselines import reproduce_paper


def test_reproduction_script_on_a_short_mission(tmp_path):
    out = tmp_path / "paper"
    assert reproduce_paper.main(["--out", str(out), "--duration", "2.0"]) == 0
    with (out / "metrics.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["condition"] for r in rows] == ["Reference", "Observed", "change_percent"]
    ref, obs, change = rows
    for key in ("IAE", "ISE", "ITAE"):
        assert float(ref[key]) > 0 and float(obs[key]) > 0
        expected = 100 * (float(obs[key]) - float(ref[key])) / float(ref[key])
        assert float(change[key]) == pytest.approx(expected, rel=1e-4, abs=1e-3)
    with (out / "eigenvalues.csv").open() as fh:
        eig = list(csv.DictReader(fh))
    assert len(eig) == 6
    assert sum(abs(float(e["computed_real"]) + 4.6204) < 1e-3 for e in eig) == 1
    run = json.loads((out / "run.json").read_text())
    assert run["sim_dt"] == 0.002 and run["params"]["m"] == 2.0
    assert run["duration"] == pytest.approx(2.0)
    assert run["status"] == {"Reference": "completed", "Observed": "completed"}
    assert len(run["observer_L"]) == 6
    for name in ("fig2_positions.png", "fig3_disturbances.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


def test_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "paper"
    assert reproduce_paper.main(["--out", str(out), "--duration", "0.1"]) == 0
    before = (out / "metrics.csv").read_bytes()
    with pytest.raises(SystemExit) as exc:
        reproduce_paper.main(["--out", str(out), "--duration", "0.2"])
    assert exc.value.code == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (out / "metrics.csv").read_bytes() == before
    assert reproduce_paper.main(["--out", str(out), "--duration", "0.2", "--overwrite"]) == 0


@pytest.mark.parametrize(
    "args",
    [
        ["--duration", "-1"],
        ["--sim-dt", "0"],
        ["--ctrl-dt", "0.003"],
        ["--bogus"],
        ["--duration", "1e9"],
        ["--sim-dt", "1e-9", "--ctrl-dt", "1e-9"],
    ],
)
def test_bad_arguments_exit_with_usage(tmp_path, args, capsys):
    with pytest.raises(SystemExit) as exc:
        reproduce_paper.main(["--out", str(tmp_path / "x"), *args])
    assert exc.value.code == 2
    assert "usage" in capsys.readouterr().err
