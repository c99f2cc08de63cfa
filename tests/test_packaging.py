"""What pyproject.toml puts in the wheel, checked without building it.

The build itself (wheel installed in a clean venv, used from outside the checkout) is
scripts/check_wheel.sh, run by CI.
"""

from __future__ import annotations

import glob
import importlib
import importlib.util
import inspect
import os
import re
from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib", reason="tomllib needs Python 3.11")

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
SETUPTOOLS = PYPROJECT["tool"]["setuptools"]
FIND = SETUPTOOLS["packages"]["find"]
# Console-script targets another engineer is still writing: skipped (not failed) while absent.
PENDING_MODULES = {"agents.train", "agents.benchmark", "baselines.tune"}
# Directories of data files the code reads at run time (relative to the repository root).
DATA_DIRS = ("agents/pretrained", "baselines/tuned")


def _discovered_packages() -> set[str]:
    import setuptools

    finder = setuptools.find_namespace_packages if FIND.get("namespaces", True) else setuptools.find_packages
    return set(finder(where=str(ROOT), include=FIND["include"], exclude=FIND.get("exclude", ())))


def _packages_in_tree() -> set[str]:
    """Dotted names of the directories under the top-level packages that hold an __init__.py."""
    tops = [pattern.rstrip("*").rstrip(".") for pattern in FIND["include"]]
    found = set()
    for top in tops:
        for init in (ROOT / top).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT)
            # A package only if every directory above it is one too (what an import needs).
            if all((ROOT / Path(*rel.parts[: i + 1]) / "__init__.py").is_file() for i in range(len(rel.parts))):
                found.add(".".join(rel.parts))
    return found


def _data_files(data_dir: str) -> list[Path]:
    files = []
    for dirpath, dirnames, filenames in os.walk(ROOT / data_dir):
        dirnames[:] = [d for d in dirnames if d != "__pycache__"]
        files += [Path(dirpath, name) for name in filenames]
    return sorted(files)


def _package_data_matches(package: str) -> set[Path]:
    """Files matched by the package-data globs of `package`, expanded as setuptools expands them."""
    package_dir = ROOT / package.replace(".", "/")
    matched = set()
    for pattern in SETUPTOOLS.get("package-data", {}).get(package, []):
        matched |= {Path(p).resolve() for p in glob.glob(str(package_dir / pattern), recursive=True)}
    return {p for p in matched if p.is_file()}


def test_discovery_finds_every_package_of_the_tree():
    discovered = _discovered_packages()
    assert "uav_payload_env.wind" in discovered
    assert discovered == _packages_in_tree()


def test_tests_tools_and_docs_are_not_packaged():
    discovered = _discovered_packages()
    assert not {name for name in discovered if name.split(".")[0] in ("tests", "tools", "docs")}


@pytest.mark.parametrize("data_dir", DATA_DIRS)
def test_every_data_file_matches_the_package_data_globs(data_dir):
    if not (ROOT / data_dir).is_dir():
        pytest.skip(f"{data_dir} does not exist yet")
    files = _data_files(data_dir)
    assert files, f"{data_dir} is empty"
    package = data_dir.split("/")[0]
    matched = _package_data_matches(package)
    missing = [str(f.relative_to(ROOT)) for f in files if f.resolve() not in matched]
    assert not missing, f"not matched by [tool.setuptools.package-data] {package}: {missing}"


def test_shipped_policies_are_in_the_package_data():
    matched = _package_data_matches("agents")
    for run in ("residual_dobc_tuned", "residual_reference_tuned", "ppo_scratch"):
        for name in ("best/model.zip", "best/vecnormalize.npz", "best/meta.json", "config.json", "eval.csv"):
            assert (ROOT / "agents/pretrained" / run / name).resolve() in matched, f"{run}/{name}"
        for name in ("model.zip", "vecnormalize.npz", "result.json", "seeds.json"):
            assert (ROOT / "agents/pretrained" / run / name).resolve() in matched, f"{run}/{name}"


def test_license_metadata_is_the_pep_639_form():
    project = PYPROJECT["project"]
    assert isinstance(project["license"], str), "license must be an SPDX expression, not a table"
    # setuptools rejects license classifiers next to a license expression.
    assert not [c for c in project.get("classifiers", []) if c.startswith("License ::")]
    for pattern in project["license-files"]:
        assert glob.glob(str(ROOT / pattern)), f"license-files pattern {pattern!r} matches no file"
    (requirement,) = [r for r in PYPROJECT["build-system"]["requires"] if r.startswith("setuptools")]
    lower = re.fullmatch(r"setuptools>=(\d+)(\.\d+)*", requirement)
    assert lower and int(lower.group(1)) >= 77, f"{requirement}: license expressions need setuptools>=77"


@pytest.mark.parametrize("script", sorted(PYPROJECT["project"]["scripts"]))
def test_console_script_target_exists(script):
    module_name, _, attr = PYPROJECT["project"]["scripts"][script].partition(":")
    if module_name in PENDING_MODULES and importlib.util.find_spec(module_name) is None:
        pytest.skip(f"{script}: module {module_name} is not written yet")
    main = getattr(importlib.import_module(module_name), attr)
    parameters = list(inspect.signature(main).parameters.values())
    # main(argv=None) -> int: the console script calls main() and exits with its return value.
    assert parameters and parameters[0].default is None, f"{module_name}.{attr} should be main(argv=None)"
