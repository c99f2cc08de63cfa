"""What the command-line tools share: argument types, help, Ctrl-C, and the first compile.

- `StopControl`: what SIGINT and SIGTERM do to a run (train.py): a clean stop at the next step while
  SB3 learns, a KeyboardInterrupt elsewhere, and nothing until the end of a `deferred()` block
  (imports of native libraries, which an exception raised half-way can leave able to abort the
  process). `import_held` does the same for the imports of the tools without a StopControl of
  their own (benchmark.py, the tuners).
- `quiet_interrupt`: a tool's `main` that ends a Ctrl-C with one line and exit status 130.
- `thread_count`, `output_directory`, `DefaultsHelpFormatter`, `invoked_as`: argument types and
  help shared by the tools, and the name a tool was run under (script, module or console script).
- `CompileWatch`: a notice when numba is about to compile (a first run), and the time it spent, which
  the tools leave out of their time-left estimates.

Standard library only at import (numba is imported when a `CompileWatch` is entered), so that
every tool can import it before its native libraries load.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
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
    "StopControl",
    "import_held",
    "invoked_as",
    "numba_thread_limit",
    "output_directory",
    "quiet_interrupt",
    "thread_count",
]


class StopControl:
    """Shared by the signal handler and the trainer: a stop request, and whether SB3 is learning.

    `handle_signal` is the SIGINT and SIGTERM handler (`installed()` sets it). While SB3 learns
    (`in_learn`), the first signal only sets `stop_requested`; the step callback then ends learn()
    and the trainer stops at its last checkpoint. Inside a `held()` block (the trainer's
    evaluations, checkpoints and final files) the first signal too only sets `stop_requested`, and
    the trainer acts on it where the block ends: a KeyboardInterrupt raised inside matplotlib's or
    torch's native code can come out as another error (matplotlib's "Invalid bounding box"). Inside a `deferred()` block the first signal only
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
        self._holding = 0  # inside held() blocks
        # Called with (eval row, baseline IAE) after each evaluation (agents.tune: pruning).
        self.on_evaluation = None

    def handle_signal(self, signum: int, frame: object) -> None:
        if self._deferring:
            if self._held:
                os.write(2, b"\na second signal while importing: exiting at once\n")
                os._exit(130)
            self._held = self.stop_requested = True
            return
        if (self.in_learn or self._holding) and not self.stop_requested:
            self.stop_requested = True
            return
        raise KeyboardInterrupt

    @contextlib.contextmanager
    def held(self) -> Iterator[None]:
        """The first signal inside the block only sets `stop_requested` (the caller acts on it
        after the block); a second raises KeyboardInterrupt at once, as during learn()."""
        self._holding += 1
        try:
            yield
        finally:
            self._holding -= 1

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
