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
- `read_json_file`: a JSON record read with a size and depth bound, its errors naming the file.

Standard library only, so that every tool can import it before its native libraries load.
"""

from __future__ import annotations

import errno
import fcntl
import os
import shutil
from collections.abc import Callable
from pathlib import Path

__all__ = [
    "MAX_RECORD_BYTES",
    "RunLock",
    "RunLockedError",
    "clean_temporary_files",
    "read_json_file",
    "recover_units",
    "write_unit",
]

_COMPLETE = "COMPLETE"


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
