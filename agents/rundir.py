"""Output directories that one process owns and that a kill cannot leave half-written.

- `RunLock`: an exclusive `fcntl.flock` on `DIR/.lock`, held for the life of the process that
  writes `DIR` (train.py's run directory, benchmark.py's `--out`). A second writer is refused with
  a message naming the process that holds the lock. The kernel drops the lock when the holder
  dies, so a killed run never leaves a stale lock behind.
- `write_unit`: a set of files that belong together (a model and its normalization statistics)
  written as one directory: into `NAME.new/`, completed by a `COMPLETE` marker written last, then
  renamed into place. `recover_units` (called when a run starts or resumes) finishes or discards
  whatever a kill left: at every instant either the old unit or the new one is complete on disk.
- `clean_temporary_files`: removes the `.NAME.*.tmp` files that an atomic write killed half-way
  leaves (`uav_payload_env.io.atomic_write_bytes`).
- `StopControl`: what SIGINT and SIGTERM do to a run (train.py): a clean stop at the next step while
  SB3 learns, a KeyboardInterrupt elsewhere, and nothing until the end of a `deferred()` block
  (imports of native libraries, which an exception raised half-way can leave able to abort the
  process). `import_held` does the same for the imports of the tools without a StopControl of
  their own (benchmark.py, agents.tune).
- `CompileWatch`: a notice when numba is about to compile (a first run), and the time it spent, which
  the tools leave out of their time-left estimates.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import fcntl
import importlib
import os
import shutil
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

__all__ = [
    "CompileWatch",
    "DefaultsHelpFormatter",
    "NotedInterrupt",
    "RunLock",
    "RunLockedError",
    "StopControl",
    "clean_temporary_files",
    "import_held",
    "invoked_as",
    "output_directory",
    "quiet_interrupt",
    "recover_units",
    "thread_count",
    "write_unit",
]

_COMPLETE = "COMPLETE"


class StopControl:
    """Shared by the signal handler and the trainer: a stop request, and whether SB3 is learning.

    `handle_signal` is the SIGINT and SIGTERM handler (`installed()` sets it). While SB3 learns
    (`in_learn`), the first signal only sets `stop_requested`; the step callback then ends learn()
    and the trainer stops at its last checkpoint. Inside a `deferred()` block the first signal only
    sets `stop_requested`, and the end of the outermost block raises KeyboardInterrupt (outside
    learn(), and unless the block ends with an exception of its own, which then wins); a second
    signal there ends the process at once with exit status 130 (`os._exit`: nothing unwinds through
    the import, so an import that hangs can still be stopped with Ctrl-C twice). Anywhere else, and
    at a second signal during learn(), the handler raises KeyboardInterrupt at once.

    Why `deferred()`: a KeyboardInterrupt raised while a native library imports can escape through
    C++ that cannot pass it on. `import torch` then dies with "terminate called after throwing an
    instance of 'pybind11::error_already_set' what(): KeyboardInterrupt" and SIGABRT (exit -6): CI
    hit it on 2026-12-18. Of 300 SIGINTs at random times during a bare `import torch` on this
    machine (`python tools/sigint_import.py --tries 300`), 2 aborted the process and 2 left numpy
    half-imported ("ImportError: cannot load module more than once per process"). Imports take
    seconds, so holding a signal until they end costs little; train.py wraps its imports of numba,
    torch (with `torch._dynamo`, which torch's optimizers import), stable-baselines3 and its own
    compiled kernels' modules in it.
    """

    def __init__(self) -> None:
        self.stop_requested = False
        self.in_learn = False
        self._deferring = 0
        self._held = False  # a signal came inside a deferred block
        # Called with (eval row, baseline IAE) after each evaluation (agents.tune: pruning).
        self.on_evaluation = None

    def handle_signal(self, signum: int, frame: object) -> None:
        if self._deferring:
            if self._held:
                os.write(2, b"\na second signal while importing: exiting at once\n")
                os._exit(130)
            self._held = self.stop_requested = True
            return
        if self.in_learn and not self.stop_requested:
            self.stop_requested = True
            return
        raise KeyboardInterrupt

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        """Hold SIGINT and SIGTERM until the block ends; at the end of the outermost block raise
        KeyboardInterrupt if one came (outside learn(), where the trainer itself acts on
        `stop_requested`). A second signal inside the block exits at once (status 130)."""
        self._deferring += 1
        try:
            yield
        finally:
            self._deferring -= 1
        if self.stop_requested and not self._deferring and not self.in_learn:
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def installed(self) -> Iterator[StopControl]:
        """`handle_signal` as the SIGINT and SIGTERM handler for the block (main thread only). A
        signal the process ignores (SIG_IGN: `nohup`, a shell's background job) stays ignored."""
        signums = [s for s in (signal.SIGINT, signal.SIGTERM) if signal.getsignal(s) != signal.SIG_IGN]
        previous = {s: signal.signal(s, self.handle_signal) for s in signums}
        try:
            yield self
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)


def import_held(*modules: str) -> None:
    """Import `modules` with SIGINT and SIGTERM held until the last is imported, then raise
    KeyboardInterrupt if one came (`StopControl.deferred`; a second signal exits at once with 130).
    For the command-line tools that take Python's default Ctrl-C otherwise (benchmark.py,
    agents.tune): their Ctrl-C stays a KeyboardInterrupt, but never one inside `import torch`,
    which can abort the process. Off the main thread, where no handler can be set, it imports them
    plainly."""
    if threading.current_thread() is not threading.main_thread():
        for name in modules:
            importlib.import_module(name)
        return
    control = StopControl()
    with control.installed(), control.deferred():
        for name in modules:
            importlib.import_module(name)


class RunLockedError(RuntimeError):
    """Another process is writing the same directory."""


class RunLock:
    """Exclusive lock on a directory for the lifetime of this object (or the process).

    Args:
        directory: the directory to lock; created if missing.
        what: how to name the directory in the error ("run directory", "benchmark output").
    """

    def __init__(self, directory: str | os.PathLike, what: str = "directory") -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.path = self.directory / ".lock"
        if self.path.is_symlink():
            raise RunLockedError(f"{what} {self.directory}: {self.path} is a symbolic link; remove it")
        self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = os.pread(self._fd, 64, 0).decode(errors="replace").strip() or "unknown"
            os.close(self._fd)
            self._fd = None
            if exc.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise RunLockedError(
                    f"{what} {self.directory} is being written by another process (pid {holder}); "
                    "wait for it to finish or choose another --out"
                ) from None
            raise
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, f"{os.getpid()}\n".encode(), 0)

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> RunLock:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_unit(target: str | os.PathLike, write: Callable[[Path], None]) -> None:
    """Write a directory of files that belong together, atomically as a unit.

    `write(folder)` writes the files into a fresh `TARGET.new/`; then a `COMPLETE` marker is
    written, the old `TARGET/` (if any) is renamed to `TARGET.old/`, `TARGET.new/` to `TARGET/`,
    and `TARGET.old/` is removed. `recover_units` repairs a kill at any point of this.
    """
    target = Path(target)
    new, old = target.with_name(target.name + ".new"), target.with_name(target.name + ".old")
    shutil.rmtree(new, ignore_errors=True)
    new.mkdir(parents=True)
    write(new)
    marker = new / _COMPLETE
    with marker.open("w") as fh:
        fh.write("complete\n")
        fh.flush()
        os.fsync(fh.fileno())
    _fsync_dir(new)
    if target.exists():
        shutil.rmtree(old, ignore_errors=True)
        os.rename(target, old)
    os.rename(new, target)
    _fsync_dir(target.parent)
    shutil.rmtree(old, ignore_errors=True)


def recover_units(directory: str | os.PathLike) -> list[str]:
    """Finish or discard the unit writes that a killed process left in `directory`.

    Returns a line per repair (for the log). A complete `X.new/` whose `X/` is missing is promoted;
    an incomplete one is deleted; `X.old/` is deleted once `X/` exists (else restored).
    """
    directory = Path(directory)
    repairs = []
    if not directory.is_dir():
        return repairs
    for new in sorted(directory.glob("*.new")):
        target = new.with_name(new.name[: -len(".new")])
        old = new.with_name(target.name + ".old")
        if not target.exists() and (new / _COMPLETE).exists():
            os.rename(new, target)
            repairs.append(f"completed the interrupted write of {target.name}/")
        else:
            shutil.rmtree(new, ignore_errors=True)
            repairs.append(f"discarded the unfinished {new.name}/")
        if old.exists() and target.exists():
            shutil.rmtree(old, ignore_errors=True)
    for old in sorted(directory.glob("*.old")):
        target = old.with_name(old.name[: -len(".old")])
        if target.exists():
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(old, target)
            repairs.append(f"restored {target.name}/ (its replacement was never completed)")
    return repairs


def clean_temporary_files(directory: str | os.PathLike, recursive: bool = False) -> list[str]:
    """Delete the `.NAME.*.tmp` leftovers of killed atomic writes in `directory` (and below it)."""
    directory = Path(directory)
    removed = []
    if directory.is_dir():
        for tmp in directory.rglob(".*.tmp") if recursive else directory.glob(".*.tmp"):
            tmp.unlink(missing_ok=True)
            removed.append(tmp.name)
    return removed


def numba_thread_limit() -> int:
    """numba's NUMBA_NUM_THREADS as numba.core.config derives it (the environment variable, else the
    CPUs this process may run on), without importing numba (whose import a Ctrl-C must not cut)."""
    try:
        return max(1, int(os.environ["NUMBA_NUM_THREADS"]))
    except (KeyError, ValueError):
        pass
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def thread_count(text: str):
    """argparse type of a numba thread-count option: 'adaptive', 'auto' or an integer in
    [1, NUMBA_NUM_THREADS] (numba refuses more, after the run directory was made)."""
    if text in ("adaptive", "auto"):
        return text
    try:
        value = int(text)
    except ValueError:
        value = 0
    limit = numba_thread_limit()
    if not 1 <= value <= limit:
        raise argparse.ArgumentTypeError(
            f"must be 'adaptive', 'auto' or an integer in [1, {limit}] (NUMBA_NUM_THREADS), got {text!r}"
        )
    return value


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """`ArgumentDefaultsHelpFormatter` without "(default: None)" (an option whose default is None
    says in its help what leaving it out means) and without "(default: False)" on a flag."""

    def _get_help_string(self, action):
        if action.default is None or action.nargs == 0:
            return action.help
        return super()._get_help_string(action)


def output_directory(text: str) -> Path:
    """argparse type of an output-directory option: a path, not the empty string (which `Path`
    reads as the current directory, so that a run would be written there by mistake), and not one
    below a file (found at once, not as an OSError after the work)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must be a directory path, got an empty string")
    path = Path(text)
    if path.is_symlink() and not path.exists():
        raise argparse.ArgumentTypeError(f"{text} is a symbolic link to {os.readlink(path)}, which does not exist")
    for parent in path.parents:
        if parent.exists() and not parent.is_dir():
            raise argparse.ArgumentTypeError(f"{text}: {parent} is not a directory")
    return path


def invoked_as(script: str | None, module: str, console: str) -> str:
    """How the user ran a tool, for its usage line and the commands it prints: `python <script>`
    from a checkout (also the fallback, e.g. when it is called in-process), `python -m <module>`,
    or the console script of an installed package (`<console>`), where there is no script. A tool
    with no script in the checkout (`script` None) falls back to `python -m <module>`."""
    argv0 = Path(sys.argv[0]) if sys.argv and sys.argv[0] else None
    if argv0 is not None:
        if argv0.name == console:
            return console
        package, _, name = module.rpartition(".")
        if argv0.name == f"{name}.py" and argv0.parent.name == package:
            return f"python -m {module}"
    return f"python {script}" if script is not None else f"python -m {module}"


class NotedInterrupt(KeyboardInterrupt):
    """A KeyboardInterrupt that says what the interrupted work left behind: `quiet_interrupt`
    prints its note instead of the tool's fixed one."""

    def __init__(self, note: str) -> None:
        super().__init__(note)
        self.note = note


def quiet_interrupt(main: Callable[[list[str] | None], int], note: str) -> Callable[[list[str] | None], int]:
    """`main` whose KeyboardInterrupt (Ctrl-C) ends in one line, `interrupted; <note>`, and exit
    status 130, not a traceback; a `NotedInterrupt` prints its own note instead."""

    def wrapped(argv: list[str] | None = None) -> int:
        try:
            return main(argv)
        except KeyboardInterrupt as exc:
            said = exc.note if isinstance(exc, NotedInterrupt) else note
            print(f"\ninterrupted; {said}", file=sys.stderr, flush=True)
            return 130

    wrapped.__doc__, wrapped.__name__, wrapped.__wrapped__ = main.__doc__, main.__name__, main
    return wrapped


MAX_RECORD_BYTES = 2**20  # a run record, config.json (the shipped ones: 3 kB)


def read_json_file(path: str | os.PathLike, limit: int, what: str):
    """The JSON value in `path`, a regular file of at most `limit` bytes; ValueError naming the file
    and what is wrong (not a regular file, too large, not UTF-8 or not JSON, nested too deeply)."""
    import json
    import stat

    path = Path(path)
    if not stat.S_ISREG(path.stat().st_mode):  # a FIFO or a device could block or never end
        raise ValueError(f"{path} is not a regular file (a {what} is)")
    with open(path, "rb") as f:
        raw = f.read(limit + 1)
    if len(raw) > limit:
        raise ValueError(f"{path} is larger than the {limit} byte limit for a {what}")
    try:
        return json.loads(raw.decode("utf-8"))
    except RecursionError:
        raise ValueError(f"{path} is nested too deeply to be a {what}") from None
    except ValueError as exc:  # UnicodeDecodeError, JSONDecodeError, an integer of too many digits
        raise ValueError(f"{path} is not a valid {what} ({type(exc).__name__}: {str(exc)[:200]})") from None


class CompileWatch:
    """Notices numba compiling in this process: a one-line notice before its first compilation,
    and `seconds`, the time spent compiling so far.

    numba raises its `numba:compile` event for a kernel it compiles, never for one it loads from its
    on-disk cache (`cache=True`, `numba.core.dispatcher.Dispatcher.compile`), so the notice appears
    exactly when a run compiles: the first one after an install, or after the sources changed. A
    kernel compiled inside another's compilation is counted once. Use as a context manager (numba
    is imported when it is entered).

    Args:
        print_line: where the notice goes (default: print to stdout).
    """

    def __init__(self, print_line: Callable[[str], None] | None = None) -> None:
        self.seconds = 0.0
        self.announced = False
        self._print = print_line or (lambda line: print(line, flush=True))
        self._depth = 0
        self._started = 0.0
        self._listener = None

    def _start(self, event) -> None:
        if self._depth == 0:
            if not self.announced:
                self.announced = True
                self._print(f"compiling the numba kernels (once: later runs load them from numba's cache in "
                            f"{_numba_cache_location(event.data.get('dispatcher'))})")  # fmt: skip
            self._started = time.perf_counter()
        self._depth += 1

    def _end(self, event) -> None:
        self._depth -= 1
        if self._depth == 0:
            self.seconds += time.perf_counter() - self._started

    def __enter__(self) -> CompileWatch:
        from numba.core import event

        watch = self

        class _Listener(event.Listener):
            def on_start(self, ev) -> None:
                watch._start(ev)

            def on_end(self, ev) -> None:
                watch._end(ev)

        self._listener = _Listener()
        event.register("numba:compile", self._listener)
        return self

    def __exit__(self, *exc) -> None:
        from numba.core import event

        event.unregister("numba:compile", self._listener)


def _numba_cache_location(dispatcher) -> str:
    """Where numba caches the kernel of `dispatcher`: NUMBA_CACHE_DIR, the `__pycache__` folders
    beside the sources, or the user cache folder numba falls back to when those are not writable."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return os.environ["NUMBA_CACHE_DIR"]
    path = getattr(getattr(dispatcher, "_cache", None), "_cache_path", None)  # numba's FunctionCache
    if not path:
        return "the __pycache__ folders beside the sources"
    if Path(path).name == "__pycache__":
        return f"the __pycache__ folders beside the sources, e.g. {path}"
    return str(path)
