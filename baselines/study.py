"""The Optuna study machinery both tuners share (`baselines.tune`, `agents.tune`).

The storage (a journal file, or an RDB URL whose lost connections are retried), the study in it
and its settings, the one study an output directory holds, the worker processes, signals and
stopping, and the faults a study survives: a trial whose worker is gone is failed and retried
once, a wait says what it waits for and is bounded, an output that cannot be written is named in
one line. The search space and the objective stay in each tuner.

Standard library only at import (optuna and SQLAlchemy load when a study opens), so that the
tuners can load them with Ctrl-C held.
"""

from __future__ import annotations

import contextlib
import json
import logging
import multiprocessing
import multiprocessing.connection
import os
import re
import signal
import socket
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from datetime import datetime
from pathlib import Path

from .rundir import EXIT_OUTPUT_ERROR, OutputError, output_file

__all__ = [
    "EXIT_OUTPUT_ERROR",
    "EXIT_STORAGE_UNAVAILABLE",
    "GRACE_S",
    "HEARTBEAT_S",
    "STORAGE_RETRY_S",
    "STUDY_RECORD",
    "OutputError",
    "StorageUnavailable",
    "StudySnapshot",
    "TuneStop",
    "check_output_dir",
    "check_study_config",
    "counts",
    "create_or_load_study",
    "fail_orphaned_trials",
    "finish_trials",
    "hide_password",
    "open_storage",
    "output_file",
    "owned",
    "quiet_interrupted_trials",
    "record_output_dir",
    "retry_seconds",
    "run_processes",
    "snapshot",
    "study_names",
    "worker_main",
    "worker_seed",
]

STUDY_RECORD = "tuner.json"  # which study a tuner's output directory holds the outputs of
STORAGE_RETRY_S = 120.0  # how long a lost RDB connection is retried (--storage-retry-s)
HEARTBEAT_S = 30  # a running trial's heartbeat: Optuna's in an RDB, its owner record in a journal
GRACE_S = 120  # a heartbeat older than this: the trial's worker is gone
WAIT_S = GRACE_S + HEARTBEAT_S + 60  # the longest wait for other workers' running trials
EXIT_STORAGE_UNAVAILABLE = 75  # EX_TEMPFAIL: the storage did not answer; the same command resumes
OWNER_ATTR = "owner"  # the user attribute of a running trial naming its worker process


def retry_seconds(text: str) -> float:
    """argparse type of --storage-retry-s: a finite number of seconds >= 0."""
    import argparse
    import math

    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a number of seconds >= 0, got {text!r}")
    return value


def say(line: str) -> None:
    """A notice of the study machinery: one line on stderr."""
    print(line, file=sys.stderr, flush=True)


def hide_password(url: str) -> str:
    return re.sub(r"(://[^:/@]+):[^@]*@", r"\1:***@", url)


def counts(study) -> dict:
    """{state name in lower case: number of trials} of a study (or a `StudySnapshot`)."""
    found: dict[str, int] = {}
    for t in study.get_trials(deepcopy=False):
        found[t.state.name.lower()] = found.get(t.state.name.lower(), 0) + 1
    return found


def worker_seed(seed: int, index: int, n_existing: int) -> int:
    """Distinct sampler streams for each worker and each resumed run, so no two draw the same points."""
    import numpy as np

    return int(np.random.SeedSequence([seed, index, n_existing]).generate_state(1)[0])


# ---------------------------------------------------------------------------------------------
# Storage.


class StorageUnavailable(Exception):
    """The study's storage has not answered for the retry time (`open_storage`)."""


def _is_connection_error(exc: BaseException) -> bool:
    """A lost or refused database connection anywhere in the exception's chain (SQLAlchemy's
    OperationalError, InterfaceError, pool timeout, an invalidated connection, a transaction left to
    roll back), which Optuna may have wrapped in a StorageInternalError."""
    try:
        from sqlalchemy import exc as sa
    except ImportError:
        return False
    retryable = (sa.OperationalError, sa.InterfaceError, sa.TimeoutError, sa.PendingRollbackError)
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, retryable) or (isinstance(exc, sa.DBAPIError) and exc.connection_invalidated):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def unavailable_storage_in(exc: BaseException) -> StorageUnavailable | None:
    """The StorageUnavailable in the exception's chain, if any (Optuna may raise another error
    while it handles one)."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, StorageUnavailable):
            return exc
        exc = exc.__cause__ or exc.__context__
    return None


class _Retrying:
    """What the retrying RDB storage adds to the storage it wraps: each call that meets a lost
    connection is tried again (backoff 0.5 s doubling to 8 s) until the storage has been
    unreachable for `retry_s`; then StorageUnavailable, and later calls try once until one
    succeeds. The first call to fail says so in one line, the first to succeed again says how long
    it took (unless quiet). The last list of all of a study's trials read is kept (`snapshot`):
    the outputs a command writes when the storage is gone."""

    def _setup(self, connect: Callable, url: str, retry_s: float, quiet: bool, retry_first: bool) -> None:
        self.url = hide_password(url)
        self.retry_s = float(retry_s)
        self.quiet = quiet
        self.down_since: float | None = None
        self.gave_up = False
        self._once = False  # `without_waiting`
        self._study_ids: dict[str, int] = {}
        self._last_trials: dict[int, list] = {}
        self._lock = threading.Lock()
        self._inner = None
        self._inner = self._retry(connect) if retry_first else connect()

    def _retry(self, call: Callable, name: str = "", args: tuple = (), kwargs: dict | None = None):
        from optuna.exceptions import UpdateFinishedTrialError

        kwargs = kwargs or {}
        delay, lost = 0.5, False
        while True:
            try:
                result = call(*args, **kwargs)
            except Exception as exc:
                if lost and name == "set_trial_state_values" and isinstance(exc, UpdateFinishedTrialError):
                    # The first try may have committed before its connection dropped.
                    state = kwargs.get("state", args[1] if len(args) > 1 else None)
                    if self._inner.get_trial(args[0]).state == state:
                        return True
                if not _is_connection_error(exc):
                    raise
                lost = True
                delay = self._wait(exc, delay)
                if self._inner is not None:
                    with contextlib.suppress(Exception):  # the thread's connection may be left broken
                        self._inner.remove_session()
                continue
            self._answered()
            self._keep(name, args, kwargs, result)
            return result

    def _keep(self, name: str, args: tuple, kwargs: dict, result) -> None:
        if name == "get_study_id_from_name":
            self._study_ids[kwargs.get("study_name", args[0] if args else None)] = result
        elif name == "create_new_study":
            self._study_ids[kwargs.get("study_name", args[1] if len(args) > 1 else None)] = result
        elif name == "get_all_trials" and kwargs.get("states", args[2] if len(args) > 2 else None) is None:
            self._last_trials[kwargs.get("study_id", args[0] if args else None)] = result

    def _wait(self, exc: Exception, delay: float) -> float:
        now = time.monotonic()
        if self._once:  # `without_waiting`: no wait, and no notice (the callers that wait give them)
            raise StorageUnavailable(f"the study storage {self.url} does not answer ({_first_line(exc)})") from None
        with self._lock:
            first = self.down_since is None
            if first:
                self.down_since = now
            waited = now - self.down_since
            if self.gave_up or waited >= self.retry_s:
                self.gave_up = True
                raise StorageUnavailable(
                    f"the study storage {self.url} has not answered for {waited:.0f} s ({_first_line(exc)})"
                ) from None
        if first and not self.quiet:
            say(f"the study storage {self.url} does not answer ({_first_line(exc)}); retrying for up to "
                f"{self.retry_s:.0f} s (--storage-retry-s)")  # fmt: skip
        time.sleep(min(delay, max(0.0, self.retry_s - waited)))
        return min(2 * delay, 8.0)

    def _answered(self) -> None:
        if self.down_since is None:
            return
        with self._lock:  # one line, whichever thread (a worker's heartbeat) answers first
            since, self.down_since, self.gave_up = self.down_since, None, False
        if since is not None and not self.quiet:
            say(f"the study storage answers again (after {time.monotonic() - since:.0f} s)")

    @contextlib.contextmanager
    def without_waiting(self) -> Iterator[None]:
        """Calls in the block try once (a parent's poll must not wait out an outage)."""
        self._once = True
        try:
            yield
        finally:
            self._once = False

    def snapshot(self, study_name: str) -> list:
        """The trials of the study as last listed in full here ([] if never)."""
        return list(self._last_trials.get(self._study_ids.get(study_name), []))

    def record_heartbeat(self, trial_id: int) -> None:
        # Optuna's heartbeat thread: an error there would print a thread traceback; the main
        # thread meets the same outage and stops the worker.
        with contextlib.suppress(StorageUnavailable):
            self._retry(self._inner.record_heartbeat, "record_heartbeat", (trial_id,))


_RETRYING_CLASS = None


def _retrying_storage_class():
    """The RDB storage with retries: a `BaseStorage` (and heartbeat) delegating every method to an
    `RDBStorage` through `_Retrying._retry`. Built on first use, so that this module imports
    without optuna."""
    global _RETRYING_CLASS
    if _RETRYING_CLASS is not None:
        return _RETRYING_CLASS
    import abc

    from optuna.storages import BaseStorage
    from optuna.storages._heartbeat import BaseHeartbeat  # Optuna's heartbeat needs this base

    def delegate(name: str):
        def method(self, *args, **kwargs):
            return self._retry(getattr(self._inner, name), name, args, kwargs)

        method.__name__ = method.__qualname__ = name
        return method

    names = {n for n in dir(BaseStorage) if not n.startswith("_")} | set(BaseHeartbeat.__abstractmethods__)
    namespace = {n: delegate(n) for n in sorted(names) if n not in vars(_Retrying)}
    cls = type("RetryingRDBStorage", (_Retrying, BaseStorage, BaseHeartbeat), namespace)
    abc.update_abstractmethods(cls)
    _RETRYING_CLASS = cls
    return cls


def _first_line(exc: BaseException) -> str:
    """The first line of the error's message; for a database error, the driver's (Optuna's
    StorageInternalError speaks of invalid data whatever the cause)."""
    seen: set[int] = set()
    cause = exc
    while cause is not None and id(cause) not in seen:
        seen.add(id(cause))
        if getattr(cause, "orig", None) is not None:  # SQLAlchemy's DBAPIError: the driver's exception
            exc = cause.orig
            break
        cause = cause.__cause__ or cause.__context__
    lines = str(exc).strip().splitlines()
    return hide_password(lines[0])[:300] if lines else type(exc).__name__


class _DropFallbackWarning(logging.Filter):
    """Optuna's RDB storage logs a lost connection in a query as "Caught an error from sqlalchemy"
    with the SQL (tens of lines) before it tries another query; the retrying storage says it in one
    line instead."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith("Caught an error from sqlalchemy")


class _JournalLock:
    """The lock of a journal file's appends: an flock on FILE.flock, which the kernel drops when its
    holder dies. (Optuna's default, a symbolic link, stays when a worker is killed while it appends,
    and stalls every other worker for 30 s.) A wait beyond 10 s is said once; a holder that waits
    that long is alive but stopped (a process stopped with SIGSTOP or Ctrl-Z)."""

    def __init__(self, journal: str) -> None:
        self.path = journal + ".flock"
        self._fd: int | None = None

    def acquire(self) -> bool:
        import fcntl

        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        started, delay, told = time.monotonic(), 0.001, False
        try:
            while True:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if not told and time.monotonic() - started > 10:
                        say(f"waiting for the lock of {self.path[: -len('.flock')]}: another process holds it "
                            "(one that is stopped?)")  # fmt: skip
                        told = True
                    time.sleep(delay)
                    delay = min(2 * delay, 0.05)
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd
        return True

    def release(self) -> None:
        import fcntl

        fd, self._fd = self._fd, None
        if fd is not None:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)


_RDB_STORAGES: dict[str, object] = {}  # url -> the process's storage (one engine per database)


def open_storage(url: str, retry_s: float = STORAGE_RETRY_S, reached: bool = False, quiet: bool = False):
    """The Optuna storage of a URL: "journal:<file>" (JournalFileBackend, its appends locked by
    `_JournalLock`), or an RDB URL (one storage per URL and process).

    An RDB storage has Optuna's heartbeat (HEARTBEAT_S, grace GRACE_S: the trial of a worker that
    stopped beating is failed and retried once) and retries a lost connection for `retry_s`
    (`_Retrying`). The first contact fails at once (a wrong URL or a server that is not there is
    named, not waited for) unless `reached` (a worker of a command that reached it).
    """
    import optuna

    if url.startswith("journal:"):
        from optuna.storages.journal import JournalFileBackend

        path = url[len("journal:") :]
        return optuna.storages.JournalStorage(JournalFileBackend(path, lock_obj=_JournalLock(path)))
    if url in _RDB_STORAGES:
        storage = _RDB_STORAGES[url]
        storage.retry_s, storage.quiet = float(retry_s), quiet
        return storage
    logger = logging.getLogger("optuna.storages._rdb.storage")
    if not any(isinstance(f, _DropFallbackWarning) for f in logger.filters):
        logger.addFilter(_DropFallbackWarning())
    engine_kwargs: dict = {"pool_pre_ping": True}
    rdb_url = url
    if url.startswith("postgresql"):
        if url.startswith("postgresql://"):
            # SQLAlchemy >= 2.1 reads a plain postgresql:// as psycopg 3; the tune extra installs psycopg2.
            try:
                import psycopg  # noqa: F401
            except ImportError:
                rdb_url = "postgresql+psycopg2://" + url[len("postgresql://") :]
        # A server that vanished without closing the connection is noticed in about 25 s, not
        # at the operating system's TCP timeout (minutes).
        engine_kwargs["connect_args"] = {"connect_timeout": 10, "keepalives": 1, "keepalives_idle": 10,
                                         "keepalives_interval": 5, "keepalives_count": 3}  # fmt: skip
    with warnings.catch_warnings():
        # Optuna >= 4.9 renamed the callback; both are experimental features (warnings silenced).
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        warnings.simplefilter("ignore", FutureWarning)
        retry = {"heartbeat_stale_trial_callback": _retry_callback()}
        if not hasattr(optuna.storages, "RetryHeartbeatStaleTrialCallback"):
            retry = {"failed_trial_callback": retry["heartbeat_stale_trial_callback"]}

        def connect():
            return optuna.storages.RDBStorage(rdb_url, engine_kwargs=engine_kwargs, heartbeat_interval=HEARTBEAT_S,
                                              grace_period=GRACE_S, **retry)  # fmt: skip

        storage = _retrying_storage_class()()
        storage._setup(connect, url, retry_s, quiet, retry_first=reached)
    _RDB_STORAGES[url] = storage
    return storage


def _retry_callback():
    """Optuna's callback that re-enqueues a failed trial's parameters once."""
    import optuna

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        warnings.simplefilter("ignore", FutureWarning)
        cls = (
            getattr(optuna.storages, "RetryHeartbeatStaleTrialCallback", None)
            or optuna.storages.RetryFailedTrialCallback
        )
        return cls(max_retry=1)


def has_heartbeat(storage: str) -> bool:
    """Whether Optuna's heartbeat covers the trials in the storage of that URL (an RDB's; a
    journal file's trials have their owner records' beat instead)."""
    return not storage.startswith("journal:")


def create_or_load_study(
    storage: str, retry_s: float = STORAGE_RETRY_S, reached: bool = False, quiet: bool = False, **kwargs
):
    """`optuna.create_study(load_if_exists=True)` on the storage of a URL; SystemExit naming the
    storage (its password hidden) when it cannot be opened or read: a corrupt journal line, a
    server that does not answer, an unknown URL scheme."""
    import optuna

    def create():
        opened = open_storage(storage, retry_s, reached, quiet)
        return optuna.create_study(storage=opened, load_if_exists=True, **kwargs)

    return _in_storage(storage, create)


def study_names(storage: str, retry_s: float = STORAGE_RETRY_S) -> list[str]:
    """The names of the studies a storage holds (SystemExit as `create_or_load_study`)."""
    import optuna

    return _in_storage(
        storage, lambda: [s.study_name for s in optuna.get_all_study_summaries(open_storage(storage, retry_s))]
    )


def _in_storage(storage: str, call):
    try:
        return call()
    except StorageUnavailable:
        raise
    except Exception as exc:  # optuna's and SQLAlchemy's errors have no common base (RecursionError included)
        raise SystemExit(
            f"cannot open the study storage {hide_password(storage)}: {type(exc).__name__}: {_first_line(exc)}"
        ) from None


def check_study_config(study, config: dict, name: str, storage: str):
    """Record `config` on a new study; refuse a study made with another, naming what differs."""
    wanted = json.loads(json.dumps(config))
    found = study.user_attrs.get("config")
    if found is None:
        study.set_user_attr("config", wanted)
    elif found != wanted:
        changed = sorted(k for k in wanted if found.get(k) != wanted[k])
        raise SystemExit(
            f"study {name!r} in {hide_password(storage)} was made with other settings ({', '.join(changed)}); "
            "use another --study-name or --out"
        )
    return study


class StudySnapshot:
    """The trials of a study as last read, for outputs written when the storage is gone: the
    `get_trials` and `trials` of an `optuna.Study`."""

    def __init__(self, trials: list) -> None:
        self._trials = list(trials)

    @property
    def trials(self) -> list:
        return list(self._trials)

    def get_trials(self, deepcopy: bool = True, states=None) -> list:
        return [t for t in self._trials if states is None or t.state in states]


def snapshot(storage: str, study_name: str) -> StudySnapshot:
    """The study's trials as the RDB storage of that URL last listed them in this process (none
    for a journal file, which does not go away)."""
    opened = _RDB_STORAGES.get(storage)
    return StudySnapshot(opened.snapshot(study_name) if opened is not None else [])


def without_waiting(storage: str):
    """A block whose calls to the RDB storage of that URL try once (`_Retrying.without_waiting`)."""
    opened = _RDB_STORAGES.get(storage)
    return opened.without_waiting() if opened is not None else contextlib.nullcontext()


# ---------------------------------------------------------------------------------------------
# One study per output directory.


def _storage_key(storage: str) -> str:
    """The storage as the record compares it: a journal file by its resolved path (a relative
    --out from another directory, `a/../a` or a link name the same file), a URL without password."""
    if storage.startswith("journal:"):
        return "journal:" + str(Path(storage[len("journal:") :]).resolve())
    return hide_password(storage)


def check_output_dir(out: Path, tool: str, study_name: str, storage: str, outputs: tuple[str, ...]) -> dict:
    """Whether `out` can hold this study's outputs; SystemExit naming why not: it holds another
    study's outputs (its tuner.json names that study), or a user's files among `outputs` and no
    record of a study. A directory of an earlier version (a study journal, no record) is taken
    when its journal holds no other study. Returns the record to write (`record_output_dir`) once
    the study is open: a command that fails before (a storage that does not open, a --plot-only
    study that does not exist) leaves no record that would refuse the corrected command."""
    record = out / STUDY_RECORD
    this = {"tool": tool, "study_name": study_name, "storage": _storage_key(storage)}
    if record.exists():
        try:
            held = json.loads(record.read_bytes()[: 2**16].decode("utf-8")) if record.is_file() else None
        except (OSError, UnicodeDecodeError, ValueError):
            held = None
        if not isinstance(held, dict) or not {"tool", "study_name", "storage"} <= set(held):
            raise SystemExit(f"{record} is not a tuner's record of its study; choose another --out")
        if {k: held[k] for k in this} != this:
            raise SystemExit(
                f"{out} holds the outputs of study {held['study_name']!r} ({held['tool']}, storage "
                f"{held['storage']}), which this command's study {study_name!r} ({tool}, storage "
                f"{this['storage']}) would replace; choose another --out"
            )
        return this
    journal = out / "study.journal"
    earlier = storage == f"journal:{journal}" and journal.exists()
    if earlier:
        names = study_names(storage)
        if any(name != study_name for name in names):
            raise SystemExit(f"{journal} holds the studies {names}, and {out} has no record of which one its "
                             f"outputs are; choose another --out for study {study_name!r}")  # fmt: skip
    else:
        held = [name for name in outputs if (out / name).exists()]
        if held:
            raise SystemExit(f"{out} holds no study (no {STUDY_RECORD}) but holds {', '.join(held)}, which the "
                             "tuner would replace; choose another --out")  # fmt: skip
    return this


def record_output_dir(out: Path, record: dict) -> None:
    """Write the record `check_output_dir` returned (after the study opened), if not there yet."""
    from uav_payload_env.io import atomic_write_text

    path = out / STUDY_RECORD
    if not path.exists():
        with output_file(path):
            atomic_write_text(path, json.dumps(record, indent=2) + "\n")


# ---------------------------------------------------------------------------------------------
# Running trials and their owners.


def _boot_id() -> str | None:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return None


def _process(pid: int) -> tuple[str, int] | None:
    """(state letter, start time in clock ticks since boot) of a live process, None if there is
    none. Without /proc (not Linux) only whether the pid exists is known: ("?", -1)."""
    if not Path("/proc/self/stat").exists():
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return None
        except PermissionError:  # another user's process
            pass
        return ("?", -1)
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()  # after "pid (name) ": the name may hold spaces
    return fields[0], int(fields[19])


def this_process() -> dict:
    """The owner record of this process: host name, boot id, pid and the pid's start time (so that
    a pid reused by another process is not taken for the owner)."""
    pid = os.getpid()
    found = _process(pid)
    return {"host": socket.gethostname(), "boot": _boot_id(), "pid": pid, "start": None if found is None else found[1]}


def _owner_gone(trial, now: float, heartbeat: bool) -> str | None:
    """Why the running trial's worker is gone, or None while it may be alive.

    Same host (host name and boot id): its pid is not alive, a zombie, or has another start time.
    Another host: its owner record's beat (journal; an RDB's trials are Optuna's heartbeat's) is
    older than GRACE_S. A trial with no owner record for it (the moment between its creation and
    the record, or an earlier version of the tuners): in a journal, started more than GRACE_S ago.
    """
    record = trial.user_attrs.get(OWNER_ATTR)
    if not isinstance(record, dict) or record.get("trial") != trial.number:
        if heartbeat or trial.datetime_start is None:
            return None
        age = (datetime.now() - trial.datetime_start).total_seconds()
        return f"no worker recorded for it, started {age:.0f} s ago" if age > GRACE_S else None
    me = this_process()
    if record.get("host") == me["host"] and record.get("boot") == me["boot"]:
        pid = record.get("pid")
        found = _process(pid) if isinstance(pid, int) else None
        if found is None or found[0] in ("Z", "X"):
            return f"its worker (pid {pid}) has exited"
        if record.get("start") is not None and found[1] not in (-1, record["start"]):
            return f"its worker (pid {pid}) has exited and the pid is another process's"
        return None
    if heartbeat:
        return None
    age = now - float(record.get("beat", 0.0))
    if age > GRACE_S:
        return f"its worker on {record.get('host')} (pid {record.get('pid')}) has not beaten for {age:.0f} s"
    return None


def owned(objective: Callable, storage: str) -> Callable:
    """`objective` that first records its trial's owner (`this_process()`, the trial number and
    the time: the user attribute "owner"), and, in a storage without Optuna's heartbeat (a
    journal), refreshes that record every HEARTBEAT_S while the trial runs."""
    beat = not has_heartbeat(storage)

    def run(trial):
        record = {**this_process(), "trial": trial.number, "beat": time.time()}
        trial.set_user_attr(OWNER_ATTR, record)
        if not beat:
            return objective(trial)
        stop = threading.Event()

        def refresh() -> None:
            while not stop.wait(HEARTBEAT_S):
                try:
                    trial.set_user_attr(OWNER_ATTR, {**record, "beat": time.time()})
                except Exception:  # the trial ended, or the storage failed: the main thread says so
                    return

        thread = threading.Thread(target=refresh, name=f"owner-heartbeat-{trial.number}", daemon=True)
        thread.start()
        try:
            return objective(trial)
        finally:
            stop.set()
            thread.join()

    return run


def fail_orphaned_trials(study, storage: str, quiet: bool = False) -> list[int]:
    """Fail every running trial whose worker is gone (`_owner_gone`; in an RDB storage also those
    whose Optuna heartbeat is older than GRACE_S) and retry each once (a waiting trial with its
    parameters, Optuna's retry callback); one line per trial failed here. Returns their numbers.
    Another process failing the same trial first is no error: each trial is retried once."""
    import optuna
    from optuna.exceptions import UpdateFinishedTrialError
    from optuna.trial import TrialState

    heartbeat = has_heartbeat(storage)
    running = [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.RUNNING]
    failed = []
    now = time.time()
    for trial in running:
        reason = _owner_gone(trial, now, heartbeat)
        if reason is None:
            continue
        try:
            study.tell(trial.number, state=TrialState.FAIL)
        except (UpdateFinishedTrialError, ValueError):  # another process failed (or finished) it first
            continue
        frozen = next(t for t in study.get_trials(deepcopy=False) if t.number == trial.number)
        _retry_callback()(study, frozen)
        failed.append(trial.number)
        if not quiet:
            say(f"trial {trial.number}: {reason}: {_failed_and(study, trial.number)}")
    if heartbeat:
        before = {t.number for t in running if t.number not in failed}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            optuna.storages.fail_stale_trials(study)
        still = {t.number for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))}
        for number in sorted(before - still):
            state = next(t.state for t in study.get_trials(deepcopy=False) if t.number == number)
            if state == TrialState.FAIL:
                failed.append(number)
                if not quiet:
                    say(f"trial {number}: its worker's heartbeat stopped more than {GRACE_S} s ago: "
                        f"{_failed_and(study, number)}")  # fmt: skip
    return failed


def _failed_and(study, number: int) -> str:
    """What became of a failed trial: its retry, or none (a retry is not retried)."""
    for t in study.get_trials(deepcopy=False):
        if t.system_attrs.get("retry_history", [None])[-1] == number:
            return f"failed, and retried once as trial {t.number}"
    return "failed (a retry already: not retried again)"


def waiting_retries(study) -> list[int]:
    """The numbers of the study's waiting retries of failed trials."""
    from optuna.trial import TrialState

    return [t.number for t in study.get_trials(deepcopy=False, states=(TrialState.WAITING,))
            if "failed_trial" in t.system_attrs]  # fmt: skip


def finish_trials(study, storage: str, run: Callable[[int], None] | None, wait: bool, quiet: bool = False) -> None:
    """After a worker's budget: fail the trials whose worker is gone and run their retries
    (`run(n)` runs n trials; None after a stop: they wait for the next command), then, with `wait`,
    wait for the other workers' running trials (bounded by WAIT_S in all, and said), running the
    retries that appear meanwhile. So no trial of a dead worker is left undone while a worker of
    the study is still there, and the study is finished when the worker reports on it."""
    from optuna.trial import TrialState

    end = time.monotonic() + WAIT_S
    told = False
    while True:
        fail_orphaned_trials(study, storage, quiet=quiet)
        retries = waiting_retries(study)
        if retries and run is not None:
            if not quiet:
                say(f"running the retries {retries} of trials whose worker is gone")
            run(len(retries))
            continue
        running = study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
        if not wait or not running:
            return
        names = ", ".join(f"{t.number} ({_owner_name(t)})" for t in running[:4]) + (" ..." if len(running) > 4 else "")
        left = end - time.monotonic()
        if left <= 0:
            if not quiet:
                say(f"trials {names} still run after {WAIT_S} s: not waited for")
            return
        if not told and not quiet:
            say(f"waiting for the running trials {names} of other workers to end, at most {left:.0f} s")
            told = True
        time.sleep(min(0.5, left))


def _owner_name(trial) -> str:
    record = trial.user_attrs.get(OWNER_ATTR)
    if isinstance(record, dict) and record.get("trial") == trial.number:
        return f"{record.get('host')} pid {record.get('pid')}"
    return "worker not recorded"


# ---------------------------------------------------------------------------------------------
# Signals, workers.


class TuneStop:
    """SIGINT and SIGTERM in a tuner (`installed()` makes `handle` their handler).

    While trials run, the first signal asks the study to stop after its running trial
    (`callback`, an Optuna callback; `agents.tune` stops a trial's training at its checkpoint
    instead), so every trial it records is whole and the outputs are written from them; a second
    signal raises KeyboardInterrupt at once. Once the trials are over (`trials_over`, while the
    outputs are written) a signal raises KeyboardInterrupt at once. A parent of worker processes
    (`run_processes`) forwards every signal to its live workers as SIGTERM and never raises while
    one runs: the workers, which ignore SIGINT, stop their trials and exit, and the parent writes
    the outputs after them.
    """

    def __init__(self, quiet: bool = False) -> None:
        self.requested = False
        self.trials_over = False
        self.quiet = quiet  # workers: the parent prints the one message
        self.children: list = []  # live worker processes (run_processes)

    def handle(self, signum: int, frame: object) -> None:
        alive = [proc for proc in self.children if proc.is_alive()]
        for proc in alive:
            with contextlib.suppress(OSError):  # it may have exited since
                os.kill(proc.pid, signal.SIGTERM)
        if alive:
            if not self.requested and not self.quiet:
                os.write(2, b"\nstopping the workers after their running trials (again: at once)\n")
            self.requested = True
            return
        if self.requested or self.trials_over:
            raise KeyboardInterrupt
        self.requested = True
        if not self.quiet:
            os.write(2, b"\nstopping after the running trial (Ctrl-C again: at once)\n")

    def callback(self, study, trial) -> None:
        if self.requested:
            study.stop()

    @contextlib.contextmanager
    def installed(self, signums: tuple = (signal.SIGINT, signal.SIGTERM)):
        """`handle` as the handler of `signums` for the block, on the main thread (elsewhere no
        handler can be set: the block runs with the handlers it has). A signal the process ignores
        (SIG_IGN: `nohup`, a worker's SIGINT) stays ignored."""
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        chosen = [s for s in signums if signal.getsignal(s) != signal.SIG_IGN]
        previous = {s: signal.signal(s, self.handle) for s in chosen}
        try:
            yield self
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)


class _DropInterruptedTrialLog(logging.Filter):
    """Optuna logs a trial that a KeyboardInterrupt (or `exceptions`) ended as failed, with the
    exception's traceback; the tuners print one line of their own for it instead."""

    def __init__(self, exceptions: tuple = ()) -> None:
        super().__init__()
        self.exceptions = (KeyboardInterrupt, StorageUnavailable, *exceptions)
        self.dropped: set[str] = set()  # "Trial N" of the records dropped

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        trial = " ".join(message.split()[:2])  # "Trial 7"
        if record.exc_info and isinstance(record.exc_info[1], self.exceptions):
            self.dropped.add(trial)
            return False
        # Optuna's second line of the same failure, "Trial N failed with value None.", has no exc_info.
        return not (trial in self.dropped and " failed with value " in message)


def quiet_interrupted_trials(*exceptions: type[BaseException]) -> None:
    """Drop Optuna's failed-trial log record (with its traceback) for trials a signal or a lost
    storage ended."""
    logger = logging.getLogger("optuna.study._optimize")
    logger.filters = [f for f in logger.filters if not isinstance(f, _DropInterruptedTrialLog)]
    logger.addFilter(_DropInterruptedTrialLog(exceptions))


def _describe_exit(code: int | None) -> str:
    if code is not None and code < 0:
        with contextlib.suppress(ValueError):
            return f"was killed by {signal.Signals(-code).name}"
    return f"exited with status {code}"


def run_processes(target, arguments: list[tuple], stop: TuneStop | None = None, on_exit=None, poll=None,
                  poll_s: float = 3.0) -> list[int]:  # fmt: skip
    """Run target(*args) for each args in its own spawned process; returns their exit codes.

    The workers start with SIGINT ignored (a terminal's Ctrl-C reaches the whole process group):
    `stop`, installed in this process, forwards each signal to them as SIGTERM, which a worker
    takes as `worker_main` says. A worker that ends otherwise than with 0, 130 or
    EXIT_STORAGE_UNAVAILABLE (or -SIGTERM after a stop) is named in one line as it ends, and
    `on_exit()` is called then (the tuners fail its running trial at once); `poll()` every
    `poll_s` while they run (the tuners read the study, for the outputs of a storage that goes)."""
    context = multiprocessing.get_context("spawn")
    procs = [context.Process(target=target, args=args) for args in arguments]
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main_thread else None
    try:
        for proc in procs:
            proc.start()  # the spawned interpreter keeps SIGINT ignored
    finally:
        if main_thread:
            signal.signal(signal.SIGINT, signal.SIG_DFL if previous is None else previous)
    if stop is not None:
        stop.children = procs
    try:
        pending = list(procs)
        while pending:
            multiprocessing.connection.wait([p.sentinel for p in pending], timeout=poll_s)
            for proc in [p for p in pending if not p.is_alive()]:
                proc.join()
                pending.remove(proc)
                stopped = stop is not None and stop.requested and proc.exitcode == -signal.SIGTERM
                if proc.exitcode not in (0, 130, EXIT_STORAGE_UNAVAILABLE) and not stopped:
                    say(f"worker {procs.index(proc)} (pid {proc.pid}) {_describe_exit(proc.exitcode)}")
                    if on_exit is not None:
                        on_exit()
            if pending and poll is not None:
                poll()
    finally:
        if stop is not None:
            stop.children = []
    return [proc.exitcode for proc in procs]


def worker_main(run, *args) -> None:
    """A spawned worker's body, run(*args) with SIGINT ignored (its parent forwards signals as
    SIGTERM, whose handler `run` sets); a KeyboardInterrupt from it exits with 130, a storage that
    stopped answering with EXIT_STORAGE_UNAVAILABLE, quietly (the parent says so)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        run(*args)
    except KeyboardInterrupt:
        sys.exit(130)
    except StorageUnavailable:
        sys.exit(EXIT_STORAGE_UNAVAILABLE)
    except OutputError as exc:
        say(str(exc))
        sys.exit(EXIT_OUTPUT_ERROR)
