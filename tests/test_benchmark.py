"""benchmark.py end to end on short episodes: tables from the episode file, kept and fingerprinted
results, refusals, and rankings that never put a crash above a flown mission."""

import csv
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents import benchmark
from agents.evaluation import ci95, failure_interval, summarize
from baselines.rundir import RunLock
from uav_payload_env.scenarios import BENCH_SEED_BASE

ROOT = Path(__file__).resolve().parents[1]
PRETRAINED = ROOT / "agents" / "pretrained"
RESIDUAL = PRETRAINED / "residual_dobc_tuned"
# The small runs score the shipped residual over DOBC-tuned and none of the other learned policies.
SKIP_LEARNED = ["--residual-dobc-tuned", "", "--residual-reference-tuned", "", "--scratch", ""]
BASE_ARGS = [*SKIP_LEARNED, "--episodes", "3", "--max-episode-steps", "40", "--baselines", "Reference,DOBC",
             "--residual-dobc-tuned", str(RESIDUAL)]  # fmt: skip


def _csv(path: Path) -> list[dict]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module", autouse=True)
def module_cache(tmp_path_factory):
    """The block cache of the module's shared runs: a folder of its own, never the user's home."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("XDG_CACHE_HOME", str(tmp_path_factory.mktemp("xdg")))
        yield


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    """Each test's runs cache in a folder of the test's: a block is computed, not taken from another test."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))


@pytest.fixture(scope="module")
def bench(tmp_path_factory, module_cache):
    out = tmp_path_factory.mktemp("bench") / "out"
    assert benchmark.main(["--out", str(out), "--scenarios", "paper,gusts", *BASE_ARGS]) == 0
    return out


def test_tables_are_recomputed_from_the_plain_episode_file(bench):
    episodes = _csv(bench / "episodes.csv")  # plain CSV: csv.DictReader reads it as it is
    assert len(episodes) == 2 * 3 * 3  # scenarios x policies x episodes
    summary = _csv(bench / "summary.csv")
    assert {r["policy"] for r in summary} == {"Reference", "DOBC", "Residual-DOBC-tuned"}
    for row in summary:
        block = [e for e in episodes if e["scenario"] == row["scenario"] and e["policy"] == row["policy"]]
        for key in ("iae", "ise", "itae", "failed"):
            values = np.array([float(e[key]) for e in block])
            assert float(row[f"{key}_mean"]) == pytest.approx(values.mean(), rel=1e-5)
            assert float(row[f"{key}_ci95"]) == pytest.approx(ci95(values), rel=1e-5, abs=1e-12)
        dobc = next(r for r in summary if r["scenario"] == row["scenario"] and r["policy"] == "DOBC")
        expected = 100 * (float(row["iae_mean"]) - float(dobc["iae_mean"])) / float(dobc["iae_mean"])
        # Means are written with 6 significant digits: the percentage is good to ~1e-4 (absolute).
        assert float(row["iae_vs_dobc_pct"]) == pytest.approx(expected, rel=1e-4, abs=2e-4)
    seeds = {
        p: [e["seed"] for e in episodes if e["policy"] == p and e["scenario"] == "paper"] for p in ("DOBC", "Reference")
    }
    assert seeds["DOBC"] == seeds["Reference"]  # the same episodes for every policy
    assert min(int(s) for s in seeds["DOBC"]) >= BENCH_SEED_BASE
    for name in ("summary.md", "metrics_paper.png", "trajectory_gusts.png", "run.json"):
        assert (bench / name).is_file()
    assert "fingerprint" not in (bench / "episodes.csv").read_text().splitlines()[0]
    assert json.loads((bench / "run.json").read_text())["blocks"]["paper/DOBC"]


def test_rerun_reuses_blocks_and_other_scenarios_are_kept(bench, tmp_path, capsys):
    out = tmp_path / "copy"
    shutil.copytree(bench, out)
    before = {p: p.read_bytes() for p in (out / "blocks").rglob("*.json")}
    capsys.readouterr()
    assert benchmark.main(["--out", str(out), "--scenarios", "paper", "--no-plots", *BASE_ARGS]) == 0
    printed = capsys.readouterr().out
    assert printed.count(": reused (3 episodes)") == 3 and "0 blocks computed, 3 reused" in printed
    assert {p: p.read_bytes() for p in (out / "blocks").rglob("*.json")} == before
    # The gusts blocks of the first run are still in the tables: nothing was dropped.
    assert {r["scenario"] for r in _csv(out / "episodes.csv")} == {"paper", "gusts"}
    assert {r["scenario"] for r in _csv(out / "summary.csv")} == {"paper", "gusts"}
    # A new scenario is added beside them.
    assert benchmark.main(["--out", str(out), "--scenarios", "turbulence", "--no-plots", *BASE_ARGS]) == 0
    assert {r["scenario"] for r in _csv(out / "summary.csv")} == {"paper", "gusts", "turbulence"}


def test_changed_normalization_statistics_change_the_fingerprint(tmp_path, capsys):
    """A policy's normalization statistics are part of its block's fingerprint. The residual over
    Reference-tuned is used: the shipped one over DOBC-tuned outputs zero whatever it observes."""
    out, policy = tmp_path / "out", tmp_path / "policy"
    shutil.copytree(PRETRAINED / "residual_reference_tuned", policy)
    argv = ["--out", str(out), "--scenarios", "paper", "--no-plots", *SKIP_LEARNED, "--episodes", "2",
            "--max-episode-steps", "40", "--baselines", "Reference-tuned", "--residual-reference-tuned", str(policy)]  # fmt: skip
    assert benchmark.main(argv) == 0
    label = "Residual-Reference-tuned"
    old = [r for r in _csv(out / "episodes.csv") if r["policy"] == label and r["scenario"] == "paper"]
    stats = policy / "best" / "vecnormalize.npz"
    with np.load(stats) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["obs_mean"] = arrays["obs_mean"] + 0.5
    np.savez(stats, **arrays)
    with pytest.raises(SystemExit) as exc:
        benchmark.main(argv)
    assert exc.value.code == 2
    assert f"paper/{label} (policy)" in capsys.readouterr().err
    assert benchmark.main([*argv, "--overwrite"]) == 0
    new = [r for r in _csv(out / "episodes.csv") if r["policy"] == label and r["scenario"] == "paper"]
    assert len(new) == len(old) == 2
    assert [r["iae"] for r in new] != [r["iae"] for r in old]


def test_one_episode_works_for_a_deterministic_scenario(tmp_path):
    out = tmp_path / "one"
    argv = ["--out", str(out), "--scenarios", "paper", "--episodes", "1", "--max-episode-steps", "20",
            "--baselines", "DOBC", *SKIP_LEARNED, "--no-plots"]  # fmt: skip
    assert benchmark.main(argv) == 0
    (row,) = _csv(out / "summary.csv")
    assert row["episodes"] == "1" and row["iae_ci95"] == "nan"
    (line,) = [li for li in (out / "summary.md").read_text().splitlines() if "| DOBC |" in li]
    assert "+-" not in line.split("|")[3]  # the mean alone: no interval from one episode


@pytest.mark.parametrize(
    "args, message",
    [
        (["--episodes", "0"], "--episodes must be >= 1"),
        (["--scenarios", "moon"], "unknown scenarios"),
        (["--baselines", "PID"], "unknown baselines"),
        (["--max-episode-steps", "1"], "--max-episode-steps must be >= 2"),
        (["--residual-dobc-tuned", "/nonexistent"], "/nonexistent"),
    ],
)
def test_benchmark_rejects_bad_arguments(tmp_path, args, message, capsys):
    with pytest.raises(SystemExit) as exc:
        benchmark.main(["--out", str(tmp_path / "b"), *SKIP_LEARNED, *args])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "usage" in err and message in err


def test_unusable_out_is_refused_before_any_work(tmp_path, capsys):
    path = tmp_path / "file"
    path.write_text("x")
    for out, message in ((path, "is not a directory"), (path / "below", "--out")):
        with pytest.raises(SystemExit) as exc:
            benchmark.main(["--out", str(out), *SKIP_LEARNED])
        assert exc.value.code == 2 and message in capsys.readouterr().err
    busy = tmp_path / "busy"
    with RunLock(busy, "benchmark output"), pytest.raises(SystemExit):
        benchmark.main(["--out", str(busy), *SKIP_LEARNED])
    assert "is being written by another process" in capsys.readouterr().err
    assert not (busy / "blocks").exists()


def test_files_it_would_replace_in_a_directory_that_is_not_a_benchmark_output_are_kept(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    for name in ("run.json", "metrics_paper.png", "trajectory_paper.png"):
        (out / name).write_text(f"the user's {name}")
    with pytest.raises(SystemExit) as exc:
        benchmark.main(["--out", str(out), "--scenarios", "paper", *BASE_ARGS])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "is not a benchmark output directory" in err and "metrics_paper.png" in err
    for name in ("run.json", "metrics_paper.png", "trajectory_paper.png"):
        assert (out / name).read_text() == f"the user's {name}"
    assert not (out / "blocks").exists()


@pytest.mark.parametrize(
    "option, run, base",
    [("--scratch", RESIDUAL, "dobc-tuned"), ("--residual-reference-tuned", RESIDUAL, "dobc-tuned"),
     ("--residual-dobc-tuned", PRETRAINED / "residual_reference_tuned", "reference-tuned"),
     ("--residual-dobc-tuned", PRETRAINED / "ppo_scratch", "none")],
)  # fmt: skip
def test_a_run_given_to_the_option_of_another_base_is_refused(tmp_path, option, run, base, capsys):
    argv = ["--out", str(tmp_path / "b"), *SKIP_LEARNED, option, str(run)]
    with pytest.raises(SystemExit) as exc:
        benchmark.main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and f"{option} {run}: that run's base is {base}," in err
    assert not (tmp_path / "b").exists()


def test_an_empty_out_is_an_argument_error(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        benchmark.main(["--out", "", *SKIP_LEARNED])
    assert exc.value.code == 2 and "--out: must be a directory path" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_blocks_that_cannot_be_written_are_refused_before_any_episode(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "blocks").write_text("a file where the folder should be")
    with pytest.raises(SystemExit) as exc:
        benchmark.main(["--out", str(out), "--scenarios", "paper", *BASE_ARGS])
    assert exc.value.code == 2 and "cannot create" in capsys.readouterr().err


def test_leftover_temporary_files_in_blocks_are_removed(bench, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(bench, out)
    stale = out / "blocks" / "paper" / ".Reference.json.abc.tmp"
    stale.write_text("half a block")
    assert benchmark.main(["--out", str(out), "--scenarios", "paper", "--no-plots", *BASE_ARGS]) == 0
    assert not stale.exists()


def test_a_policy_read_while_its_run_writes_it_is_one_consistent_pair(tmp_path):
    """A thread keeps replacing best/ (model and statistics as one unit) with one of two pairs;
    every load gets a model and statistics of the same pair, and the digest of those bytes."""
    import threading

    from agents.policies import load_trained_policy
    from baselines.rundir import write_unit

    pairs = {}
    for tag, folder in (("a", "residual_dobc_tuned"), ("b", "residual_reference_tuned")):
        src = PRETRAINED / folder / "best"
        pairs[tag] = ((src / "model.zip").read_bytes(), (src / "vecnormalize.npz").read_bytes())
    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(RESIDUAL / "config.json", run / "config.json")

    def unit(tag):
        def write(folder):
            (folder / "model.zip").write_bytes(pairs[tag][0])
            (folder / "vecnormalize.npz").write_bytes(pairs[tag][1])

        return write

    write_unit(run / "best", unit("a"))
    expected = {}
    for tag in pairs:
        write_unit(run / "best", unit(tag))
        spec = load_trained_policy(run)
        expected[tag] = (spec.act.mean.tobytes(), spec.digest)
    stop = threading.Event()

    def writer():
        i = 0
        while not stop.is_set():
            write_unit(run / "best", unit("ab"[i % 2]))
            i += 1

    thread = threading.Thread(target=writer)
    thread.start()
    try:
        seen = set()
        for _ in range(12):
            try:
                spec = load_trained_policy(run)
            except Exception as exc:  # a read that never got a stable set says so; it never mixes
                assert "changed while it was read" in str(exc) or "does not exist" in str(exc)
                continue
            pair = (spec.act.mean.tobytes(), spec.digest)
            assert pair in expected.values()
            seen.add(pair)
    finally:
        stop.set()
        thread.join()
    assert seen


def test_a_crash_never_ranks_above_a_flown_mission():
    # Policy "crashes" fails early with a small IAE; "flies" completes with a larger one.
    rows = []
    for i in range(4):
        rows.append({"scenario": "paper", "policy": "flies", "iae": 2.0, "iae_mission": 2.0, "failed": 0.0})
        rows.append({"scenario": "paper", "policy": "crashes", "iae": 0.5, "iae_mission": 9.0, "failed": float(i == 0)})
    ranks = {e["policy"]: e["rank"] for e in summarize(rows)}
    assert ranks == {"flies": 1, "crashes": 2}
    lo, hi = failure_interval(0, 20)
    assert lo == 0.0 and 0 < hi < 0.2  # the Wilson interval never goes below zero
    lo, hi = failure_interval(20, 20)
    assert hi == 1.0 and lo > 0.8
    # An unknown (NaN) mission IAE ranks after every known one with the same failure rate.
    rows = [{"scenario": "s", "policy": p, "iae": v, "iae_mission": v, "failed": 0.0}
            for p, v in (("unknown", float("nan")), ("good", 4.0), ("worse", 5.0))]  # fmt: skip
    assert [e["policy"] for e in sorted(summarize(rows), key=lambda e: e["rank"])] == ["good", "worse", "unknown"]


def test_the_readme_example_runs_from_any_directory(tmp_path):
    code = (
        "import numpy as np\n"
        "from agents.evaluation import run_block\n"
        "from agents.policies import PolicySpec\n"
        "spec = PolicySpec(name='mine', base='dobc', act=lambda obs: np.zeros((obs.shape[0], 4), np.float32))\n"
        "episodes, _ = run_block('paper', spec, seeds=[2_000_000, 2_000_001], max_steps=20)\n"
        "print(len(episodes), np.isfinite(episodes[0]['iae']))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=300,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.split() == ["2", "True"]


def test_help_documents_every_option():
    result = subprocess.run([sys.executable, str(ROOT / "benchmark.py"), "--help"], capture_output=True, text=True,
                            timeout=60)  # fmt: skip
    assert result.returncode == 0
    text = " ".join(result.stdout.split())  # one default per option, none of them "None"
    assert (
        "(default: None)" not in text
        and "(default: False)" not in text
        and not re.search(r"\(default: [^()]*\) \(default:", text)
    )
    for action in benchmark.build_parser()._actions:
        for flag in action.option_strings:
            assert flag in result.stdout
        assert action.help, f"{action.dest} has no help text"
    assert "--summary" in text and "computing nothing" in text


def test_a_learned_policys_episode_does_not_depend_on_how_many_run_beside_it():
    """The same seed gives the same episode, bit for bit, in a block of 1, 2 or 20 episodes (the
    forward pass of a few rows took other code paths: 1.7748 against 1.9251 for one episode's IAE)."""
    from agents.evaluation import run_block
    from agents.policies import load_trained_policy
    from uav_payload_env.scenarios import BENCH_SEED_BASE

    spec = load_trained_policy(RESIDUAL)
    seeds = [BENCH_SEED_BASE + i for i in range(20)]
    many = run_block("training_distribution", spec, seeds, max_steps=300)[0]
    for k in (1, 2):
        assert run_block("training_distribution", spec, seeds[:k], max_steps=300)[0] == many[:k]


BAD_BLOCKS = {
    "deep": b"[" * 100_000 + b"]" * 100_000,
    "digits": b"1" * 5000,
    "binary": b"\xff\xfe\x00",
    "episodes not a list": json.dumps({"fingerprint": "x", "components": {}, "episodes": 3}).encode(),
    "a metric missing": None,  # the stored block with one record's iae removed
    "a metric a string": None,  # ... with one record's iae a string
    "components a list": json.dumps({"fingerprint": "x", "components": [], "episodes": []}).encode(),
}


@pytest.mark.parametrize("case", sorted(BAD_BLOCKS))
def test_a_block_file_that_is_not_a_block_is_recomputed_with_overwrite(bench, tmp_path, case, capsys):
    out = tmp_path / "copy"
    shutil.copytree(bench, out)
    block = out / "blocks" / "paper" / "DOBC.json"
    content = BAD_BLOCKS[case]
    if content is None:
        data = json.loads(block.read_text())
        if case == "a metric missing":
            del data["episodes"][1]["iae"]
        else:
            data["episodes"][1]["iae"] = "lots"
        content = json.dumps(data).encode()
    block.write_bytes(content)
    argv = ["--out", str(out), "--scenarios", "paper", "--no-plots", *BASE_ARGS]
    with pytest.raises(SystemExit) as exc:
        benchmark.main(argv)
    assert exc.value.code == 2 and "paper/DOBC" in capsys.readouterr().err
    assert benchmark.main([*argv, "--overwrite"]) == 0
    assert (
        json.loads(block.read_text())["episodes"]
        == json.loads((bench / "blocks" / "paper" / "DOBC.json").read_text())["episodes"]
    )


def test_a_block_path_that_is_not_a_regular_file_is_named(bench, tmp_path, capsys):
    out = tmp_path / "copy"
    shutil.copytree(bench, out)
    block = out / "blocks" / "paper" / "DOBC.json"
    block.unlink()
    block.mkdir()
    for extra in ([], ["--overwrite"]):
        with pytest.raises(SystemExit) as exc:
            benchmark.main(["--out", str(out), "--scenarios", "paper", "--no-plots", *BASE_ARGS, *extra])
        assert exc.value.code == 2 and f"{block} is not a regular file" in capsys.readouterr().err
