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
- `OutputError`, `output_file`, `check_writable`: an output that cannot be written (a full disk, a
  quota, a read-only directory or one of another user) named in one line, and a directory that
  cannot be written found before any work; a tool exits with `EXIT_OUTPUT_ERROR` (74) on one.
- `read_json_file`: a JSON record read with a size and depth bound, its errors naming the file.

Standard library only, so that every tool can import it before its native libraries load.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

__all__ = [
    "EXIT_OUTPUT_ERROR",
    "MAX_RECORD_BYTES",
    "OutputError",
    "RunLock",
    "RunLockedError",
    "check_writable",
    "clean_temporary_files",
    "output_file",
    "read_json_file",
    "recover_units",
    "write_unit",
]

_COMPLETE = "COMPLETE"
EXIT_OUTPUT_ERROR = 74  # EX_IOERR: an output could not be written (a full disk, a read-only directory)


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

    `write(folder)` writes the files into a fresh `TARGET.new/` (each fsynced, so that the marker
    never precedes them on disk); then a `COMPLETE` marker is written, the old `TARGET/` (if any) is
    renamed to `TARGET.old/`, `TARGET.new/` to `TARGET/`, and `TARGET.old/` is removed. An
    exception before the marker (a full disk) removes `TARGET.new/` and leaves `TARGET/` as it was;
    `recover_units` repairs a kill at any point of this.
    """
    target = Path(target)
    new, old = target.with_name(target.name + ".new"), target.with_name(target.name + ".old")
    shutil.rmtree(new, ignore_errors=True)
    new.mkdir(parents=True)
    try:
        write(new)
        marker = new / _COMPLETE
        with marker.open("w") as fh:
            fh.write("complete\n")
            fh.flush()
            os.fsync(fh.fileno())
        _fsync_dir(new)
    except BaseException:  # a full disk: the old unit stays, the partial one goes (a kill: recover_units)
        shutil.rmtree(new, ignore_errors=True)
        raise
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


class OutputError(Exception):
    """An output could not be written (a full disk, a quota, a read-only directory); the message
    names the file or directory and the reason, `remedy` what the user can do about it."""

    def __init__(self, message: str, errno_code: int | None = None) -> None:
        super().__init__(message)
        self.errno = errno_code

    @property
    def remedy(self) -> str:
        if self.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
            return "make room"
        if self.errno in (errno.EROFS, errno.EACCES, errno.EPERM):
            return "make it writable"
        return "fix the cause"


@contextlib.contextmanager
def output_file(path: str | os.PathLike) -> Iterator[None]:
    """The OSError of the block (writes of `path`, atomic: the old file is kept) as an
    OutputError naming the file the error names (an atomic write names its target), else `path`."""
    try:
        yield
    except OSError as exc:
        raise OutputError(f"cannot write {exc.filename or path}: {exc.strerror or exc}", exc.errno) from None


def check_writable(directory: str | os.PathLike, below: Iterable[str] = ()) -> None:
    """Whether files can be created in `directory` and in those of its folders `below` that exist
    (where a tool writes), tried with a file created and removed in each; while `directory` does
    not exist, in the nearest folder above it (where it would be created). OutputError naming the
    first folder that cannot be written: read-only, not the user's, or no room left for a file.

    An atomic write's rename needs no more than this, so a directory that passes takes every write
    a tool makes there unless the disk fills meanwhile.
    """
    directory = Path(directory)
    if directory.is_dir():
        folders = [directory, *(directory / name for name in below)]
    else:
        folders = [next((p for p in directory.absolute().parents if p.is_dir()), Path("/"))]
    for folder in folders:
        if not folder.is_dir():
            continue
        try:
            fd, probe = tempfile.mkstemp(dir=folder, prefix=".write-probe.", suffix=".tmp")
            os.close(fd)
            os.unlink(probe)
        except OSError as exc:
            where = "" if directory.is_dir() else f" (where {directory} would be created)"
            raise OutputError(f"cannot write {folder}{where}: {exc.strerror or exc}", exc.errno) from None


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
