"""The package layering: a package imports only the packages its row of README.md's "Map of the packages" names
(``ALLOWED`` below), read from the source with ``ast``: top-level and in-function imports alike, so a lazy import
cannot hide a wrong dependency."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("firmware_model", "firmware", "plant", "bus", "hil", "ga_host")
#: which project packages each package may import (itself always)
ALLOWED = {
    "firmware_model": set(),
    "plant": {"firmware_model"},
    "bus": {"firmware_model"},
    "firmware": {"firmware_model", "bus"},
    "hil": {"firmware_model", "firmware", "plant", "bus"},
    "ga_host": {"firmware_model", "firmware", "plant", "bus", "hil"},
}


def imports_of(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every import statement in a file, at any depth."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.lineno, node.module))
            out += [(node.lineno, f"{node.module}.{a.name}") for a in node.names]
    return out


def _files(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("package", PACKAGES)
def test_package_imports_only_what_its_layer_allows(package):
    bad = []
    for f in _files(package):
        for line, mod in imports_of(f):
            top = mod.split(".")[0]
            if top in PACKAGES and top != package and top not in ALLOWED[package]:
                bad.append(f"{f.relative_to(ROOT)}:{line} imports {mod}")
    assert not bad, "\n".join(bad)


def test_nothing_outside_the_cli_imports_the_cli():
    bad = []
    for package in PACKAGES:
        for f in _files(package):
            if (ROOT / "ga_host" / "cli") in f.parents:
                continue
            bad += [
                f"{f.relative_to(ROOT)}:{line} imports {mod}"
                for line, mod in imports_of(f)
                if mod == "ga_host.cli" or mod.startswith("ga_host.cli.")
            ]
    assert not bad, "\n".join(bad)


def test_no_test_module_imports_another():
    tests = {p.stem for p in (ROOT / "tests").glob("test_*.py")}
    bad = [
        f"{f.name}:{line} imports {mod}"
        for f in (ROOT / "tests").glob("*.py")
        for line, mod in imports_of(f)
        if mod.split(".")[0] in tests
    ]
    assert not bad, "\n".join(bad)


def test_the_checker_sees_lazy_imports(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("def f():\n    from bus.spec import open_bus\n    import hil.bench\n")
    assert [m for _, m in imports_of(f)] == ["bus.spec", "bus.spec.open_bus", "hil.bench"]
