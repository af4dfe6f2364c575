"""The repository explains itself: every docs/ file (and docs/design.md section) a docstring,
comment or the README points at exists in the repository, and the layout tree of docs/design.md
section 3 names every module of the packages, and no other."""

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


def layout_tree_modules() -> set[str]:
    """The ``.py`` files the layout tree of docs/design.md section 3 names, as paths from the
    repository root: a line ``  name/`` opens a folder below the one of the line less indented."""
    section = (ROOT / "docs" / "design.md").read_text().split("## 3. ", 1)[1]
    tree = section.split("```\n", 2)[1]
    named, folders = set(), []  # folders: (indent, name) of the open folders
    for line in tree.splitlines():
        indent = len(line) - len(line.lstrip())
        entry = line.split()[0]
        folders = [(i, name) for i, name in folders if i < indent]
        path = "/".join([name for _, name in folders] + [entry.rstrip("/")])
        if entry.endswith("/"):
            folders.append((indent, entry.rstrip("/")))
        elif entry.endswith(".py"):
            named.add(path)
    return named


def package_modules() -> set[str]:
    return {
        path.relative_to(ROOT).as_posix()
        for package in ("agents", "roundabout_env")
        for path in (ROOT / package).rglob("*.py")
    }


def tree_mismatch(named: set[str], modules: set[str]) -> tuple[list[str], list[str]]:
    """(modules the tree names that do not exist, modules it does not name); a package's
    ``__init__.py`` may go unnamed."""
    return sorted(named - modules), sorted(m for m in modules - named if not m.endswith("__init__.py"))


def test_the_layout_tree_names_every_module_and_only_modules_that_exist():
    named = layout_tree_modules()
    assert "agents/drivers/level_k.py" in named and "roundabout_env/env.py" in named  # the parser works
    not_existing, unnamed = tree_mismatch(named, package_modules())
    assert not not_existing, f"docs/design.md section 3 names modules that do not exist: {not_existing}"
    assert not unnamed, f"docs/design.md section 3 does not name these modules: {unnamed}"


def test_the_layout_check_finds_a_module_added_or_removed_without_the_tree():
    named, modules = layout_tree_modules(), package_modules()
    assert tree_mismatch(named, modules | {"agents/drivers/new.py"}) == ([], ["agents/drivers/new.py"])
    assert tree_mismatch(named | {"agents/media/keyboard.py"}, modules) == (["agents/media/keyboard.py"], [])
