"""The packages are layers: `agents` above `baselines` above `uav_payload_env`, and imports point
down only. `uav_payload_env` (the model, the environments) imports neither `baselines` nor
`agents`; `baselines` (the controllers, their tuner) does not import `agents`. So the environment
installs and runs without the controllers, and the controllers and their tuner without
stable-baselines3 and PyTorch.

Every import statement of a package module counts, at module level or inside a function (a lazy
import is still a dependency of the code that runs it); the scripts at the top (`train.py`,
`benchmark.py`) and `tools/` stand above all three.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("uav_payload_env", "baselines", "agents")  # lowest first
# Third-party packages a layer may import, beyond those of the layers below it (the core
# dependencies and the extras that install with it): torch and stable-baselines3 only in agents.
RL_ONLY = ("torch", "stable_baselines3", "sb3_contrib", "rl_zoo3")


def _imports(path: Path, root: Path = ROOT) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    package = ".".join(path.relative_to(root).with_suffix("").parts[:-1])
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against the module's package
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                found.append((node.lineno, ".".join([*base, node.module] if node.module else base)))
            else:
                found.append((node.lineno, node.module))
    return found


def _modules(layer: str) -> list[Path]:
    return sorted(p for p in (ROOT / layer).rglob("*.py") if "pretrained" not in p.parts)


@pytest.mark.parametrize("layer", LAYERS)
def test_imports_point_down(layer):
    above = LAYERS[LAYERS.index(layer) + 1 :]
    upward = []
    for path in _modules(layer):
        for line, name in _imports(path):
            top = name.split(".")[0]
            if top in above:
                upward.append(f"{path.relative_to(ROOT)}:{line} imports {name}")
    assert not upward, f"{layer} imports a layer above it: {upward}"


@pytest.mark.parametrize("layer", ["uav_payload_env", "baselines"])
def test_lower_layers_need_no_rl_libraries(layer):
    found = [
        f"{path.relative_to(ROOT)}:{line} imports {name}"
        for path in _modules(layer)
        for line, name in _imports(path)
        if name.split(".")[0] in RL_ONLY
    ]
    assert not found, f"{layer} imports an RL library (the rl extra): {found}"


def test_the_checker_sees_an_upward_import(tmp_path):
    """The parser resolves absolute and relative imports, at any depth, so the check can fail."""
    module = tmp_path / "uav_payload_env" / "sub" / "mod.py"
    module.parent.mkdir(parents=True)
    module.write_text(
        "def f():\n    from agents.x import y\n\nfrom ...baselines import z\nfrom .. import w\nimport numpy\n"
    )
    names = sorted(name for _, name in _imports(module, tmp_path))
    assert names == ["agents.x", "baselines", "numpy", "uav_payload_env"]


@pytest.mark.slow
def test_the_tune_extra_alone_runs_the_gains_tuner(tmp_path):
    """Each extra installs what its commands import: a fresh venv with `.[tune]` alone (no torch, no
    stable-baselines3) runs `python -m baselines.tune --smoke` from outside the checkout. The sources
    are copied first (`git ls-files`: tracked and untracked-but-not-ignored files, as
    scripts/check_wheel.sh does), so the build writes nothing into the checkout. The kernels run as
    Python here (NUMBA_DISABLE_JIT=1, the same trials and values): the test is about what the extra
    installs; numba's first compilation of an installed package (about a minute) is
    scripts/check_wheel.sh's."""
    listed = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                            capture_output=True, text=True)  # fmt: skip
    if listed.returncode != 0:
        pytest.skip("not a git checkout: the sources to install are those git lists")
    files = listed.stdout.split()
    src = tmp_path / "src"
    for name in files:
        if (ROOT / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            (src / name).write_bytes((ROOT / name).read_bytes())
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    python = str(venv / "bin" / "python")
    install = subprocess.run([python, "-m", "pip", "install", "--quiet", "--no-compile", f"{src}[tune]"],
                             capture_output=True, text=True, timeout=900)  # fmt: skip
    assert install.returncode == 0, install.stderr[-3000:]
    found = subprocess.run([python, "-c", "import importlib.util as u; print([m for m in ('torch', 'stable_baselines3',"
                            " 'optuna', 'psycopg2') if u.find_spec(m)])"], capture_output=True, text=True, cwd=tmp_path)  # fmt: skip
    assert found.stdout.strip() == "['optuna', 'psycopg2']", found.stderr
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    run = subprocess.run([python, "-m", "baselines.tune", "--smoke", "--no-progress", "--out", str(tmp_path / "run")],
                         cwd=tmp_path, env={**env, "NUMBA_DISABLE_JIT": "1", "MPLBACKEND": "Agg"}, capture_output=True,
                         text=True, timeout=600)  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    assert "trials {'complete': 4}" in run.stdout and (tmp_path / "run" / "dobc.json").is_file()
