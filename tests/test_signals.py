"""What SIGINT and SIGTERM do to train.py (baselines.cli.StopControl), in every phase of a run.

CI on 2026-12-18 saw train.py die with SIGABRT (exit -6) instead of its clean exit 130 when a
Ctrl-C landed inside `import torch`: the handler raised KeyboardInterrupt inside torch's import,
and a KeyboardInterrupt that crosses torch's C++ aborts the process (tools/sigint_import.py: 2 of
300 random SIGINTs during a bare `import torch`). That abort depends on where the signal lands
to the instruction and is not reproduced here; these tests check the defence instead: a signal
that arrives while train.py imports its native libraries waits for the imports to end. The
subprocess tests send it at the moment a chosen module starts to import
(tests/signal_at_import.py), so they hit the same phase on every run, on any machine speed; with
the handler raising at once, the import is cut off and they fail.
"""

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from baselines.cli import StopControl, import_held

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "MPLBACKEND": "Agg"}
HARNESS = ROOT / "tests" / "signal_at_import.py"
TINY = ["--smoke", "--timesteps", "768", "--eval-freq", "512", "--no-progress", "--base", "dobc", "--warm-start", "pd"]


def _raise_signal(signum=signal.SIGINT):
    os.kill(os.getpid(), signum)


def test_outside_any_block_the_handler_raises_at_once():
    control = StopControl()
    with control.installed(), pytest.raises(KeyboardInterrupt):
        _raise_signal()


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_deferred_block_runs_to_its_end_then_raises(signum):
    control = StopControl()
    reached = []
    with control.installed(), pytest.raises(KeyboardInterrupt), control.deferred():
        _raise_signal(signum)
        reached.append("end of block")
    assert reached == ["end of block"] and control.stop_requested


_TWICE = """
import os, signal, sys
from baselines.cli import StopControl, import_held
control = StopControl()
with control.installed(), control.deferred():
    os.kill(os.getpid(), signal.SIGINT)
    print("held", flush=True)
    os.kill(os.getpid(), signal.SIGINT)
    print("not reached", flush=True)
"""


def test_a_second_signal_in_a_deferred_block_exits_at_once():
    result = subprocess.run([sys.executable, "-c", _TWICE], capture_output=True, text=True, cwd=ROOT, env=ENV,
                            timeout=60)  # fmt: skip
    assert result.returncode == 130, result.stderr
    assert result.stdout.split() == ["held"]
    assert "a second signal while importing: exiting at once" in result.stderr and "Traceback" not in result.stderr


def test_a_deferred_block_without_a_signal_raises_nothing():
    control = StopControl()
    with control.installed(), control.deferred(), control.deferred():
        pass
    assert not control.stop_requested


def test_nested_blocks_raise_at_the_outer_end_only():
    control = StopControl()
    reached = []
    with control.installed(), pytest.raises(KeyboardInterrupt), control.deferred():
        with control.deferred():
            _raise_signal()
        reached.append("after the inner block")
    assert reached == ["after the inner block"]


def test_during_learn_the_first_signal_requests_a_stop_and_the_second_raises():
    control = StopControl()
    control.in_learn = True
    with control.installed():
        _raise_signal()
        assert control.stop_requested
        with pytest.raises(KeyboardInterrupt):
            _raise_signal()


def test_in_a_held_block_the_first_signal_requests_a_stop_and_the_second_raises():
    control = StopControl()
    reached = []
    with control.installed(), control.held():
        _raise_signal(signal.SIGTERM)
        reached.append("after the first")
        assert control.stop_requested
        with pytest.raises(KeyboardInterrupt):
            _raise_signal()
    assert reached == ["after the first"]


_AT_FINISH = """
import os, signal, sys
import agents.training as training
plot = training.plot_learning_curve

def plot_after_a_signal(*args, **kwargs):  # the signal lands while the run's last files are written
    os.kill(os.getpid(), signal.SIGINT)
    print("signalled", flush=True)
    return plot(*args, **kwargs)

training.plot_learning_curve = plot_after_a_signal
from agents import train
raise SystemExit(train.main(sys.argv[1:]))
"""


def test_a_signal_while_the_last_files_are_written_ends_the_run_complete(tmp_path):
    """A signal once training is over is held until the final model, the learning curve and
    result.json are written (a KeyboardInterrupt raised inside matplotlib's drawing came out as
    "ValueError: Invalid bounding box"): the run ends complete, exit status 0, no traceback."""
    out = tmp_path / "run"
    result = subprocess.run([sys.executable, "-c", _AT_FINISH, *TINY, "--out", str(out)], capture_output=True,
                            text=True, cwd=ROOT, env=ENV, timeout=300)  # fmt: skip
    output = result.stdout + result.stderr
    assert result.returncode == 0 and "Traceback" not in output, output[-3000:]
    assert "signalled" in result.stdout
    assert (out / "result.json").exists() and (out / "learning_curve.png").stat().st_size > 0


def test_an_exception_in_the_block_passes_through_unchanged():
    control = StopControl()
    with control.installed(), pytest.raises(ValueError, match="bad value"), control.deferred():
        _raise_signal()
        raise ValueError("bad value")


def test_the_previous_handlers_come_back():
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    control = StopControl()
    with control.installed():
        assert signal.getsignal(signal.SIGINT) == control.handle_signal
    assert {s: signal.getsignal(s) for s in before} == before


NATIVE = ("numba", "torch", "stable_baselines3", "torch._dynamo")  # as tests/signal_at_import.py prints them


@pytest.mark.parametrize(
    "module, loaded",
    [
        # the argument checks (main's block), before run() loads anything compiled
        ("gymnasium", False),
        # run()'s block: the signal waits for all three imports to end
        ("numba", True),
        ("torch.nn.modules.module", True),  # half-way through torch's import
        ("stable_baselines3.common.policies", True),
        ("torch._dynamo", True),  # torch's optimizers import it; run() does so in its block
    ],
)
def test_sigint_during_an_import_of_a_native_library_ends_cleanly(tmp_path, module, loaded):
    out = tmp_path / "run"
    result = subprocess.run([sys.executable, str(HARNESS), module, "train.py", *TINY, "--out", str(out)],
                            capture_output=True, text=True, cwd=ROOT, env=ENV, timeout=300)  # fmt: skip
    output = result.stdout + result.stderr
    assert f"sending SIGINT while importing {module}" in output, output[-3000:]
    assert result.returncode == 130 and "Traceback" not in output, output[-3000:]
    lines = output.strip().splitlines()
    assert "interrupted before the first checkpoint; rerun the same command to start again" in lines, output[-3000:]
    # The imports the signal landed in ran to their end: nothing was left half-initialized.
    assert [line for line in lines if line.startswith("imported ")] == [f"imported {n}: {loaded}" for n in NATIVE]
    assert not (out / "config.json").exists()  # stopped before the run record


_IGNORED = """
import os, signal
from baselines.cli import StopControl, import_held
signal.signal(signal.SIGINT, signal.SIG_IGN)  # as under nohup or in a shell's background job
control = StopControl()
with control.installed(), control.deferred():
    os.kill(os.getpid(), signal.SIGINT)
    os.kill(os.getpid(), signal.SIGINT)
print("ignored", signal.getsignal(signal.SIGINT) == signal.SIG_IGN, flush=True)
"""


def test_a_signal_the_process_ignores_stays_ignored():
    result = subprocess.run([sys.executable, "-c", _IGNORED], capture_output=True, text=True, cwd=ROOT, env=ENV,
                            timeout=60)  # fmt: skip
    assert result.returncode == 0 and result.stdout.split() == ["ignored", "True"], result.stderr


def test_import_held_finishes_the_import_then_raises(tmp_path, monkeypatch):
    (tmp_path / "signals_itself.py").write_text(
        "import os, signal\nos.kill(os.getpid(), signal.SIGINT)\nFINISHED = True\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    before = signal.getsignal(signal.SIGINT)
    try:
        with pytest.raises(KeyboardInterrupt):
            import_held("signals_itself")
        assert sys.modules["signals_itself"].FINISHED  # the module ran to its end
    finally:
        sys.modules.pop("signals_itself", None)
    assert signal.getsignal(signal.SIGINT) == before


def test_import_held_without_a_signal_only_imports(tmp_path, monkeypatch):
    (tmp_path / "quiet_module.py").write_text("FINISHED = True\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        import_held("quiet_module")
        assert sys.modules["quiet_module"].FINISHED
    finally:
        sys.modules.pop("quiet_module", None)


def test_sigint_while_benchmark_py_imports_torch_waits_for_the_import(tmp_path):
    """benchmark.py ends a Ctrl-C in one line with exit 130 (baselines.cli.quiet_interrupt), and one
    that arrives inside torch's import only after the import (import_held)."""
    args = ["--episodes", "1", "--scenarios", "paper", "--out", str(tmp_path / "bench")]
    result = subprocess.run([sys.executable, str(HARNESS), "torch.nn.modules.module", "benchmark.py", *args],
                            capture_output=True, text=True, cwd=ROOT, env=ENV, timeout=300)  # fmt: skip
    output = result.stdout + result.stderr
    assert "sending SIGINT while importing torch.nn.modules.module" in output, output[-3000:]
    assert result.returncode == 130 and "Traceback" not in output, output[-3000:]
    assert "interrupted; no block was computed: none was kept" in output
    lines = output.strip().splitlines()
    assert [line for line in lines if line.startswith("imported ")] == [f"imported {n}: True" for n in NATIVE]
