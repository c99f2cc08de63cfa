"""Faults a tuner's study survives (`baselines.study`): a worker killed mid-trial, a database server
restarted or stopped, a disk that fills while the outputs are written.

Before: a SIGKILLed worker's trial stayed RUNNING in a journal forever, the survivor waited for it in
silence for 300 s and the command exited 1 without outputs, and every later command on the study
waited for it again; a PostgreSQL restart killed every worker with a traceback and no outputs. Now a
trial whose worker is gone is failed and retried once (its owner record in a journal, also
Optuna's heartbeat in an RDB), a lost connection is retried for --storage-retry-s, and an output
that cannot be written is named in one line.

The subprocess tests kill a worker while it surely runs a trial: the worker is stopped (SIGSTOP),
the study read again, and the worker killed only if that trial is still running and its own; a
running worker is never killed between trials by chance.
"""

from __future__ import annotations

import csv
import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from datetime import datetime, timedelta
from pathlib import Path

import pytest
from postgres_server import PostgresServer, free_port

from baselines import study as study_tools
from baselines import tune

optuna = pytest.importorskip("optuna")
REPO = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "MPLBACKEND": "Agg"}
SHORT = ["--episodes", "4", "--validation-episodes", "2", "--max-episode-steps", "300", "--no-progress"]
RUNNING = optuna.trial.TrialState.RUNNING


@pytest.fixture
def postgres():
    server = PostgresServer()
    try:
        yield server
    finally:
        server.close()


def _journal(out: Path):
    from optuna.storages.journal import JournalFileBackend

    return optuna.storages.JournalStorage(JournalFileBackend(str(out / "study.journal")))


def _trials(storage_of, name: str) -> list | None:
    """The study's trials, or None while it cannot be read (not created yet, a line half-written)."""
    try:
        return optuna.load_study(study_name=name, storage=storage_of()).get_trials(deepcopy=False)
    except Exception:
        return None


def _children(pid: int) -> set[int]:
    try:
        return {int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()}
    except OSError:
        return set()


def _owner_pid(trial) -> int | None:
    record = trial.user_attrs.get("owner")
    return record["pid"] if isinstance(record, dict) and record.get("trial") == trial.number else None


def _kill_a_worker_mid_trial(storage_of, name: str, tuner: subprocess.Popen, limit_s: float) -> tuple[int, int]:
    """SIGKILL one of the tuner's workers while it runs a trial, after a first trial has finished;
    returns (trial number, pid)."""
    end = time.time() + limit_s
    while time.time() < end:
        assert tuner.poll() is None, "the tuner ended before a worker could be killed"
        trials = _trials(storage_of, name)
        if trials and any(t.state.is_finished() for t in trials):
            for trial in [t for t in trials if t.state == RUNNING]:
                pid = _owner_pid(trial)
                if pid is None or pid not in _children(tuner.pid):
                    continue
                os.kill(pid, signal.SIGSTOP)
                again = {t.number: t for t in _trials(storage_of, name) or []}.get(trial.number)
                if again is not None and again.state == RUNNING and _owner_pid(again) == pid:
                    os.kill(pid, signal.SIGKILL)
                    return trial.number, pid
                os.kill(pid, signal.SIGCONT)
        time.sleep(0.2)
    pytest.fail(f"no worker running a trial within {limit_s} s")


def _start(cmd: list[str], logs: Path) -> subprocess.Popen:
    logs.mkdir(parents=True, exist_ok=True)
    return subprocess.Popen(cmd, cwd=REPO, env=ENV, stdout=(logs / "out.txt").open("w"),
                            stderr=(logs / "err.txt").open("w"), start_new_session=True)  # fmt: skip


def _finish(proc: subprocess.Popen, logs: Path, timeout: float) -> tuple[str, str]:
    try:
        proc.wait(timeout=timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return (logs / "out.txt").read_text(), (logs / "err.txt").read_text()


def _retries_of(trials, number: int) -> list:
    return [t for t in trials if t.system_attrs.get("retry_history") == [number]]


def _csv_states(path: Path) -> list[str]:
    with path.open() as fh:
        return [row["state"] for row in csv.DictReader(fh)]


# ---------------------------------------------------------------------------------------------
# A worker killed mid-trial.


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["journal", "postgresql"])
def test_a_killed_workers_trial_is_retried_and_the_study_ends_on_time(tmp_path, request, backend):
    out, timeout = tmp_path / "study", 15
    base = [sys.executable, "-m", "baselines.tune", *SHORT, "--n-workers", "2", "--out", str(out)]
    if backend == "journal":
        name, storage_of = "dobc-gains", lambda: _journal(out)
    else:
        url = request.getfixturevalue("postgres").url
        name, storage_of = "killed", lambda: study_tools.open_storage(url, quiet=True)
        base += ["--storage", url, "--study-name", name]
    started = time.time()
    proc = _start([*base, "--n-trials", "3000", "--timeout", str(timeout)], tmp_path / "logs")
    try:
        killed, pid = _kill_a_worker_mid_trial(storage_of, name, proc, 90)
    finally:
        stdout, stderr = _finish(proc, tmp_path / "logs", 240)
    wall = time.time() - started
    assert proc.returncode == 1, stderr[-3000:]  # a worker died: said in the exit status, after the outputs
    assert "Traceback" not in stderr, stderr[-3000:]
    assert (
        f"worker 0 (pid {pid}) was killed by SIGKILL" in stderr
        or f"worker 1 (pid {pid}) was killed by SIGKILL" in stderr
    )
    assert f"trial {killed}: its worker (pid {pid}) has exited: failed, and retried once as trial " in stderr
    trials = _trials(storage_of, name)
    states = {t.number: t.state.name for t in trials}
    assert states[killed] == "FAIL" and list(states.values()).count("FAIL") == 1
    (retry,) = _retries_of(trials, killed)
    assert retry.state.name in ("COMPLETE", "PRUNED")
    assert trials[killed].params.items() <= retry.params.items()  # what it had drawn before it was killed
    assert not {"RUNNING", "WAITING"} & set(states.values())
    assert _csv_states(out / "trials.csv") == [states[n] for n in sorted(states)]
    record = json.loads((out / "dobc.json").read_text())
    assert record["study"]["trials"]["fail"] == 1 and (out / "dobc_study.png").is_file()
    # The planned end, one trial and the outputs: on one host the owner's pid tells at once that it is
    # gone (no heartbeat grace), and the kernel drops the journal's lock the worker may have held.
    assert wall < timeout + 20
    assert "acquire the lock" not in stderr and "waiting for the lock" not in stderr
    # The same study again: nothing of the dead worker is left to wait for.
    started = time.time()
    again = subprocess.run([*base, "--n-trials", "2", "--timeout", "0"], cwd=REPO, env=ENV, capture_output=True,
                           text=True, timeout=120)  # fmt: skip
    assert again.returncode == 0, again.stderr[-3000:]
    assert f"pid {pid})" not in again.stderr and time.time() - started < 60
    assert len(_trials(storage_of, name)) == len(trials) + 2


@pytest.mark.slow
def test_agents_tune_a_killed_workers_trial_trains_again(tmp_path):
    """agents.tune: a killed worker's trial is failed, and its retry (a new trial with the same
    hyperparameters) trains from its first step in its own directory, trials/<number>; the dead
    trial's directory keeps what it had written."""
    out, name = tmp_path / "study", "ppo-dobc-tuned-setpoint"
    cmd = [sys.executable, "-m", "agents.tune", "--smoke", "--n-workers", "2", "--n-trials", "4", "--out", str(out)]
    started = time.time()
    proc = _start(cmd, tmp_path / "logs")
    try:
        killed, pid = _kill_a_worker_mid_trial(lambda: _journal(out), name, proc, 150)
    finally:
        stdout, stderr = _finish(proc, tmp_path / "logs", 300)
    wall = time.time() - started
    assert proc.returncode == 1, stderr[-3000:]
    assert "Traceback" not in stderr, stderr[-3000:]
    assert f"trial {killed}: its worker (pid {pid}) has exited: failed, and retried once as trial " in stderr
    trials = _trials(lambda: _journal(out), name)
    (retry,) = _retries_of(trials, killed)
    assert retry.state.name in ("COMPLETE", "PRUNED") and trials[killed].params.items() <= retry.params.items()
    assert (out / "trials" / f"{retry.number:04d}" / "eval.csv").is_file()
    assert not {"RUNNING", "WAITING"} & {t.state.name for t in trials}
    assert _csv_states(out / "trials.csv") == [t.state.name for t in sorted(trials, key=lambda t: t.number)]
    assert (out / "best.json").is_file()
    assert wall < 240


# ---------------------------------------------------------------------------------------------
# The database server restarted, stopped, gone.


@pytest.mark.slow
def test_a_server_restart_and_a_30_s_stop_cost_no_trial_and_no_traceback(tmp_path, postgres):
    out, name, timeout = tmp_path / "study", "restarted", 40
    cmd = [sys.executable, "-m", "baselines.tune", *SHORT, "--n-trials", "3000", "--timeout", str(timeout),
           "--n-workers", "2", "--storage", postgres.url, "--study-name", name, "--storage-retry-s", "60",
           "--out", str(out)]  # fmt: skip

    def storage():
        return study_tools.open_storage(postgres.url, quiet=True)

    def finished(at_least: int, limit_s: float) -> dict:
        end = time.time() + limit_s
        while time.time() < end:
            trials = _trials(storage, name) or []
            done = {t.number: (t.state.name, t.value) for t in trials if t.state.is_finished()}
            if len(done) >= at_least:
                return done
            assert proc.poll() is None, "the tuner ended early"
            time.sleep(0.3)
        pytest.fail(f"fewer than {at_least} finished trials after {limit_s} s")

    started = time.time()
    proc = _start(cmd, tmp_path / "logs")
    try:
        before = finished(2, 90)
        postgres.restart()  # pg_ctl restart -m fast: every connection ended, the server down for a moment
        before = finished(len(before) + 2, 60)
        postgres.stop()
        time.sleep(30)
        postgres.start()
    finally:
        stdout, stderr = _finish(proc, tmp_path / "logs", 240)
    wall = time.time() - started
    assert proc.returncode == 0, stderr[-3000:]
    assert "Traceback" not in stderr and "Caught an error" not in stderr, stderr[-3000:]
    assert "does not answer" in stderr and "retrying for up to 60 s" in stderr and "answers again" in stderr
    trials = _trials(storage, name)
    after = {t.number: (t.state.name, t.value) for t in trials}
    assert {n: after[n] for n in before} == before  # every trial finished before the stop is kept as it was
    assert {s for s, _ in after.values()} <= {"COMPLETE", "PRUNED"}  # none failed, none left running
    assert _csv_states(out / "trials.csv") == [after[n][0] for n in sorted(after)]
    assert json.loads((out / "dobc.json").read_text())["study"]["trials"] == study_tools.counts(
        optuna.load_study(study_name=name, storage=storage())
    )
    assert wall < timeout + 30 + 40


@pytest.mark.slow
def test_a_server_gone_beyond_the_retry_time_stops_with_the_outputs_and_the_same_command_resumes(tmp_path, postgres):
    out, name = tmp_path / "study", "gone"
    base = [sys.executable, "-m", "baselines.tune", *SHORT, "--n-workers", "2", "--storage", postgres.url,
            "--study-name", name, "--storage-retry-s", "5", "--out", str(out)]  # fmt: skip
    started = time.time()
    proc = _start([*base, "--n-trials", "3000", "--timeout", "120"], tmp_path / "logs")
    try:
        end = time.time() + 90
        while len([t for t in _trials(lambda: study_tools.open_storage(postgres.url, quiet=True), name) or []
                   if t.state.is_finished()]) < 3:  # fmt: skip
            assert time.time() < end and proc.poll() is None
            time.sleep(0.3)
        time.sleep(4)  # the parent reads the study every 3 s: the outputs then hold these 3 trials
        stopped_at = time.time()
        postgres.stop()
    finally:
        stdout, stderr = _finish(proc, tmp_path / "logs", 120)
    assert proc.returncode == study_tools.EXIT_STORAGE_UNAVAILABLE, stderr[-3000:]
    assert time.time() - stopped_at < 5 + 30  # the retry time, a trial's end, the outputs
    assert "Traceback" not in stderr, stderr[-3000:]
    lines = [line for line in stderr.splitlines() if "has not answered for 5 s" in line]
    assert len(lines) == 1 and "stopped; the outputs are those of the" in lines[0], stderr[-3000:]
    assert "the same command resumes the study once the storage answers" in lines[0]
    listed = _csv_states(out / "trials.csv")
    assert len([s for s in listed if s in ("COMPLETE", "PRUNED")]) >= 3 and (out / "dobc.json").is_file()
    postgres.start()
    again = subprocess.run([*base, "--n-trials", "2", "--timeout", "0"], cwd=REPO, env=ENV, capture_output=True,
                           text=True, timeout=180)  # fmt: skip
    assert again.returncode == 0, again.stderr[-3000:]
    assert "Traceback" not in again.stderr
    trials = _trials(lambda: study_tools.open_storage(postgres.url, quiet=True), name)
    failed = [t.number for t in trials if t.state.name == "FAIL"]  # the trials the stopped workers ran
    assert all(len(_retries_of(trials, n)) == 1 for n in failed)
    assert all(f"trial {n}: its worker (pid " in again.stderr for n in failed)
    assert not {"RUNNING", "WAITING"} & {t.state.name for t in trials}
    assert len(_csv_states(out / "trials.csv")) == len(trials) >= len(listed)
    assert time.time() - started < 240


def test_a_server_that_is_not_there_at_the_start_is_named_at_once(tmp_path):
    pytest.importorskip("psycopg2")
    url = f"postgresql://postgres@127.0.0.1:{free_port()}/postgres"
    started = time.time()
    with pytest.raises(SystemExit, match=r"cannot open the study storage postgresql://.*Connection refused"):
        tune.main(["--smoke", "--no-progress", "--storage", url, "--out", str(tmp_path / "run")])
    assert time.time() - started < 15  # not the retry time: a wrong URL or a server not started is named
    assert not (tmp_path / "run" / study_tools.STUDY_RECORD).exists()


# ---------------------------------------------------------------------------------------------
# The owner records of a journal's running trials.


def _running_trial(out: Path, name: str, owner: dict) -> int:
    """A running trial in the study of out (as a worker's ask() makes it), with an owner record."""
    trial = optuna.load_study(study_name=name, storage=_journal(out)).ask()
    trial.suggest_float("xy_omega", *tune.SEARCH_SPACE["xy_omega"][:2], log=True)  # a parameter drawn already
    trial.set_user_attr("owner", {**owner, "trial": trial.number})
    return trial.number


def _exited_process() -> dict:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    record = {"pid": child.pid, "start": study_tools._process(child.pid)[1]}
    child.wait()
    return record


def test_the_next_command_fails_a_dead_workers_trial_at_once_and_runs_its_retry(tmp_path, capfd):
    out = tmp_path / "study"
    assert tune.main(["--smoke", "--no-progress", "--n-trials", "1", "--out", str(out)]) == 0
    me = study_tools.this_process()
    dead = _running_trial(out, "dobc-gains", {**me, **_exited_process(), "beat": time.time()})
    capfd.readouterr()
    started = time.time()
    assert tune.main(["--smoke", "--no-progress", "--n-trials", "1", "--out", str(out)]) == 0
    err = capfd.readouterr().err
    assert f"trial {dead}: its worker (pid " in err and "has exited: failed, and retried once as trial 2" in err
    assert "waiting for" not in err and time.time() - started < 30
    trials = optuna.load_study(study_name="dobc-gains", storage=_journal(out)).trials
    assert [t.state.name for t in trials] == ["COMPLETE", "FAIL", "COMPLETE"]  # the retry is this command's trial
    assert trials[2].system_attrs["retry_history"] == [1]
    assert trials[2].params["xy_omega"] == trials[1].params["xy_omega"]  # retried with what it had drawn


def test_owner_records_tell_a_gone_worker_from_a_live_one(tmp_path):
    """Same host: the pid's process and start time (a reused pid is not the owner; a zombie is gone);
    another host: the beat's age against GRACE_S in a journal, Optuna's heartbeat in an RDB; no record:
    the trial's age in a journal."""
    me = study_tools.this_process()
    now = time.time()
    sleeper = subprocess.Popen(["sleep", "60"])
    zombie = subprocess.Popen([sys.executable, "-c", "pass"])
    try:
        live = {**me, "pid": sleeper.pid, "start": study_tools._process(sleeper.pid)[1], "beat": now}
        zombie_record = {**me, "pid": zombie.pid, "start": study_tools._process(zombie.pid)[1], "beat": now}
        deadline = time.time() + 10
        while study_tools._process(zombie.pid)[0] != "Z" and time.time() < deadline:
            time.sleep(0.05)
        elsewhere = {"host": "elsewhere", "boot": "x", "pid": 1, "start": 1}
        cases = [
            (live, 0, False, None),
            ({**live, "start": live["start"] + 1}, 0, False, "the pid is another process's"),
            ({**me, **_exited_process(), "beat": now}, 0, False, "has exited"),
            (zombie_record, 0, False, "has exited"),
            ({**elsewhere, "beat": now - 10}, 0, False, None),
            ({**elsewhere, "beat": now - study_tools.GRACE_S - 5}, 0, False, "has not beaten for"),
            ({**elsewhere, "beat": now - study_tools.GRACE_S - 5}, 0, True, None),  # RDB: Optuna's heartbeat
            (None, study_tools.GRACE_S + 5, False, "no worker recorded for it"),
            (None, 5, False, None),
            (None, study_tools.GRACE_S + 5, True, None),
        ]
        for record, age, heartbeat, expected in cases:
            attrs = {} if record is None else {"owner": {**record, "trial": 7}}
            trial = optuna.trial.FrozenTrial(
                number=7, state=RUNNING, value=None, datetime_start=datetime.now() - timedelta(seconds=age),
                datetime_complete=None, params={}, distributions={}, user_attrs=attrs, system_attrs={},
                intermediate_values={}, trial_id=7,
            )  # fmt: skip
            found = study_tools._owner_gone(trial, now, heartbeat)
            assert (found is None) if expected is None else (expected in (found or "")), (record, age, found)
        inherited = optuna.trial.FrozenTrial(
            number=8, state=RUNNING, value=None, datetime_start=datetime.now(), datetime_complete=None, params={},
            distributions={}, user_attrs={"owner": {**me, **_exited_process(), "trial": 7, "beat": now}},
            system_attrs={}, intermediate_values={}, trial_id=8,
        )  # fmt: skip
        assert study_tools._owner_gone(inherited, now, False) is None  # a retry's record of the trial it retries
    finally:
        sleeper.kill()
        sleeper.wait()
        zombie.wait()


def test_a_running_trial_in_a_journal_refreshes_its_owner_record(monkeypatch):
    """The beat that tells another host the worker is alive: the owner record rewritten every
    HEARTBEAT_S while the objective runs, and no more once it returned."""

    class Trial:
        number = 3

        def __init__(self) -> None:
            self.records: list = []

        def set_user_attr(self, key, value):
            assert key == "owner"
            self.records.append(dict(value))

    monkeypatch.setattr(study_tools, "HEARTBEAT_S", 0.1)
    trial = Trial()
    assert study_tools.owned(lambda t: time.sleep(0.75) or 1.5, "journal:x")(trial) == 1.5
    beats = [r["beat"] for r in trial.records]
    assert len(beats) >= 4 and beats == sorted(beats) and beats[-1] - beats[0] >= 0.4
    assert all(r["trial"] == 3 and r["pid"] == os.getpid() for r in trial.records)
    done = len(trial.records)
    time.sleep(0.3)
    assert len(trial.records) == done  # the refresh stops with the trial
    rdb = Trial()
    study_tools.owned(lambda t: time.sleep(0.35), "postgresql://x/y")(rdb)
    assert len(rdb.records) == 1  # an RDB trial beats in Optuna's heartbeat table instead


def test_a_trial_of_another_host_is_failed_once_its_beat_is_stale_and_waited_for_while_fresh(
    tmp_path, capfd, monkeypatch
):
    out = tmp_path / "study"
    assert tune.main(["--smoke", "--no-progress", "--n-trials", "1", "--out", str(out)]) == 0
    elsewhere = {"host": "elsewhere", "boot": "x", "pid": 4242, "start": 1}
    stale = _running_trial(out, "dobc-gains", {**elsewhere, "beat": time.time() - study_tools.GRACE_S - 5})
    fresh = _running_trial(out, "dobc-gains", {**elsewhere, "beat": time.time()})
    monkeypatch.setattr(study_tools, "WAIT_S", 2)
    capfd.readouterr()
    started = time.time()
    assert tune.main(["--smoke", "--no-progress", "--n-trials", "1", "--out", str(out)]) == 0
    err = capfd.readouterr().err
    assert f"trial {stale}: its worker on elsewhere (pid 4242) has not beaten for" in err
    assert f"waiting for the running trials {fresh} (elsewhere pid 4242) of other workers to end, at most 2 s" in err
    assert f"trials {fresh} (elsewhere pid 4242) still run after 2 s: not waited for" in err
    assert time.time() - started < 30
    states = [t.state.name for t in optuna.load_study(study_name="dobc-gains", storage=_journal(out)).trials]
    assert states[stale] == "FAIL" and states[fresh] == "RUNNING"  # a live worker's trial is left to it
    assert states.count("COMPLETE") == 2  # trial 0, and the stale trial's retry: this command's one trial


# ---------------------------------------------------------------------------------------------
# The retrying storage, on its own.


class _FlakyStorage:
    """A storage whose get_trial fails with a dropped connection `failures` times."""

    def __init__(self, failures: int) -> None:
        self.failures = failures
        self.calls = 0
        self.sessions_removed = 0

    def get_trial(self, trial_id):
        from sqlalchemy.exc import OperationalError

        self.calls += 1
        if self.calls <= self.failures:
            raise OperationalError("SELECT 1", {}, Exception("server closed the connection unexpectedly"))
        return f"trial {trial_id}"

    def remove_session(self):
        self.sessions_removed += 1


def test_the_retrying_storage_retries_a_dropped_connection_then_gives_up_in_one_line(capfd):
    pytest.importorskip("sqlalchemy")
    storage = study_tools._retrying_storage_class()()
    flaky = _FlakyStorage(failures=2)
    storage._setup(lambda: flaky, "postgresql://user:secret@db/x", retry_s=30, quiet=False, retry_first=False)
    assert storage.get_trial(3) == "trial 3" and flaky.calls == 3 and flaky.sessions_removed == 2
    err = capfd.readouterr().err.splitlines()
    assert len(err) == 2 and err[0] == (
        "the study storage postgresql://user:***@db/x does not answer (server closed the connection unexpectedly); "
        "retrying for up to 30 s (--storage-retry-s)"
    )
    assert err[1] == "the study storage answers again (after 2 s)"  # 0.5 s, then 1 s of backoff
    storage.retry_s = 0.6
    flaky.failures, flaky.calls = 10**6, 0
    started = time.time()
    with pytest.raises(study_tools.StorageUnavailable, match=r"has not answered for 1 s \(server closed"):
        storage.get_trial(3)
    assert 0.5 < time.time() - started < 3
    calls = flaky.calls
    with pytest.raises(study_tools.StorageUnavailable):
        storage.get_trial(3)  # after giving up: one try, no wait
    assert flaky.calls == calls + 1
    flaky.failures = 0
    assert storage.get_trial(4) == "trial 4"  # it answers again: the next outage is retried anew
    with storage.without_waiting():
        flaky.failures, flaky.calls = 1, 0
        with pytest.raises(study_tools.StorageUnavailable):
            storage.get_trial(5)


# ---------------------------------------------------------------------------------------------
# A full disk while the outputs are written.

_ENOSPC_HOOK = """
import errno, os
_fsync, _target = os.fsync, os.environ["UAV_TEST_ENOSPC"]

def fsync(fd):
    if os.path.basename(os.readlink(f"/proc/self/fd/{fd}")).startswith(f".{_target}."):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    return _fsync(fd)

os.fsync = fsync
"""


def _mount_tmpfs(path: Path, size_kb: int) -> bool:
    path.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", str(path)], capture_output=True)
    return done.returncode == 0


@pytest.mark.slow
@pytest.mark.parametrize("disk", ["tmpfs", "injected"])
def test_a_full_disk_while_the_outputs_are_written_is_named_and_the_study_kept(tmp_path, disk):
    """tmpfs: --out on a 1 MiB tmpfs that a file fills to its last 16 KiB (root only), the study in
    a database beside it, so that an output runs out of room; injected: fsync of the plot's
    temporary file raises ENOSPC (a hook in the subprocess's sitecustomize, as a file system that
    reports a full disk at the flush)."""
    out, env = tmp_path / "out", dict(ENV)
    cmd = [sys.executable, "-m", "baselines.tune", "--smoke", "--no-progress", "--out", str(out)]
    if disk == "tmpfs":
        if not _mount_tmpfs(out, 1024):
            pytest.skip("mounting a tmpfs needs root (the injected variant runs instead)")
        filler = out / "filler"
        with filler.open("wb") as fh:
            fh.write(b"\0" * (1024 - 16) * 1024)
        cmd += ["--storage", f"sqlite:///{tmp_path / 'study.db'}"]
    else:
        hook = tmp_path / "hook"
        hook.mkdir()
        (hook / "sitecustomize.py").write_text(_ENOSPC_HOOK)
        env.update(PYTHONPATH=f"{hook}{os.pathsep}{env.get('PYTHONPATH', '')}", UAV_TEST_ENOSPC="dobc_study.png")
    try:
        started = time.time()
        done = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
        assert time.time() - started < 120  # the smoke study's time: nothing waits on the full disk
        assert done.returncode == study_tools.EXIT_OUTPUT_ERROR, done.stderr[-3000:]
        assert "Traceback" not in done.stderr, done.stderr[-3000:]
        (line,) = [line for line in done.stderr.splitlines() if line.startswith("cannot write ")]
        assert "No space left on device; the study 'dobc-gains' keeps its trials {'complete': 4}" in line
        assert "then the same command with --n-trials 0 writes them" in line
        assert not list(out.rglob(".*.tmp"))  # no temporary file left behind
        for name in ("trials.csv", "dobc.json"):  # what was written is whole
            if (out / name).exists() and name.endswith(".json"):
                json.loads((out / name).read_text())
        if disk == "tmpfs":
            filler.unlink()
        else:
            env.pop("UAV_TEST_ENOSPC")
            (hook / "sitecustomize.py").write_text("")
        again = subprocess.run([*cmd, "--n-trials", "0"], cwd=REPO, env=env, capture_output=True, text=True,
                               timeout=300)  # fmt: skip
        assert again.returncode == 0, again.stderr[-3000:]
        assert _csv_states(out / "trials.csv") == ["COMPLETE"] * 4
        assert (out / "dobc.json").is_file() and (out / "dobc_study.png").stat().st_size > 0
    finally:
        if disk == "tmpfs":
            subprocess.run(["umount", str(out)], capture_output=True)


def test_an_output_error_names_the_file_and_the_reason(tmp_path):
    path = tmp_path / "x.json"
    with (
        pytest.raises(study_tools.OutputError, match=f"cannot write {path}: No space left on device"),
        study_tools.output_file(path),
    ):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
