"""train.py and benchmark.py on a disk that fills up or turns read-only, and a benchmark killed
while it writes.

A write that fails (ENOSPC, EDQUOT, EROFS) ends the command with one line on stderr, naming the
file, the reason, what was kept and the command that continues, and exit status 74; every file is
old or new and no temporary file is left; that command then ends with the results of an
uninterrupted run (train.py: the same policy tensors and eval.csv rows, bit for bit). A directory
that cannot be written is refused before any work, torch not yet loaded.

The faults are injected into the subprocess by a sitecustomize hook (`os.fsync` of the temporary
file of a named output raises the error, as a file system that reports a full disk at the flush,
or kills the process), and, as root, made real: a small tmpfs filled up, a tmpfs remounted
read-only (a mode of 555 does not stop root); without root, a folder of mode 555.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_train import TINY, _assert_same_run

from agents import benchmark, train
from baselines.rundir import EXIT_OUTPUT_ERROR, OutputError, check_writable, output_file, write_unit
from uav_payload_env.io import atomic_write_bytes

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "MPLBACKEND": "Agg"}
# Two baseline blocks of short episodes (no learned policy: nothing to load).
BENCH = ["--scenarios", "paper", "--episodes", "2", "--max-episode-steps", "50", "--baselines", "Reference,DOBC",
         "--residual-dobc-tuned", "", "--residual-reference-tuned", "", "--scratch", "", "--no-cache"]  # fmt: skip

_HOOK = """
import errno, fnmatch, os, signal

_fsync = os.fsync
_fault, _pattern = os.environ.get("UAV_TEST_FAULT"), os.environ.get("UAV_TEST_FAULT_AT")
_left = [int(os.environ.get("UAV_TEST_FAULT_NTH", "1"))]


def fsync(fd):
    folder, name = os.path.split(os.readlink(f"/proc/self/fd/{fd}"))
    if name.startswith(".") and name.endswith(".tmp"):  # an atomic write's .NAME.XXXXXXXX.tmp
        name = name[1:].rsplit(".", 2)[0]
    if _fault and fnmatch.fnmatch(os.path.join(folder, name), _pattern):
        _left[0] -= 1
        if _left[0] == 0:
            if _fault == "SIGKILL":
                os.kill(os.getpid(), signal.SIGKILL)
            code = getattr(errno, _fault)
            raise OSError(code, os.strerror(code))
    return _fsync(fd)


os.fsync = fsync
"""


def _hooked(tmp_path: Path, fault: str, pattern: str, nth: int = 1) -> dict:
    """The environment of a subprocess whose `nth` fsync of an output matching `pattern` fails
    with the errno named `fault` (or is a SIGKILL)."""
    hook = tmp_path / "hook"
    hook.mkdir(exist_ok=True)
    (hook / "sitecustomize.py").write_text(_HOOK)
    path = f"{hook}{os.pathsep}{ENV['PYTHONPATH']}" if ENV.get("PYTHONPATH") else str(hook)
    return {**ENV, "PYTHONPATH": path, "UAV_TEST_FAULT": fault, "UAV_TEST_FAULT_AT": pattern,
            "UAV_TEST_FAULT_NTH": str(nth)}  # fmt: skip


def _tool(name: str, argv: list[str], env: dict, **kwargs) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(ROOT / name), *argv]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=env, timeout=600, **kwargs)


def _the_line(done: subprocess.CompletedProcess) -> str:
    """The one line a failed write prints (stderr holds nothing else, and no traceback)."""
    assert done.returncode == EXIT_OUTPUT_ERROR, done.stdout[-2000:] + done.stderr[-3000:]
    assert "Traceback" not in done.stdout + done.stderr, done.stderr[-3000:]
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cannot write "), done.stderr[-3000:]
    return lines[0]


def _no_partial_files(out: Path) -> None:
    assert not list(out.rglob(".*.tmp")), list(out.rglob(".*.tmp"))
    assert not list(out.glob("*.new")) and not list(out.glob("*.old"))
    for path in out.rglob("*.json"):
        json.loads(path.read_text())  # each record whole
    for path in out.rglob("*.csv"):
        with path.open() as fh:
            rows = list(csv.reader(fh))
        assert rows and all(len(row) == len(rows[0]) for row in rows), path


def _checkpoint_step(out: Path) -> int | None:
    state = out / "checkpoints" / "state.json"
    return json.loads(state.read_text())["timesteps"] if state.exists() else None


def _csv_text(out: Path) -> dict[str, str]:
    return {name: (out / name).read_text() for name in ("episodes.csv", "summary.csv")}


def _block(path: Path) -> dict:
    """A block file's content but the time it took."""
    return {k: v for k, v in json.loads(path.read_text()).items() if k != "wall_time_s"}


def _fill(folder: Path) -> Path:
    """A file that takes every free page of the tmpfs `folder`."""
    filler = folder / "filler"
    with filler.open("ab", buffering=0) as fh, contextlib.suppress(OSError):
        while True:
            fh.write(b"\0" * 4096)
    return filler


@contextlib.contextmanager
def _tmpfs(path: Path, size_kb: int):
    """A tmpfs of `size_kb` KiB mounted at `path` (root only: the test is skipped otherwise)."""
    path.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("a tmpfs needs root (the injected faults run instead)")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", str(path)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {done.stderr.decode().strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


@contextlib.contextmanager
def _read_only(path: Path, content: Path | None = None):
    """`path` as a folder this process cannot write, holding a copy of `content`; yields the
    function that makes it writable again. As root a tmpfs remounted read-only, else mode 555."""
    if os.geteuid() != 0:
        if content is not None:
            shutil.copytree(content, path)
        else:
            path.mkdir()
        path.chmod(0o555)
        try:
            yield lambda: path.chmod(0o755)
        finally:
            path.chmod(0o755)
        return
    with _tmpfs(path, 16 * 1024):
        if content is not None:
            shutil.copytree(content, path, dirs_exist_ok=True)
        if subprocess.run(["mount", "-o", "remount,ro", str(path)], capture_output=True).returncode != 0:
            pytest.skip("cannot remount a tmpfs read-only")
        yield lambda: subprocess.run(["mount", "-o", "remount,rw", str(path)], check=True, capture_output=True)


@pytest.fixture(scope="module")
def train_reference(tmp_path_factory):
    """The uninterrupted run every continued one must equal."""
    out = tmp_path_factory.mktemp("runs") / "reference"
    assert train.main([*TINY, "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def bench_reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "reference"
    assert benchmark.main(["--out", str(out), *BENCH]) == 0
    return out


def _continue(line: str, out: Path, same_command: list[str]) -> None:
    """Run what the line says continues the run: its resume command, or the same command."""
    if "resume with: " in line:
        argv = shlex.split(line.split("resume with: ", 1)[1])
        assert argv[:4] == ["python", "train.py", "--resume", "--out"] and Path(argv[4]) == out
        assert train.main([*argv[2:], "--no-progress"]) == 0
    else:
        assert "rerun the same command to start again" in line
        assert train.main(same_command) == 0


# --- train.py: a write that fails mid-run


@pytest.mark.slow
@pytest.mark.parametrize(
    "fault, pattern, nth, kept",
    [
        ("ENOSPC", "*/checkpoints/ckpt_512.zip", 1, 256),  # a checkpoint's model
        ("EDQUOT", "*/eval.csv", 3, 512),  # the evaluation of the last chunk
        ("EROFS", "*/result.json", 1, 768),  # finish(), after the last checkpoint
        ("ENOSPC", "*/best.new/model.zip", 1, None),  # the best model at step 0, before the first checkpoint
    ],
)
def test_a_failed_write_keeps_the_last_checkpoint_and_the_command_it_names_gives_the_uninterrupted_model(
    train_reference, tmp_path, fault, pattern, nth, kept
):
    out = tmp_path / "run"
    done = _tool("train.py", [*TINY, "--out", str(out)], _hooked(tmp_path, fault, pattern, nth))
    line = _the_line(done)
    failed = pattern.replace("*", str(out), 1)
    assert line.startswith(f"cannot write {failed}: {os.strerror(getattr(errno, fault))}; ")
    if kept is None:
        assert "; no checkpoint was written: make room, then rerun the same command to start again" in line
    else:
        remedy = "make it writable" if fault == "EROFS" else "make room"
        assert f"; the run keeps its checkpoint at step {kept} (each file old or new): {remedy}, then resume" in line
        state = json.loads((out / "checkpoints" / "state.json").read_text())
        assert state["timesteps"] == kept
        # The checkpoint it names and nothing of the one that failed.
        left = {p.name for p in (out / "checkpoints").iterdir()}
        assert left == {"state.json", state["model"], state["vecnormalize"]}
    assert _checkpoint_step(out) == kept
    _no_partial_files(out)
    _continue(line, out, [*TINY, "--out", str(out)])
    _assert_same_run(train_reference, out)


@pytest.mark.slow
def test_a_tmpfs_that_fills_mid_run_is_named_and_resume_gives_the_uninterrupted_model(train_reference, tmp_path):
    """The run on an 8 MiB tmpfs, stopped (SIGSTOP) once its first chunk's checkpoint is written,
    the tmpfs filled to its last page, the run continued: its next write finds the disk full."""
    with _tmpfs(tmp_path / "disk", 8 * 1024) as disk:
        out = disk / "run"
        cmd = [sys.executable, str(ROOT / "train.py"), *TINY, "--out", str(out)]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=ENV)
        try:
            deadline = time.time() + 240
            while (_checkpoint_step(out) or 0) < 256:
                assert proc.poll() is None, proc.communicate()
                assert time.time() < deadline, "timed out"
                time.sleep(0.02)
            proc.send_signal(signal.SIGSTOP)
            filler = _fill(disk)
            proc.send_signal(signal.SIGCONT)
            stdout, stderr = proc.communicate(timeout=240)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        line = _the_line(subprocess.CompletedProcess(cmd, proc.returncode, stdout, stderr))
        assert ": No space left on device; the run keeps its checkpoint at step " in line
        assert f"at step {_checkpoint_step(out)} (each file old or new): make room, then resume with: " in line
        filler.unlink()
        _no_partial_files(out)
        _continue(line, out, [])
        _assert_same_run(train_reference, out)


# --- train.py: a directory it cannot write


@pytest.mark.parametrize("case", ["a new run in it", "a new run below it", "resume"])
def test_a_run_directory_that_cannot_be_written_is_refused_before_torch_loads(train_reference, tmp_path, case):
    folder = tmp_path / "folder"
    out = folder if case == "resume" else folder / "run" if case == "a new run below it" else folder
    content = train_reference if case == "resume" else None
    argv = ["--resume", "--out", str(out)] if case == "resume" else [*TINY, "--out", str(out)]
    probe = "import sys; from agents import train; code = train.main(sys.argv[1:]); print('torch' in sys.modules); sys.exit(code)"
    with _read_only(folder, content) as make_writable:
        started = time.time()
        done = subprocess.run([sys.executable, "-c", probe, *argv], capture_output=True, text=True, cwd=ROOT, env=ENV,
                              timeout=120)  # fmt: skip
        line = _the_line(done)
        assert time.time() - started < 30 and done.stdout.strip() == "False"  # refused before torch loaded
        reason = os.strerror(errno.EROFS if os.geteuid() == 0 else errno.EACCES)
        where = f" (where {out} would be created)" if out != folder else ""
        other = "" if case == "resume" else " or choose another --out"  # a resume needs this directory
        assert (
            line
            == f"cannot write {folder}{where}: {reason}; nothing was done: make it writable{other}, then run the command again"
        )
        if case != "resume":
            assert list(folder.iterdir()) == []  # nothing created
        make_writable()
        assert train.main([*argv, "--no-progress"]) == 0  # the same command, once it can write
        _assert_same_run(train_reference, out)


@pytest.mark.slow
@pytest.mark.parametrize("tool", ["train.py", "benchmark.py"])
def test_a_full_disk_at_the_start_is_refused_before_any_work(request, tmp_path, tool, capsys):
    """A full tmpfs takes the directory and an empty file, not the lock's pid."""
    with _tmpfs(tmp_path / "disk", 4 * 1024) as disk:  # room for a whole run once the filler goes
        filler = _fill(disk)
        out = disk / "out"
        argv = [*TINY, "--out", str(out)] if tool == "train.py" else ["--out", str(out), *BENCH]
        line = _the_line(_tool(tool, argv, ENV))
        nothing = "nothing was done" if tool == "train.py" else "nothing was computed"
        assert line == (f"cannot write {out}/.lock: No space left on device; {nothing}: make room or choose another "
                        "--out, then run the command again")  # fmt: skip
        assert [p.name for p in out.iterdir()] == [".lock"]
        filler.unlink()
        if tool == "train.py":
            assert train.main(argv) == 0
            _assert_same_run(request.getfixturevalue("train_reference"), out)
        else:
            assert benchmark.main(argv) == 0
            assert _csv_text(out) == _csv_text(request.getfixturevalue("bench_reference"))


# --- benchmark.py


@pytest.mark.slow
@pytest.mark.parametrize("at", ["block", "table"])
def test_a_full_disk_while_the_benchmark_writes_keeps_its_finished_blocks(bench_reference, tmp_path, at, capsys):
    out = tmp_path / "out"
    pattern = "*/blocks/paper/DOBC.json" if at == "block" else "*/summary.md"
    line = _the_line(_tool("benchmark.py", ["--out", str(out), *BENCH], _hooked(tmp_path, "ENOSPC", pattern)))
    if at == "block":
        assert line == (f"cannot write {out}/blocks/paper/DOBC.json: No space left on device; 1 block finished and "
                        f"kept in {out}/blocks (paper/Reference): make room, then the same command reuses them and "
                        "computes the rest")  # fmt: skip
        assert sorted(p.name for p in (out / "blocks" / "paper").iterdir()) == ["Reference.json"]
    else:
        assert line == (f"cannot write {out}/summary.md: No space left on device; the 2 blocks of this configuration "
                        f"are kept in {out}/blocks and the tables written before are whole (each file old or new): "
                        "make room, then the same command reuses the blocks and writes the tables")  # fmt: skip
        assert not (out / "summary.md").exists()
    _no_partial_files(out)
    for block in (out / "blocks" / "paper").iterdir():  # what was kept is the uninterrupted run's
        assert _block(block) == _block(bench_reference / "blocks" / "paper" / block.name)
    capsys.readouterr()
    assert benchmark.main(["--out", str(out), *BENCH]) == 0
    printed = capsys.readouterr().out
    assert ("1 blocks computed, 1 reused" if at == "block" else "0 blocks computed, 2 reused") in printed
    assert _csv_text(out) == _csv_text(bench_reference)
    assert (out / "summary.md").is_file() and (out / "run.json").is_file()


@pytest.mark.slow
@pytest.mark.parametrize("at", ["blocks/paper/DOBC.json", "episodes.csv"])
def test_a_benchmark_killed_while_it_writes_a_block_or_a_table_is_continued_by_the_same_command(
    bench_reference, tmp_path, at, capsys
):
    out = tmp_path / "out"
    done = _tool("benchmark.py", ["--out", str(out), *BENCH], _hooked(tmp_path, "SIGKILL", f"*/{at}"))
    assert done.returncode == -signal.SIGKILL, done.stderr[-3000:]
    target = out / at
    (left,) = target.parent.glob(f".{target.name}.*.tmp")  # killed in the middle of that write
    assert not target.exists()
    capsys.readouterr()
    assert benchmark.main(["--out", str(out), *BENCH]) == 0
    printed = capsys.readouterr().out
    assert ("1 blocks computed, 1 reused" if "blocks" in at else "0 blocks computed, 2 reused") in printed
    assert not left.exists() and not list(out.rglob(".*.tmp"))
    assert _csv_text(out) == _csv_text(bench_reference)


@pytest.mark.slow
def test_a_full_tmpfs_while_the_benchmark_writes_its_second_block_keeps_the_first(bench_reference, tmp_path, capsys):
    """--out on a tmpfs filled to the pages of its lock file and its first block: the second
    block's write finds the disk full."""
    first = (bench_reference / "blocks" / "paper" / "Reference.json").stat().st_size
    with _tmpfs(tmp_path / "disk", 1024) as disk:
        filler = _fill(disk)
        os.truncate(filler, filler.stat().st_size - 4096 * (1 + -(-first // 4096)))  # .lock and the block
        out = disk / "out"
        line = _the_line(_tool("benchmark.py", ["--out", str(out), *BENCH], ENV))
        assert line.startswith(f"cannot write {out}/blocks/paper/DOBC.json: No space left on device; 1 block ")
        _no_partial_files(out)
        filler.unlink()
        capsys.readouterr()
        assert benchmark.main(["--out", str(out), *BENCH]) == 0
        assert "1 blocks computed, 1 reused" in capsys.readouterr().out
        assert _csv_text(out) == _csv_text(bench_reference)


@pytest.mark.parametrize("below", [False, True])
def test_a_benchmark_output_that_cannot_be_written_is_refused_before_torch_loads(
    bench_reference, tmp_path, below, capsys
):
    folder = tmp_path / "folder"
    out = folder / "out" if below else folder
    probe = (
        "import sys; from agents import benchmark; code = benchmark.main(sys.argv[1:]); "
        "print('torch' in sys.modules); sys.exit(code)"
    )
    with _read_only(folder) as make_writable:
        done = subprocess.run([sys.executable, "-c", probe, "--out", str(out), *BENCH], capture_output=True,
                              text=True, cwd=ROOT, env=ENV, timeout=120)  # fmt: skip
        line = _the_line(done)
        assert done.stdout.strip() == "False"  # refused before torch loaded, before any block
        reason = os.strerror(errno.EROFS if os.geteuid() == 0 else errno.EACCES)
        where = f" (where {out} would be created)" if below else ""
        assert line == (f"cannot write {folder}{where}: {reason}; nothing was computed: make it writable or choose "
                        "another --out, then run the command again")  # fmt: skip
        assert list(folder.iterdir()) == []
        make_writable()
        assert benchmark.main(["--out", str(out), *BENCH]) == 0
        assert _csv_text(out) == _csv_text(bench_reference)


# --- the pieces


def test_a_failed_atomic_write_keeps_the_old_file_names_its_path_and_leaves_no_temporary_file(tmp_path, monkeypatch):
    path = tmp_path / "state.json"
    path.write_text("old")

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError) as exc:
        atomic_write_bytes(path, b"new")
    assert exc.value.errno == errno.ENOSPC and exc.value.filename == str(path)
    assert path.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["state.json"]
    message = f"^{re.escape(f'cannot write {path}: No space left on device')}$"
    with pytest.raises(OutputError, match=message) as named, output_file(tmp_path):
        atomic_write_bytes(path, b"new")
    assert named.value.remedy == "make room"


def test_a_failed_unit_write_keeps_the_old_unit_and_removes_the_new_one(tmp_path):
    write_unit(tmp_path / "best", lambda folder: (folder / "model.zip").write_text("old"))

    def fails(folder):
        (folder / "model.zip").write_text("new")
        raise OSError(errno.EDQUOT, os.strerror(errno.EDQUOT))

    with pytest.raises(OSError):
        write_unit(tmp_path / "best", fails)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["best"]
    assert (tmp_path / "best" / "model.zip").read_text() == "old"


def test_check_writable_tries_each_folder_and_the_nearest_one_above_a_new_directory(tmp_path):
    check_writable(tmp_path / "new" / "run")  # nothing exists yet: tmp_path takes a file
    (tmp_path / "run" / "checkpoints").mkdir(parents=True)
    check_writable(tmp_path / "run", ("checkpoints", "best"))  # a folder that does not exist is passed over
    assert list((tmp_path / "run").rglob("*")) == [tmp_path / "run" / "checkpoints"]  # no probe left behind
