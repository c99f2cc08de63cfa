"""Safe file output: atomic writes and no silent overwrite of a user's results."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

__all__ = ["atomic_write_bytes", "atomic_write_text", "prepare_output_dir"]


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write to a temporary file in the same directory, fsync, then rename over `path`.

    A reader (or a process killed half-way) sees either the old file or the complete new one. A
    write that fails (a full disk, a read-only directory) leaves `path` as it was, removes the
    temporary file and raises its OSError, whose `filename` is `path` (or the folder that could not
    be created); a kill leaves the temporary file behind, as `.NAME.*.tmp`
    (`baselines.rundir.clean_temporary_files`).
    """
    path = Path(path)
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp creates 0600; give the file the usual mode
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())  # a full disk or a quota may only say so here
        os.replace(tmp, path)
    except BaseException as exc:
        if tmp is not None:
            with contextlib.suppress(OSError):  # a directory turned read-only keeps the first error
                os.unlink(tmp)
        if isinstance(exc, OSError) and (exc.filename is None or Path(exc.filename).name.startswith(f".{path.name}.")):
            exc.filename = str(path)  # the file the caller asked for, not the temporary one
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Atomic `atomic_write_bytes` of UTF-8 text."""
    atomic_write_bytes(path, text.encode("utf-8"))


def prepare_output_dir(out: str | os.PathLike, files: Iterable[str], overwrite: bool = False) -> Path:
    """Create `out`; refuse (FileExistsError) if any of `files` already exists there, unless `overwrite`."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out} exists and is not a directory")
    existing = [name for name in files if (out / name).exists()]
    if existing and not overwrite:
        raise FileExistsError(
            f"{out} already holds results ({', '.join(existing)}); pass --overwrite to replace them or choose another --out"
        )
    out.mkdir(parents=True, exist_ok=True)
    return out
