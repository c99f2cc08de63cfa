"""What SIGINT and SIGTERM do to the tuners (baselines.tune, agents.tune; `baselines.tune.TuneStop`).

Before: a Ctrl-C in a study ended it with a KeyboardInterrupt traceback (and Optuna's own
"Trial N failed" traceback), the outputs of the trials already done were not written, and with
--n-workers every worker printed its traceback too. Now the first signal stops the study after its
running trial (agents.tune: the trial's training stops at its checkpoint and the trial is recorded
as failed), the outputs are written from the recorded trials and the tuner exits with 130; a second
signal stops at once, with one line and no traceback.

The in-process tests send the signal from inside a chosen trial (a wrapped function that the
trial calls), so they hit the same phase on every run and machine speed.
"""

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from baselines import tune
from baselines.gains import load_tuned_gains

optuna = pytest.importorskip("optuna")
REPO = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "MPLBACKEND": "Agg"}


def _study(out: Path, name: str):
    from optuna.storages.journal import JournalFileBackend

    storage = optuna.storages.JournalStorage(JournalFileBackend(str(out / "study.journal")))
    return optuna.load_study(study_name=name, storage=storage)


def _states(out: Path, name: str) -> list[str]:
    return [t.state.name for t in _study(out, name).trials]


def _signal_in_call(monkeypatch, owner, name: str, call: int, signums: tuple):
    """Wrap owner.name so that its call-th call (1-based) sends `signums` to this process first."""
    original = getattr(owner, name)
    calls = []

    def wrapped(*args, **kwargs):
        calls.append(1)
        if len(calls) == call:
            for signum in signums:
                os.kill(os.getpid(), signum)
        return original(*args, **kwargs)

    monkeypatch.setattr(owner, name, wrapped)
    return calls


SMOKE = ["--smoke", "--no-progress", "--pruner", "none"]
# EpisodeSet.run's calls in a new study: 1, the default gains' swing (the constraint's reference);
# 2, trial 0; 3, trial 1; ...; after the trials, the validation of the default, then of the best.


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_baselines_tune_first_signal_finishes_the_trial_and_writes_the_outputs(tmp_path, monkeypatch, capfd, signum):
    out = tmp_path / "study"
    _signal_in_call(monkeypatch, tune.EpisodeSet, "run", 3, (signum,))  # inside trial 1 (see CALLS)
    assert tune.main([*SMOKE, "--n-trials", "4", "--out", str(out)]) == 130
    captured = capfd.readouterr()
    assert "stopping after the running trial" in captured.err and "Traceback" not in captured.err
    assert "stopped by a signal" in captured.out
    assert _states(out, "dobc-gains") == ["COMPLETE", "COMPLETE"]  # trial 1 ran to its end; none after it
    with (out / "trials.csv").open() as fh:
        assert [r["state"] for r in csv.DictReader(fh)] == ["COMPLETE", "COMPLETE"]
    record = load_tuned_gains(out / "dobc.json").record
    assert record["study"]["trials"] == {"complete": 2} and record["validation"]  # validated as usual
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the handlers come back
    assert tune.main([*SMOKE, "--n-trials", "1", "--out", str(out)]) == 0  # the same command adds trials
    assert _states(out, "dobc-gains") == ["COMPLETE"] * 3


def test_baselines_tune_second_signal_stops_at_once_without_a_traceback(tmp_path, monkeypatch, capfd):
    out = tmp_path / "study"
    _signal_in_call(monkeypatch, tune.EpisodeSet, "run", 3, (signal.SIGINT, signal.SIGINT))  # in trial 1
    assert tune.main([*SMOKE, "--n-trials", "4", "--out", str(out)]) == 130
    captured = capfd.readouterr()
    assert "Traceback" not in captured.err and "failed" not in captured.err  # Optuna's log of it dropped
    assert "interrupted: the study 'dobc-gains' keeps its trials {'complete': 1, 'fail': 1}" in captured.out
    assert _states(out, "dobc-gains") == ["COMPLETE", "FAIL"]
    assert not (out / "dobc.json").exists() and not (out / "trials.csv").exists()
    monkeypatch.undo()
    assert tune.main([*SMOKE, "--n-trials", "0", "--out", str(out)]) == 0  # as the message says
    assert (out / "dobc.json").is_file() and (out / "trials.csv").is_file()


def test_baselines_tune_a_signal_while_the_outputs_are_written_stops_at_once(tmp_path, monkeypatch, capfd):
    out = tmp_path / "study"
    _signal_in_call(monkeypatch, tune.EpisodeSet, "run", 4, (signal.SIGINT,))  # the first validation run
    assert tune.main([*SMOKE, "--n-trials", "2", "--out", str(out)]) == 130
    captured = capfd.readouterr()
    assert "Traceback" not in captured.err and "interrupted:" in captured.out
    assert _states(out, "dobc-gains") == ["COMPLETE", "COMPLETE"]
    assert (out / "trials.csv").is_file() and not (out / "dobc.json").exists()  # each file whole or absent
    assert not list(out.glob(".*.tmp"))  # no temporary file left


def _complete_trials(out: Path, name: str) -> int:
    if not (out / "study.journal").exists():
        return 0
    try:
        return sum(s == "COMPLETE" for s in _states(out, name))
    except (KeyError, ValueError):  # the study not created yet; a line being written as it is read
        return 0


def _wait_for(predicate, proc, limit_s: float):
    end = time.time() + limit_s
    while time.time() < end:
        if predicate():
            return
        if proc.poll() is not None:
            pytest.fail(f"the tuner ended first: {proc.communicate()}")
        time.sleep(0.2)
    proc.kill()
    pytest.fail(f"not reached in {limit_s} s")


@pytest.mark.parametrize(
    "module, name, target",
    [
        ("baselines.tune", "dobc-gains", "group"),  # a terminal's Ctrl-C: every process of the group
        ("baselines.tune", "dobc-gains", "parent"),  # kill -TERM <pid>: the parent alone
        ("agents.tune", "ppo-dobc-tuned-setpoint", "group"),
    ],
)
def test_workers_stop_with_their_parent_and_the_outputs_are_written(tmp_path, module, name, target):
    out = tmp_path / "study"
    cmd = [sys.executable, "-m", module, "--smoke", "--n-workers", "2", "--n-trials", "400", "--out", str(out)]
    if module == "baselines.tune":
        cmd += ["--no-progress", "--pruner", "none"]
    proc = subprocess.Popen(cmd, cwd=REPO, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # fmt: skip
    try:
        _wait_for(lambda: _complete_trials(out, name) >= 1, proc, 240)
        if target == "group":
            os.killpg(proc.pid, signal.SIGINT)
        else:
            os.kill(proc.pid, signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, stderr[-3000:]
    assert "Traceback" not in stderr and "worker exit codes" not in stderr, stderr[-3000:]
    assert "stopped by a signal" in stdout
    states = _states(out, name)
    assert len(states) < 400 and "RUNNING" not in states
    if module == "baselines.tune":
        assert "FAIL" not in states  # each worker finished its running trial
        assert (out / "dobc.json").is_file()
    else:
        assert states.count("FAIL") <= 2  # each worker's stopped trial, if one was training
        assert (out / "best.json").is_file()
    with (out / "trials.csv").open() as fh:
        assert [r["state"] for r in csv.DictReader(fh)] == states


@pytest.mark.parametrize("signals, rc_line", [(1, "stopped by a signal"), (2, "interrupted: the study")])
def test_agents_tune_a_signal_stops_the_trials_training_and_the_study(tmp_path, monkeypatch, capfd, signals, rc_line):
    from stable_baselines3 import PPO

    from agents import train
    from agents import tune as ppo_tune

    out = tmp_path / "study"
    armed = _signal_in_call(monkeypatch, train, "run", 2, ())  # counts the trials' train.py runs
    original_learn = PPO.learn
    sent = []

    def learn(self, *args, **kwargs):  # in learn(), as in every training chunk
        if len(armed) == 2 and not sent:  # trial 1's first chunk
            sent.append(1)
            for _ in range(signals):
                os.kill(os.getpid(), signal.SIGINT)
        return original_learn(self, *args, **kwargs)

    monkeypatch.setattr(PPO, "learn", learn)
    assert ppo_tune.main(["--smoke", "--n-trials", "3", "--out", str(out)]) == 130
    captured = capfd.readouterr()
    assert "Traceback" not in captured.err and "failed with" not in captured.err, captured.err[-3000:]
    assert "failed with" not in captured.out
    assert rc_line in captured.out
    assert _states(out, "ppo-dobc-tuned-setpoint") == ["COMPLETE", "FAIL"]  # trial 1 stopped, no trial 2
    if signals == 1:  # the outputs of the complete trials, and the stopped trial's checkpoint
        with (out / "trials.csv").open() as fh:
            assert [r["state"] for r in csv.DictReader(fh)] == ["COMPLETE", "FAIL"]
        assert (out / "best.json").is_file()
        assert "resume with" not in captured.out  # train.py's line for a run: a trial is not resumed by hand
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_agents_tune_a_first_signal_outside_training_is_a_stop_too(tmp_path, monkeypatch, capfd):
    # Found by a review (2026-12-19): a first signal while a trial built its envs and model (outside
    # SB3's learn()) stopped at once and wrote no outputs, as a second one does.
    from agents import train
    from agents import tune as ppo_tune
    from agents.training import Trainer

    out = tmp_path / "study"
    runs = _signal_in_call(monkeypatch, train, "run", 2, ())
    original = Trainer.build

    def build(self, state):
        if len(runs) == 2:  # trial 1, before its training
            os.kill(os.getpid(), signal.SIGINT)
        return original(self, state)

    monkeypatch.setattr(Trainer, "build", build)
    assert ppo_tune.main(["--smoke", "--n-trials", "3", "--out", str(out)]) == 130
    captured = capfd.readouterr()
    assert "Traceback" not in captured.err and "stopped by a signal" in captured.out
    assert _states(out, "ppo-dobc-tuned-setpoint") == ["COMPLETE", "FAIL"]
    assert (out / "trials.csv").is_file() and (out / "best.json").is_file()
