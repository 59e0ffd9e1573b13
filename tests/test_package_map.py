"""The map of the packages names every module exactly once, and nothing else.

Each package's ``__init__.py`` docstring lists its modules (and subpackages) one line each as
``* ``name`` -- what it owns``; README.md's "Map of the packages" table has one row per package whose
last column names the same modules as ``` `name` (what it owns) ``` items separated by commas. These tests
compare both lists with the files on disk: a module without a line fails, and so does a line naming a
module that does not exist (a stale entry). Nothing is generated: the lists are written by hand.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: directories that hold scripts or tests, not packages of the project
NOT_PACKAGES = {"tests", "benchmarks", "scripts", "docs", "build"}

BULLET = re.compile(r"^\* ``(?P<name>[A-Za-z_][A-Za-z0-9_]*)`` -- \S")
MAP_HEADING = "## Map of the packages"


def packages() -> list[str]:
    """Every package of the project as a relative path (``ga_host/cli``): a directory with ``__init__.py``."""
    found = []
    for init in sorted(ROOT.rglob("__init__.py")):
        rel = init.parent.relative_to(ROOT)
        if rel.parts and rel.parts[0] not in NOT_PACKAGES and not rel.parts[0].startswith("."):
            found.append(rel.as_posix())
    return found


def modules_on_disk(package: str) -> set[str]:
    """The package's modules (``*.py`` but ``__init__``) and its subpackages (directories with ``__init__.py``)."""
    directory = ROOT / package
    names = {p.stem for p in directory.glob("*.py") if p.name != "__init__.py"}
    names |= {p.parent.name for p in directory.glob("*/__init__.py")}
    return names


def docstring_modules(package: str) -> list[str]:
    """The names the package docstring's module lines name, in order (repeats kept)."""
    doc = ast.get_docstring(ast.parse((ROOT / package / "__init__.py").read_text(encoding="utf-8")))
    assert doc, f"{package}/__init__.py has no docstring"
    names = []
    for line in doc.splitlines():
        if line.startswith("* "):
            match = BULLET.match(line)
            assert match, f"{package}/__init__.py: module line not of the form '* ``name`` -- ...': {line!r}"
            names.append(match["name"])
    return names


def without_parentheses(text: str) -> str:
    """``text`` with every (possibly nested) parenthesised span removed."""
    out, depth = [], 0
    for char in text:
        if char == "(":
            depth += 1
        elif char == ")":
            depth -= 1
            assert depth >= 0, f"unbalanced ')' in README map cell: {text!r}"
        elif depth == 0:
            out.append(char)
    assert depth == 0, f"unbalanced '(' in README map cell: {text!r}"
    return "".join(out)


def readme_map() -> dict[str, list[str]]:
    """README.md's map: package (``ga_host/cli``) -> the module names its row's last column names, in order."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert MAP_HEADING in text, f"README.md has no {MAP_HEADING!r} section"
    section = text.split(MAP_HEADING, 1)[1].split("\n## ", 1)[0]
    rows: dict[str, list[str]] = {}
    for line in section.splitlines():
        if not line.startswith("| `"):
            continue
        cells = [cell.strip() for cell in line.strip().strip("|").split(" | ")]
        package = cells[0].strip("`").rstrip("/")
        assert package not in rows, f"README map: two rows for {package!r}"
        items = [item.strip() for item in without_parentheses(cells[-1]).split(",")]
        if items == ["--"]:
            rows[package] = []
            continue
        names = []
        for item in items:
            match = re.fullmatch(r"`([A-Za-z_][A-Za-z0-9_]*)`", item)
            assert match, f"README map row {package!r}: item not of the form '`name` (what it owns)': {item!r}"
            names.append(match[1])
        rows[package] = names
    return rows


PACKAGES = packages()


def test_the_project_has_the_packages_the_map_is_about() -> None:
    assert {"firmware_model", "plant", "bus", "hil", "ga_host", "ga_host/cli"} <= set(PACKAGES)


@pytest.mark.parametrize("package", PACKAGES)
def test_package_docstring_lists_every_module_once(package: str) -> None:
    listed = docstring_modules(package)
    on_disk = modules_on_disk(package)
    assert sorted(on_disk - set(listed)) == [], f"{package}/__init__.py docstring: modules without a line"
    assert sorted(set(listed) - on_disk) == [], f"{package}/__init__.py docstring: lines naming no module (stale)"
    assert len(listed) == len(set(listed)), f"{package}/__init__.py docstring: a module listed twice"


@pytest.mark.parametrize("package", PACKAGES)
def test_readme_map_row_names_every_module_once(package: str) -> None:
    rows = readme_map()
    assert package in rows, f"README.md map: no row for `{package}/`"
    named = rows[package]
    on_disk = modules_on_disk(package)
    assert sorted(on_disk - set(named)) == [], f"README.md map row `{package}/`: modules not named"
    assert sorted(set(named) - on_disk) == [], f"README.md map row `{package}/`: names of no module (stale)"
    assert len(named) == len(set(named)), f"README.md map row `{package}/`: a module named twice"


def test_readme_map_has_no_row_for_a_package_that_is_gone() -> None:
    stale = {package for package, named in readme_map().items() if named and package not in PACKAGES}
    assert stale == set(), "README.md map: rows naming modules of no package"
