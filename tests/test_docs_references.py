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
