"""Every package the project imports is declared in ``pyproject.toml``.

A fresh install holds only what ``pyproject.toml`` declares, so an import of an undeclared
package works on a developer's machine that happens to hold it and fails for a new user. The
imports are read from the source with ``ast`` and mapped to the distributions that provide them
(``importlib.metadata.packages_distributions``):

- a shipped module's imports at load time (outside function bodies) need a core dependency:
  ``pip install -e .`` must be able to import every shipped module;
- a shipped module's deferred imports (inside a function) may need an optional extra instead
  (``plot``, ``pandas``, ``cluster``), never ``dev`` alone;
- the tests may use the ``dev`` extra too.

CI runs the whole suite in a new virtual environment holding only ``.[dev]``, and imports every
shipped module in one holding only the core dependencies (``.ci/run``, ``.ci/core_smoke.py``);
this test names the undeclared import wherever it runs.
"""

from __future__ import annotations

import ast
import re
import sys
import tomllib
from functools import cache
from importlib.metadata import packages_distributions
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ("sim", "server", "presets")
OWN = {*SHIPPED, "tests", "web"}


def canonical(distribution: str) -> str:
    """PEP 503 name: lower case, runs of ``-_.`` as one ``-``."""
    return re.sub(r"[-_.]+", "-", distribution).lower()


def requirement_name(requirement: str) -> str:
    """``"numpy>=1.26"`` -> ``"numpy"`` (extras and markers dropped)."""
    match = re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)", requirement)
    assert match, f"unreadable requirement {requirement!r} in pyproject.toml"
    return canonical(match.group(1))


@cache
def declared() -> dict[str, set[str]]:
    """Group -> declared distributions: ``"core"`` and each optional extra."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    groups = {"core": {requirement_name(r) for r in project["dependencies"]}}
    for extra, requirements in project.get("optional-dependencies", {}).items():
        groups[extra] = {requirement_name(r) for r in requirements}
    return groups


def imports_of(path: Path) -> list[tuple[str, bool]]:
    """(top-level module, imported at load time) for each absolute import of a source file."""
    found: list[tuple[str, bool]] = []

    def visit(node: ast.AST, deferred: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = deferred or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef)
            if isinstance(child, ast.Import):
                found.extend((alias.name.split(".")[0], not deferred) for alias in child.names)
            elif isinstance(child, ast.ImportFrom) and child.level == 0 and child.module:
                found.append((child.module.split(".")[0], not deferred))
            visit(child, inner)

    visit(ast.parse(path.read_text(), filename=str(path)), False)
    return found


def third_party_imports(folders: tuple[str, ...]) -> list[tuple[str, bool, str]]:
    """(top-level module, at load time, file) for every non-stdlib, non-project import."""
    rows = []
    for folder in folders:
        for path in sorted((ROOT / folder).rglob("*.py")):
            for module, at_load in imports_of(path):
                if module not in sys.stdlib_module_names and module not in OWN:
                    rows.append((module, at_load, str(path.relative_to(ROOT))))
    return rows


def undeclared(rows: list[tuple[str, bool, str]], allowed: dict[bool, set[str]]) -> list[str]:
    """A message for each import whose distribution is not in ``allowed[at_load]``."""
    providers = packages_distributions()
    problems = []
    for module, at_load, where in rows:
        distributions = {canonical(d) for d in providers.get(module, [])}
        if not distributions:
            problems.append(f"{where}: `import {module}` is provided by no installed package")
        elif not distributions & allowed[at_load]:
            when = "at load time" if at_load else "in a function"
            problems.append(
                f"{where}: `import {module}` ({when}) needs {sorted(distributions)}, "
                "which pyproject.toml does not declare where this import needs it"
            )
    return sorted(set(problems))


def test_shipped_modules_import_only_declared_packages() -> None:
    groups = declared()
    extras = set().union(*(names for extra, names in groups.items() if extra != "dev"))
    allowed = {True: groups["core"], False: extras}
    assert undeclared(third_party_imports(SHIPPED), allowed) == []


def test_tests_import_only_declared_packages() -> None:
    everything = set().union(*declared().values())
    assert undeclared(third_party_imports(("tests",)), {True: everything, False: everything}) == []


def test_an_undeclared_import_is_named(tmp_path: Path) -> None:
    """The check itself: a module importing a package nobody declares is reported by file."""
    (tmp_path / "sim").mkdir()
    (tmp_path / "sim" / "x.py").write_text("import pytest\n\ndef f():\n    import numpy\n")
    rows = [(m, at_load, "sim/x.py") for m, at_load in imports_of(tmp_path / "sim" / "x.py")]
    problems = undeclared(rows, {True: {"numpy"}, False: {"numpy"}})
    assert problems == [
        "sim/x.py: `import pytest` (at load time) needs ['pytest'], which pyproject.toml "
        "does not declare where this import needs it"
    ]
