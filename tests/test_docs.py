"""The repository explains itself: every docs/ file (and docs/design.md section) a docstring,
comment or the README points at exists in the repository."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SOURCES = [
    *sorted((ROOT / "agents").rglob("*.py")),
    *sorted((ROOT / "roundabout_env").rglob("*.py")),
    *sorted((ROOT / "benchmarks").glob("*.py")),
    *sorted((ROOT / "tests").glob("*.py")),
    ROOT / "README.md",
]


def test_every_pointer_into_docs_resolves():
    pointers = {
        (path.name, match)
        for path in SOURCES
        for match in re.findall(r"docs/[\w.\-]+\.(?:md|png|gif)", path.read_text())
    }
    assert len(pointers) > 10  # the sources do point into docs/
    missing = sorted((name, target) for name, target in pointers if not (ROOT / target).is_file())
    assert not missing, missing


def test_design_sections_cited_exist():
    headings = set(re.findall(r"^## (\d+)\. ", (ROOT / "docs" / "design.md").read_text(), flags=re.MULTILINE))
    cited = {
        number
        for path in SOURCES
        for numbers in re.findall(r"docs/design\.md sections? ([\d ,and]+)", path.read_text())
        for number in re.findall(r"\d+", numbers)
    }
    assert cited and cited <= headings, (cited, headings)


def test_no_pointer_to_a_design_file_outside_the_repository():
    offenders = [
        path.name
        for path in SOURCES
        if path.name != "test_docs.py" and re.search(r"(?<!docs/)\bDESIGN\.md", path.read_text())
    ]
    assert not offenders, offenders
