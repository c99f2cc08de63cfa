"""Every test that README.md and docs/*.md cite (`tests/test_x.py::test_y`, `::test_y`, and
`::test_y*` for every test whose name starts so) exists."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _defines(source: str, name: str, prefix: bool) -> bool:
    suffix = r"\w*" if prefix else ""
    return re.search(r"def " + name + suffix + r"\(", source) is not None


def test_cited_test_files_and_tests_exist():
    text = "".join(p.read_text() for p in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))])
    tests = {p.name: p.read_text() for p in (ROOT / "tests").glob("test_*.py")}
    every = "".join(tests.values())
    missing = []
    for file, name, star in sorted(set(re.findall(r"(test_[a-z0-9_]+\.py)(?:::(test_\w+)(\*?))?", text))):
        if file not in tests:
            missing.append(file)
        elif name and not _defines(tests[file], name, bool(star)):
            missing.append(f"{file}::{name}")
    for name, star in sorted(set(re.findall(r"::(test_\w+)(\*?)", text))):
        if not _defines(every, name, bool(star)):
            missing.append(f"::{name}")
    assert not missing, f"cited but not found: {missing}"


def test_cited_files_exist():
    """Paths of the repository that README.md and docs/*.md name (tools/, docs/, scripts/, tests/,
    the packages) exist, so a reader is never sent to a file that was removed."""
    text = "".join(p.read_text() for p in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))])
    pattern = r"`((?:tools|docs|scripts|tests|agents|baselines|uav_payload_env)/[\w./-]+\.(?:py|md|json|csv|png|sh))`"
    missing = sorted({path for path in re.findall(pattern, text) if not (ROOT / path).exists()})
    assert not missing, f"cited but not in the repository: {missing}"


def test_the_project_speaks_of_itself_only():
    """No tracked text file speaks of how the project was developed (its work periods, its
    numbered tickets): the README, docs, code, tests and help texts describe the project as it is."""
    import subprocess

    period, ticket = "ses" + "sion", "iss" + "ue"  # spelled apart so that this file passes its own test
    words = re.compile(rf"\b{period}s?\b|\b{ticket} #?[0-9]+", re.IGNORECASE)
    names = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    hits = []
    for name in names:
        path = ROOT / name
        if not path.is_file() or path.suffix in (".png", ".zip", ".npz"):
            continue
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            continue
        hits += [f"{name}:{i}" for i, line in enumerate(text.splitlines(), 1) if words.search(line)]
    assert not hits, f"the development process is mentioned in: {hits}"
