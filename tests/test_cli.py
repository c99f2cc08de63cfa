"""Shared behaviour of the command-line tools (baselines.cli's helpers and the checks every tool makes
before its work): `--out ''` and a path below a file refused (not results written into the current
directory, or an OSError traceback after the work), Ctrl-C in one line, thread counts numba would
refuse refused before the run directory is made, a user's file kept by `baselines.compare`, and
usage lines that name the tool as it was run."""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from baselines.cli import quiet_interrupt

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "MPLBACKEND": "Agg"}


def _run(*args, cwd=None):
    return subprocess.run([sys.executable, *map(str, args)], capture_output=True, text=True, cwd=cwd or ROOT,
                          env=ENV, timeout=300)  # fmt: skip


def test_quiet_interrupt_ends_a_ctrl_c_in_one_line_with_130(capsys):
    def main(argv=None):
        """The tool."""
        raise KeyboardInterrupt

    wrapped = quiet_interrupt(main, "nothing was written")
    assert wrapped([]) == 130 and wrapped.__doc__ == "The tool."
    assert capsys.readouterr().err == "\ninterrupted; nothing was written\n"


TOOLS_WITH_OUT_DIRS = [
    ["-m", "baselines.reproduce_paper"],
    ["-m", "baselines.tune", "--smoke"],
    ["-m", "agents.tune", "--smoke"],
    [ROOT / "train.py", "--smoke"],
    [ROOT / "benchmark.py", "--episodes", "1"],
]


@pytest.mark.parametrize("tool", TOOLS_WITH_OUT_DIRS, ids=lambda t: t[1] if t[0] == "-m" else t[0].name)
def test_an_empty_out_or_one_below_a_file_is_a_usage_error(tmp_path, tool):
    (tmp_path / "file").write_text("x")
    for out, message in (
        ("", "must be a directory path, got an empty string"),
        (tmp_path / "file" / "x", "is not a directory"),
    ):
        done = _run(*tool, "--out", out, cwd=tmp_path)
        assert done.returncode == 2 and message in done.stderr and "Traceback" not in done.stderr, done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]  # nothing written into the current directory


@pytest.mark.parametrize("tool", [[ROOT / "train.py", "--smoke", "--env-threads"], [ROOT / "benchmark.py", "--threads"]],
                         ids=["train.py", "benchmark.py"])  # fmt: skip
def test_a_thread_count_above_numbas_limit_is_refused_before_any_file(tmp_path, tool):
    done = _run(*tool, "99999", "--out", tmp_path / "run")
    assert done.returncode == 2 and "an integer in [1, " in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "run").exists()


def test_ctrl_c_in_reproduce_paper_is_one_line_and_130(tmp_path):
    out = tmp_path / "repro"
    proc = subprocess.Popen([sys.executable, "-m", "baselines.reproduce_paper", "--out", str(out)], cwd=ROOT, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        end = time.time() + 120
        while not out.exists() and proc.poll() is None and time.time() < end:  # inside main: the integration
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 130 and "Traceback" not in stderr, stderr
    assert stderr.strip().splitlines()[-1] == "interrupted; no result file was written (they are written at the end)"


def test_reproduce_paper_refuses_a_mission_shorter_than_a_control_step(tmp_path):
    done = _run("-m", "baselines.reproduce_paper", "--out", tmp_path / "r", "--duration", "0.001")
    assert done.returncode == 2 and "must be at least --ctrl-dt" in done.stderr and not (tmp_path / "r").exists()


@pytest.mark.parametrize("module", ["baselines.tune", "agents.tune"])
def test_tuners_refuse_a_negative_seed(tmp_path, module):
    done = _run("-m", module, "--smoke", "--seed", "-1", "--out", tmp_path / "t")
    assert done.returncode != 0 and "--seed must be in [0, 2**32), got -1" in done.stderr
    assert "Traceback" not in done.stderr and not (tmp_path / "t").exists()


def test_compare_keeps_a_users_file_and_checks_its_arguments_first(tmp_path):
    mine = tmp_path / "mine.json"
    mine.write_text("the user's")
    for args, message in (
        (["--out", mine], "exists; pass --overwrite"),
        (["--episodes", "0"], "--episodes must be >= 1, got 0"),
        (["--out", mine / "x.json"], "is not a directory"),
        (["--out", tmp_path], "is a directory"),
    ):
        done = _run("-m", "baselines.compare", "--episodes", "1", "--scenarios", "paper", *args)
        assert done.returncode == 2 and message in done.stderr and "Traceback" not in done.stderr, done.stderr
    assert mine.read_text() == "the user's"
    done = _run("-m", "baselines.compare", "--episodes", "1", "--scenarios", "paper", "--bases", "dobc", "--out", mine,
                "--overwrite")  # fmt: skip
    assert done.returncode == 0 and '"results"' in mine.read_text()


@pytest.mark.parametrize(
    "argv0, expected",
    [
        ("train.py", "python train.py"),
        ("/src/uav-payload-env/train.py", "python train.py"),
        ("/src/uav-payload-env/agents/train.py", "python -m agents.train"),
        ("/venv/bin/uav-train", "uav-train"),
        ("/venv/bin/pytest", "python train.py"),
    ],
)
def test_the_commands_a_tool_prints_are_the_way_it_was_run(monkeypatch, argv0, expected):
    """The usage line and the resume command said `python train.py` under the installed package's
    `uav-train`, where there is no train.py to run."""
    from agents import train
    from baselines.cli import invoked_as

    monkeypatch.setattr(sys, "argv", [argv0])
    assert invoked_as("train.py", "agents.train", "uav-train") == expected
    assert train.build_parser().prog == expected


@pytest.mark.parametrize(
    "console, module",
    [
        ("uav-train", "agents.train"),
        ("uav-benchmark", "agents.benchmark"),
        ("uav-tune", "baselines.tune"),
        ("uav-reproduce", "baselines.reproduce_paper"),
        ("uav-bench", "agents.bench"),
    ],
)
def test_every_console_script_names_itself_in_its_usage(console, module):
    """`uav-tune --help` said `usage: python -m baselines.tune`; the module still names itself as a module."""
    script = Path(sys.executable).parent / console
    if not script.exists():
        pytest.skip(f"{console} is not installed beside {sys.executable}")
    for command, name in (([str(script)], console), ([sys.executable, "-m", module], f"python -m {module}")):
        done = subprocess.run([*command, "--help"], capture_output=True, text=True, cwd=ROOT, env=ENV, timeout=120)
        assert done.returncode == 0 and done.stdout.startswith(f"usage: {name} "), done.stdout[:200] + done.stderr


def test_a_tool_without_a_script_falls_back_to_its_module(monkeypatch):
    from baselines.cli import invoked_as

    monkeypatch.setattr(sys, "argv", ["/venv/bin/pytest"])
    assert invoked_as(None, "baselines.tune", "uav-tune") == "python -m baselines.tune"
    monkeypatch.setattr(sys, "argv", ["/venv/bin/uav-tune"])
    assert invoked_as(None, "baselines.tune", "uav-tune") == "uav-tune"


@pytest.mark.slow
def test_a_training_run_that_compiles_says_so_and_a_warm_one_does_not(tmp_path):
    """train.py spent its first minute compiling without a word."""
    env = {**ENV, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    argv = [sys.executable, str(ROOT / "train.py"), "--smoke", "--no-progress"]
    cold = subprocess.run([*argv, "--out", tmp_path / "a"], capture_output=True, text=True, env=env, timeout=900)
    assert cold.returncode == 0, cold.stderr[-2000:]
    lines = cold.stdout.splitlines()
    notice = f"compiling the numba kernels (once: later runs load them from numba's cache in {tmp_path / 'numba'})"
    assert lines[0] == notice and re.fullmatch(r"numba compiled its kernels in \d+ s \(once: later runs load them\)",
                                               lines[-2])  # fmt: skip
    warm = subprocess.run([*argv, "--out", tmp_path / "b"], capture_output=True, text=True, env=env, timeout=900)
    assert warm.returncode == 0 and "compil" not in warm.stdout
