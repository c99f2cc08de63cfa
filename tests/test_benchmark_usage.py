"""What a user meets running benchmark.py and loading policies: the notice and time left of a run
that compiles, the compact table at the end (and --summary), one colour per policy in every figure,
--policy rows beside the shipped ones, the shared cache of baseline blocks, errors that name the
bad value at once, and a Ctrl-C that says what was kept."""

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

ROOT = Path(__file__).resolve().parents[1]
PRETRAINED = ROOT / "agents" / "pretrained"
RESIDUAL = PRETRAINED / "residual_dobc_tuned"
SKIP_LEARNED = ["--residual-dobc-tuned", "", "--residual-reference-tuned", "", "--scratch", ""]
SMALL = [*SKIP_LEARNED, "--episodes", "2", "--max-episode-steps", "30", "--scenarios", "paper", "--no-plots"]


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    """The default block cache of every run here is a folder of the test's, never the user's home."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    return tmp_path / "xdg" / "uav-payload-env" / "benchmark"


def _csv(path: Path) -> list[dict]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def _run(argv, capsys) -> str:
    assert benchmark.main(argv) == 0
    return capsys.readouterr().out


def _refused(argv, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        benchmark.main(argv)
    assert exc.value.code == 2
    return capsys.readouterr().err


# --- numba's compilation: a notice, and a time left without it


def test_compile_watch_announces_the_first_compilation_and_times_every_one():
    import numba

    from baselines.cli import CompileWatch

    @numba.njit(cache=False)
    def twice(x):
        return 2 * x

    @numba.njit(cache=False)
    def thrice(x):
        return 3 * twice(x)  # compiles twice inside its own compilation: counted once

    lines = []
    with CompileWatch(lines.append) as watch:
        assert twice(2) == 4
        first = watch.seconds
        assert twice(3) == 6  # compiled already: no event
        assert watch.seconds == first
        assert thrice(1.5) == 9.0
    assert len(lines) == 1 and lines[0].startswith("compiling the numba kernels (once: later runs load them")
    assert 0 < first < watch.seconds
    seconds = watch.seconds
    numba.njit(cache=False)(lambda x: x + 1)(1)  # after the block: not watched
    assert watch.seconds == seconds


def test_the_time_left_leaves_out_the_compilation(tmp_path, monkeypatch, capsys):
    """A first block that spends 3 s compiling: the estimate after it comes from the rest of its time.
    (It counted the compilation: "time left ~57 min 56 s" for a run that took 175 s.)"""
    import time

    import agents.evaluation
    import baselines.cli

    class CompilingWatch:
        def __init__(self, print_line=None):
            self.seconds = 0.0

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return None

    watches = []
    real_run_block = agents.evaluation.run_block

    def run_block(*args, **kwargs):
        if not watches[0].seconds:  # the first block compiles for 3 s
            time.sleep(3.0)
            watches[0].seconds = 3.0
        return real_run_block(*args, **kwargs)

    def watch(print_line=None):
        watches.append(CompilingWatch())
        return watches[-1]

    monkeypatch.setattr(baselines.cli, "CompileWatch", watch)
    monkeypatch.setattr(agents.evaluation, "run_block", run_block)
    argv = ["--out", str(tmp_path / "b"), *SMALL, "--baselines", "Reference,DOBC,Reference-tuned", "--no-cache"]
    printed = _run(argv, capsys)
    first = next(line for line in printed.splitlines() if line.startswith("[ 1/3]"))
    assert ", 3 s of it compiling" in first, first
    left = re.search(r"time left ~(\d+) s", first)
    assert left and int(left.group(1)) <= 2, first  # 2 blocks of well under a second, not 2 x 3 s


@pytest.mark.slow
def test_a_run_that_compiles_says_so_and_a_warm_one_does_not(tmp_path):
    """With an empty numba cache (NUMBA_CACHE_DIR) the first run prints the notice before its first
    block and the compile time in it; the second run, from the cache, prints neither."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba"), "XDG_CACHE_HOME": str(tmp_path / "xdg"),
           "MPLBACKEND": "Agg"}  # fmt: skip
    argv = [sys.executable, str(ROOT / "benchmark.py"), *SMALL, "--baselines", "DOBC", "--no-cache"]
    cold = subprocess.run([*argv, "--out", str(tmp_path / "a")], capture_output=True, text=True, env=env, timeout=900)
    assert cold.returncode == 0, cold.stderr[-2000:]
    lines = cold.stdout.splitlines()
    assert (
        lines[0]
        == f"compiling the numba kernels (once: later runs load them from numba's cache in {tmp_path / 'numba'})"
    )
    assert "s of it compiling" in lines[1]
    warm = subprocess.run([*argv, "--out", str(tmp_path / "b")], capture_output=True, text=True, env=env, timeout=900)
    assert warm.returncode == 0 and "compiling" not in warm.stdout


# --- the compact table


def test_the_compact_table_has_a_row_per_scenario_and_a_column_per_policy():
    from agents.report import compact_table

    table = [
        {"scenario": "paper", "policy": "DOBC-tuned", "iae_mean": 0.19312, "failed_mean": 0.0},
        {"scenario": "paper", "policy": "PPO-scratch", "iae_mean": 4.0537, "failed_mean": 1.0},
        {"scenario": "strong_wind", "policy": "DOBC-tuned", "iae_mean": 43.46, "failed_mean": 0.2},
        {"scenario": "strong_wind", "policy": "PPO-scratch", "iae_mean": "3.245", "failed_mean": "0.05"},  # from CSV
    ]
    lines = compact_table(table)
    assert lines[2].split() == ["scenario", "DOBC-t", "PPO"]
    assert lines[3].split() == ["paper", "0.193", "4.05", "F100%"]
    assert lines[4].split() == ["strong_wind", "43.5", "F20%", "3.25", "F5%"]
    assert "DOBC-t = DOBC-tuned" in lines[-1] and "PPO = PPO-scratch" in lines[-1]
    many = [{"scenario": s, "policy": f"my-policy-number-{i}", "iae_mean": 12.5, "failed_mean": 0.35}
            for s in ("figure_eight_turbulence", "paper") for i in range(12)]  # fmt: skip
    lines = compact_table(many)
    assert max(len(line) for line in lines) <= 100
    headings = [line for line in lines if line.startswith("scenario")]
    assert len(headings) > 1  # the policies that do not fit go to a second table
    assert sum(len(h.split()) - 1 for h in headings) == 12 and len(set(" ".join(headings).split())) == 13


def test_a_run_ends_with_the_compact_table_and_summary_prints_it_again(tmp_path, capsys):
    out = tmp_path / "b"
    argv = ["--out", str(out), *SMALL, "--baselines", "Reference,DOBC", "--residual-dobc-tuned", str(RESIDUAL)]
    printed = _run(argv, capsys)
    assert "| rank |" not in printed  # not summary.md's 245-column table
    tail = printed[printed.index("mean IAE [m s] per scenario") :]
    assert max(len(line) for line in tail.splitlines() if not line.startswith(("full tables", "wrote"))) <= 100
    from agents.report import _iae_cell

    summary = {r["policy"]: r for r in _csv(out / "summary.csv")}
    row = next(line for line in tail.splitlines() if line.startswith("paper"))
    cells = [
        _iae_cell(summary[p]["iae_mean"], summary[p]["failed_mean"])
        for p in ("Reference", "DOBC", "Residual-DOBC-tuned")
    ]
    assert row.split() == ["paper", *" ".join(cells).split()]
    assert f"full tables: {out / 'summary.md'}, {out / 'summary.csv'}, {out / 'episodes.csv'}" in tail
    blocks = {p: p.read_bytes() for p in (out / "blocks").rglob("*.json")}
    again = _run(["--out", str(out), "--summary"], capsys)
    assert again == tail[: tail.index("wrote ")]  # the same table and paths, nothing computed
    assert {p: p.read_bytes() for p in (out / "blocks").rglob("*.json")} == blocks
    err = _refused(["--out", str(tmp_path / "empty"), "--summary"], capsys)
    assert "--summary:" in err and "summary.csv does not exist" in err
    assert not (tmp_path / "empty").exists()


# --- colours


def test_a_policy_has_one_colour_in_every_figure(tmp_path, monkeypatch):
    """Bars were coloured by rank: the same policy blue in one figure and orange in another."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.colors import to_hex

    from agents import report
    from agents.evaluation import summarize
    from agents.report import SHIPPED_POLICIES, plot_metrics, plot_trajectories, policy_colors

    figures = {}  # each figure by the name of its file, instead of the file
    monkeypatch.setattr(report, "_save", lambda fig, path: figures.__setitem__(Path(path).name, fig))
    rows = []
    for scenario, order in (("paper", ("DOBC", "Reference", "mine")), ("gusts", ("mine", "Reference", "DOBC"))):
        for rank, policy in enumerate(order):  # another ranking in each scenario
            rows += [{"scenario": scenario, "policy": policy, "iae": 1.0 + rank, "iae_mission": 1.0 + rank,
                      "ise": 1.0 + rank, "failed": 0.0} for _ in range(2)]  # fmt: skip
    table = summarize(rows)
    colors = policy_colors(e["policy"] for e in table)
    steps = np.linspace(0, 1, 5)
    trace = {"t": steps, "x": np.zeros((5, 16)), "ref": np.ones((5, 3))}
    for scenario in ("paper", "gusts"):
        plot_metrics(tmp_path, table, scenario, colors)
        plot_trajectories(tmp_path, scenario, {"Reference": trace, "mine": trace, "DOBC": trace}, colors)
    for scenario in ("paper", "gusts"):
        bars = figures[f"metrics_{scenario}.png"].axes[0]
        names = [t.get_text() for t in bars.get_xticklabels()]
        assert [to_hex(p.get_facecolor()) for p in bars.patches] == [colors[n] for n in names]
        lines = figures[f"trajectory_{scenario}.png"].axes[0].get_lines()
        assert {ln.get_label(): to_hex(ln.get_color()) for ln in lines if ln.get_label() != "reference"} == {
            n: colors[n] for n in ("Reference", "mine", "DOBC")
        }
    # Fixed for the shipped labels whatever else is plotted; other labels after them, sorted.
    assert policy_colors(["DOBC"])["DOBC"] == policy_colors(["b", "DOBC", "a"])["DOBC"] == SHIPPED_POLICIES["DOBC"][0]
    both = policy_colors(["b", "a"])
    assert both["a"] != both["b"] and both["a"] not in {c for c, _ in SHIPPED_POLICIES.values()}
    assert set(benchmark.SHIPPED_ROWS) == set(SHIPPED_POLICIES)  # every row of the benchmark has its colour


# --- --policy NAME=RUN_DIR


def test_a_policy_row_is_added_beside_the_shipped_ones(tmp_path, capsys):
    out = tmp_path / "b"
    argv = ["--out", str(out), *SMALL, "--baselines", "DOBC", "--residual-dobc-tuned", str(RESIDUAL),
            "--policy", f"mine={RESIDUAL}", "--policy", f"mine.2={PRETRAINED / 'residual_reference_tuned'}"]  # fmt: skip
    _run(argv, capsys)
    episodes = _csv(out / "episodes.csv")
    assert [r["policy"] for r in _csv(out / "summary.csv")] == ["DOBC", "Residual-DOBC-tuned", "mine", "mine.2"]

    def metrics(policy):
        return [{k: v for k, v in r.items() if k != "policy"} for r in episodes if r["policy"] == policy]

    assert metrics("mine") == metrics("Residual-DOBC-tuned")  # the same run over the same base: the same episodes
    policies = {p["name"]: p["base"] for p in json.loads((out / "run.json").read_text())["policies"]}
    assert policies["mine"] == "dobc-tuned" and policies["mine.2"] == "reference-tuned"  # from the run record


@pytest.mark.parametrize(
    "args, message",
    [
        (["--policy", "mine"], "argument --policy: must be NAME=RUN_DIR, got 'mine'"),
        (["--policy", f"={RESIDUAL}"], f"must be NAME=RUN_DIR, got '={RESIDUAL}'"),
        (["--policy", "mine="], "must be NAME=RUN_DIR, got 'mine='"),
        (["--policy", f"my policy={RESIDUAL}"], "the name must be letters, digits and _.+- only"),
        (["--policy", "mine=no/such/dir"], "argument --policy: no/such/dir does not exist"),
        (["--policy", f"mine={ROOT / 'README.md'}"], "README.md is not a directory"),
        (["--policy", f"mine={ROOT / 'docs'}"], "docs has no config.json (not a train.py run directory)"),
        (["--policy", f"DOBC={RESIDUAL}"], f"--policy DOBC={RESIDUAL}: DOBC is the label of a shipped row"),
        (["--policy", f"PPO-scratch={RESIDUAL}"], "PPO-scratch is the label of a shipped row"),
        (["--policy", f"a={RESIDUAL}", "--policy", f"a={RESIDUAL}"], "the name a is already the row of --policy a="),
        (["--residual-dobc-tuned", "no/such/dir"], "argument --residual-dobc-tuned: no/such/dir does not exist"),
        (["--residual-reference-tuned", "no/such"], "argument --residual-reference-tuned: no/such does not exist"),
        (["--scratch", "no/such"], "argument --scratch: no/such does not exist"),
        (["--cache-dir", str(RESIDUAL), "--no-cache"], "--cache-dir and --no-cache exclude each other"),
    ],
)
def test_a_bad_run_directory_or_policy_is_named_at_once(tmp_path, args, message, capsys):
    err = _refused(["--out", str(tmp_path / "b"), *SKIP_LEARNED, *args], capsys)
    assert message in err and len(err.strip().splitlines()[-1]) < 400, err
    assert not (tmp_path / "b").exists()


def test_a_missing_run_directory_is_refused_before_the_learning_libraries_load(tmp_path):
    """It said "has no config.json" after 6 s of importing torch."""
    code = ("import runpy, sys\n"
            f"sys.argv = ['benchmark.py', '--out', {str(tmp_path / 'b')!r}, '--residual-dobc-tuned', 'no/such/dir']\n"
            "try:\n    runpy.run_path('benchmark.py', run_name='__main__')\nexcept SystemExit as exc:\n"
            "    print(exc.code, 'torch' in sys.modules, 'stable_baselines3' in sys.modules)\n")  # fmt: skip
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert done.stdout.split() == ["2", "False", "False"], done.stderr
    assert "--residual-dobc-tuned: no/such/dir does not exist" in done.stderr


# --- the shared cache of baseline blocks


def test_baseline_blocks_come_from_the_cache_in_another_out(tmp_path, private_cache, capsys):
    argv = [*SMALL, "--baselines", "Reference,DOBC", "--residual-dobc-tuned", str(RESIDUAL)]
    first = _run(["--out", str(tmp_path / "a"), *argv], capsys)
    assert "from the cache" not in first and len(list(private_cache.glob("*.json"))) == 2  # the baselines only
    second = _run(["--out", str(tmp_path / "b"), *argv], capsys)
    assert f"paper / Reference: from the cache (2 episodes, {private_cache})" in second
    assert f"paper / DOBC: from the cache (2 episodes, {private_cache})" in second
    assert "paper / Residual-DOBC-tuned: 2 episodes in" in second  # a learned policy is computed
    assert "(1 blocks computed, 0 reused, 2 from the cache)" in second
    for name in ("episodes.csv", "summary.csv"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    for block in ("Reference", "DOBC"):  # the --out holds the same block as a computed one
        a, b = (json.loads((tmp_path / d / "blocks" / "paper" / f"{block}.json").read_text()) for d in "ab")
        assert a == b
    assert not [p for p in private_cache.iterdir() if p.suffix != ".json"]  # no temporary file left


@pytest.mark.parametrize("tamper", ["fingerprint", "components", "host", "seeds", "not json"])
def test_a_cached_block_that_does_not_match_is_recomputed(tmp_path, tamper, capsys):
    cache = tmp_path / "cache"
    argv = [*SMALL, "--baselines", "DOBC", "--cache-dir", str(cache)]
    _run(["--out", str(tmp_path / "a"), *argv], capsys)
    (path,) = cache.glob("*.json")
    entry = json.loads(path.read_text())
    entry["block"]["episodes"][0]["iae"] = 1e6  # a result that must never come out
    if tamper == "fingerprint":
        entry["block"]["fingerprint"] = "0" * 64
    elif tamper == "components":
        entry["block"]["components"]["seeds"] = [1, 2]
    elif tamper == "host":
        entry["host"]["cpu"] = "another-cpu"
    elif tamper == "seeds":
        entry["block"]["episodes"][0]["seed"] = 7
    path.write_text("{" if tamper == "not json" else json.dumps(entry))
    printed = _run(["--out", str(tmp_path / "b"), *argv], capsys)
    assert "from the cache" not in printed and "paper / DOBC: 2 episodes in" in printed
    assert (tmp_path / "a" / "episodes.csv").read_bytes() == (tmp_path / "b" / "episodes.csv").read_bytes()
    assert json.loads(path.read_text())["block"]["episodes"][0]["iae"] != 1e6  # replaced by the computed block


def test_no_cache_neither_reads_nor_writes_it(tmp_path, private_cache, capsys):
    argv = [*SMALL, "--baselines", "DOBC"]
    _run(["--out", str(tmp_path / "a"), *argv, "--no-cache"], capsys)
    assert not private_cache.exists()
    _run(["--out", str(tmp_path / "b"), *argv], capsys)
    assert "from the cache" not in _run(["--out", str(tmp_path / "c"), *argv, "--no-cache"], capsys)


def test_the_default_cache_follows_xdg_and_falls_back_to_the_home_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert benchmark.default_cache_dir() == tmp_path / "xdg" / "uav-payload-env" / "benchmark"
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    for value in ("", "relative/path"):  # unset, or relative: the XDG spec's fallback
        monkeypatch.setenv("XDG_CACHE_HOME", value)
        assert benchmark.default_cache_dir() == tmp_path / "home" / ".cache" / "uav-payload-env" / "benchmark"


def test_an_unwritable_cache_is_reported_once_and_the_run_goes_on(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    cache = benchmark.BlockCache(blocker)
    cache.put("k", {"fingerprint": "k"})
    cache.put("k", {"fingerprint": "k"})
    printed = capsys.readouterr().out
    assert printed.count("note: cannot write the block cache") == 1
    assert blocker.read_text() == "not a folder"


# --- a model given to PolicySpec


def test_a_bare_model_of_a_run_directory_is_refused_at_once_naming_the_loader():
    """PolicySpec(base='dobc-tuned', act=PPO.load(...)) of a shipped run failed deep inside SB3 with
    "Unexpected observation shape (64, 36) ... please use (48,)"."""
    from stable_baselines3 import PPO

    from agents.policies import PolicySpec, load_trained_policy

    model = PPO.load(PRETRAINED / "residual_dobc_tuned" / "best" / "model.zip", device="cpu")
    with pytest.raises(ValueError, match=re.escape("agents.policies.load_trained_policy(run_dir)")) as exc:
        PolicySpec(name="mine", base="dobc-tuned", act=model)
    assert "(48,)" in str(exc.value) and "(36,)" in str(exc.value)
    spec = load_trained_policy(PRETRAINED / "residual_dobc_tuned")  # the way that works
    PolicySpec(name="again", base=spec.base, residual=spec.residual, act=model)  # matching spaces are taken


# --- Ctrl-C says what was kept


@pytest.mark.parametrize("at_block, kept", [(1, 0), (2, 1), (3, 2)])
def test_an_interrupt_says_which_blocks_were_kept(tmp_path, monkeypatch, at_block, kept, capsys):
    import agents.evaluation

    real_run_block = agents.evaluation.run_block
    calls = []

    def run_block(*args, **kwargs):
        calls.append(args[:2])
        if len(calls) == at_block:
            raise KeyboardInterrupt
        return real_run_block(*args, **kwargs)

    monkeypatch.setattr(agents.evaluation, "run_block", run_block)
    out = tmp_path / "b"
    assert benchmark.main(["--out", str(out), *SMALL, "--baselines", "Reference,DOBC,DOBC-tuned", "--no-cache"]) == 130
    last = capsys.readouterr().err.strip().splitlines()[-1]
    written = sorted(p.stem for p in (out / "blocks").rglob("*.json"))
    assert len(written) == kept
    if kept == 0:
        assert last == f"interrupted; no block had finished: none was written to {out / 'blocks'}"
    else:
        names = ", ".join(f"paper/{n}" for n in ("Reference", "DOBC")[:kept])
        blocks = f"{kept} block{'s' if kept > 1 else ''}"
        assert (
            last
            == f"interrupted; {blocks} finished and kept in {out / 'blocks'} ({names}); the same command reuses them"
        )


def test_an_interrupt_before_the_blocks_says_none_was_kept(tmp_path, monkeypatch, capsys):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(benchmark, "policies_from_args", interrupted)
    assert benchmark.main(["--out", str(tmp_path / "b"), *SMALL]) == 130
    assert capsys.readouterr().err.strip().splitlines()[-1] == "interrupted; no block was computed: none was kept"


def test_every_copy_of_a_block_in_the_output_is_written_whole(tmp_path, capsys):
    """Blocks taken from the cache are written to --out like computed ones (atomically, then kept)."""
    cache = tmp_path / "cache"
    argv = [*SMALL, "--baselines", "DOBC", "--cache-dir", str(cache)]
    _run(["--out", str(tmp_path / "a"), *argv], capsys)
    shutil.rmtree(tmp_path / "a" / "blocks" / "paper")
    printed = _run(["--out", str(tmp_path / "a"), *argv], capsys)
    assert "from the cache" in printed
    assert benchmark.read_block(tmp_path / "a" / "blocks" / "paper" / "DOBC.json")["episodes"]
    assert not list((tmp_path / "a").rglob(".*.tmp"))
