"""Every command and Python example of the README runs as written on a clean checkout.

The checkout is a copy of the tracked files alone (no results/, runs/ or caches, as a fresh clone
has), in a temporary directory. Each shell command of the README's bash blocks, and each inline
`python ...` command, runs there in README order (the benchmark of one's own run needs the
training run before it) in its quick form: the same command with the options that make it take
seconds (`--smoke`, fewer episodes), listed in `QUICK` below. A README command with no entry there
fails the test, so a new command cannot go untested. Commands that install software or need a
server are listed in `NOT_RUN` with the test that covers them.

Then: every command exits 0; no tracked file changed; every new file is under `results/`,
`runs/`, `dist/` or `build/` (the wheel's build tree), or is a Python or numba cache. The Python
examples run too (the video one with a short episode) and must print what their comments say.
"""

from __future__ import annotations

import hashlib
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

# README command (as written, after the interpreter) -> options appended for its quick form.
QUICK = {
    "benchmark.py --out results/benchmark": ["--scenarios", "paper", "--episodes", "2", "--max-episode-steps", "30"],
    "train.py --seed 0 --out runs/my_residual": ["--smoke"],
    "train.py --base none --seed 0 --out runs/my_ppo": ["--smoke"],
    "benchmark.py --out results/mine --policy mine=runs/my_residual": [
        "--scenarios",
        "paper",
        "--episodes",
        "2",
        "--max-episode-steps",
        "30",
        "--baselines",
        "DOBC-tuned",
    ],  # fmt: skip
    "-m baselines.reproduce_paper --out results/paper": ["--duration", "0.5"],
    "-m baselines.tune --base dobc --out runs/tune/dobc": ["--smoke", "--no-progress"],
    "-m agents.tune --out runs/tune_ppo": ["--smoke", "--n-trials", "1"],
    "-m agents.bench --out results/bench.json": ["--quick"],
    "-m pip wheel --no-deps -w dist .": [],
    '-c "import uav_payload_env.env as e; help(e.UAVPayloadEnv)"': [],
}
# Commands the test does not run, and where they are covered.
NOT_RUN = {
    "bash scripts/setup_env.sh": ".ci/run runs it on a fresh machine",
    "-m pytest": ".ci/run runs the test command",
    "git clone": "the checkout itself",
    "cd ": "the checkout itself",
    "pip install": "scripts/check_wheel.sh installs the built wheel in a clean venv",
    "postgresql://": "tests/test_tune.py starts a PostgreSQL server for the shared study",
    "rl_zoo3.train": "tests/test_rl_zoo.py trains with it on a registered id",
}
OUTPUT_ROOTS = ("results", "runs", "dist", "build")  # build/: setuptools' work tree of `pip wheel .`, ignored by git
CACHE_PARTS = ("__pycache__", ".egg-info")


def _shell_commands(text: str) -> list[str]:
    """The README's shell commands in order: bash blocks (continuations joined, comments dropped,
    `&&` chains split) and inline `python ...` code spans outside them."""
    commands = []
    pieces = re.split(r"(```bash\n.*?```)", text, flags=re.S)
    for piece in pieces:
        if piece.startswith("```bash"):
            body = piece[len("```bash\n") : -3].replace("\\\n", " ")
            for line in body.splitlines():
                line = re.sub(r"\s+#.*$", "", line).strip()
                if line:
                    commands.extend(part.strip() for part in line.split("&&"))
        elif not piece.startswith("```"):
            outside_blocks = re.sub(r"```.*?```", "", piece, flags=re.S)
            commands.extend(re.findall(r"`((?:\.venv/bin/)?python [^`]+)`", outside_blocks))
    return [" ".join(c.split()) for c in commands]


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def _without_interpreter(command: str) -> str:
    for prefix in (".venv/bin/python ", "python "):
        if command.startswith(prefix):
            return command[len(prefix) :]
    return command


def _not_run(command: str) -> bool:
    return any(marker in command for marker in NOT_RUN)


def _tracked_files() -> list[str]:
    out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    return [name for name in out.decode().split("\0") if name and (ROOT / name).is_file()]


def _digests(root: Path, names) -> dict[str, str]:
    return {name: hashlib.sha256((root / name).read_bytes()).hexdigest() for name in names}


def _all_files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()}


def _is_output_or_cache(name: str) -> bool:
    parts = Path(name).parts
    return (
        parts[0] in OUTPUT_ROOTS
        or any(part in CACHE_PARTS or part.endswith(".egg-info") for part in parts)
        or name.endswith((".nbi", ".nbc", ".pyc"))
    )


def test_every_readme_command_has_a_quick_form_or_a_reason():
    commands = _shell_commands(README.read_text())
    assert commands, "no commands found in the README"
    missing = [c for c in commands if not _not_run(c) and _without_interpreter(c) not in QUICK]
    assert not missing, f"README commands without a quick form in tests/test_readme_commands.py: {missing}"
    unused = set(QUICK) - {_without_interpreter(c) for c in commands}
    assert not unused, f"quick forms of commands the README no longer has: {sorted(unused)}"


@pytest.fixture(scope="module")
def checkout(tmp_path_factory):
    """A copy of the tracked files, as a fresh clone has them (the working tree's contents)."""
    target = tmp_path_factory.mktemp("clone") / "uav-payload-env"
    names = _tracked_files()
    for name in names:
        (target / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / name, target / name)
    return target, names


def _env(checkout: Path) -> dict:
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONDONTWRITEBYTECODE="1")
    env["XDG_CACHE_HOME"] = str(checkout.parent / "xdg-cache")  # no user cache outside the copy
    return env


@pytest.mark.slow
def test_readme_commands_run_on_a_clean_checkout(checkout):
    root, names = checkout
    before = _digests(root, names)
    ran = []
    for command in _shell_commands(README.read_text()):
        if _not_run(command):
            continue
        args = shlex.split(_without_interpreter(command)) + QUICK[_without_interpreter(command)]
        result = subprocess.run(
            [sys.executable, *args], cwd=root, env=_env(root), capture_output=True, text=True, timeout=900
        )
        assert result.returncode == 0, f"{command!r} failed ({result.returncode}):\n{result.stderr[-3000:]}"
        ran.append(command)
    assert any("benchmark.py" in c for c in ran) and any("train.py" in c for c in ran)
    # The modules ran from the copy, not from the checkout the tests live in.
    probe = subprocess.run(
        [sys.executable, "-c", "import agents, uav_payload_env; print(agents.__file__, uav_payload_env.__file__)"],
        cwd=root,
        env=_env(root),
        capture_output=True,
        text=True,
        check=True,
    )
    assert all(Path(p).is_relative_to(root) for p in probe.stdout.split())
    assert _digests(root, names) == before, "a README command changed a tracked file"
    stray = sorted(n for n in _all_files(root) - set(names) if not _is_output_or_cache(n))
    assert not stray, f"README commands wrote outside results/, runs/, dist/ and build/: {stray}"
    assert (root / "results" / "benchmark" / "summary.md").is_file()
    assert (root / "results" / "mine" / "summary.md").is_file()
    assert "mine" in (root / "results" / "mine" / "summary.md").read_text()


def _expected_prints(block: str) -> list[str]:
    """The comments that follow a print(...) line: what the example says it prints."""
    lines = block.splitlines()
    return [re.sub(r"^.*#\s*", "", line) for line in lines if line.startswith("print(") and "#" in line]


@pytest.mark.slow
def test_readme_python_examples_print_what_they_say(checkout, tmp_path):
    root, _ = checkout
    blocks = _python_blocks(README.read_text())
    assert len(blocks) >= 3
    for block in blocks:
        code = block
        if "RecordVideo" in block:  # the whole mission is 2,000 matplotlib frames: a short episode here
            code = code.replace('render_mode="rgb_array")', 'render_mode="rgb_array", max_episode_steps=20)')
            assert code != block, "the video example no longer makes its env as the test expects"
        script = tmp_path / "example.py"
        script.write_text(code)
        result = subprocess.run(
            [sys.executable, str(script)], cwd=root, env=_env(root), capture_output=True, text=True, timeout=600
        )
        assert result.returncode == 0, f"README example failed:\n{block}\n{result.stderr[-3000:]}"
        printed = result.stdout.strip().splitlines()
        for expected in _expected_prints(block):
            assert expected in printed or any(line.startswith(expected) for line in printed), (
                f"README example says it prints {expected!r}, it printed {printed}"
            )
        if "RecordVideo" in block:
            assert list((root / "results" / "video").glob("*.mp4"))
