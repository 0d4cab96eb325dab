"""No import cycles in the ``sim`` and ``server`` packages, type-level ones included.

The graph is built from the source with ``ast``, without importing anything. Its nodes are the
modules of both packages (a package is its ``__init__``); its edges are the imports a module
makes when it is loaded or type checked:

- every ``import`` and ``from ... import`` at module level, including those inside ``if`` /
  ``try`` / ``with`` blocks and class bodies, and those under ``if TYPE_CHECKING:`` (a cycle
  a type checker has to untangle is still a cycle between the modules);
- not those inside functions: a deferred import in a function body is a deliberate way to
  break a cycle at run time and is allowed.

Resolution: relative imports are resolved against the importing module's package.
``import a.b.c`` and ``from a.b.c import x`` are an edge to ``a.b.c``; ``from a.b import c``
is an edge to the submodule ``a.b.c`` when ``c`` is one, else to the package ``a.b`` (its
``__init__``). The parent packages Python loads on the way (``a``, ``a.b``) are not edges:
otherwise every submodule would depend on its package's ``__init__``, and a package's
``__init__`` importing its own submodules, which is fine, would make a cycle of every module.
A submodule that imports its package by name (``from a.b import name`` with ``name`` defined
in ``a/b/__init__.py``) does depend on that ``__init__``, and if the ``__init__`` imports the
submodule back, directly or not, that is a cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sim", "server")


def module_files(root: Path = ROOT, packages: tuple[str, ...] = PACKAGES) -> dict[str, Path]:
    """Dotted module name -> source file, for every module of ``packages`` under ``root``."""
    modules = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            modules[".".join(parts)] = path
    return modules


def load_time_imports(tree: ast.Module) -> list[ast.Import | ast.ImportFrom]:
    """The import statements of a module outside function bodies."""
    found: list[ast.Import | ast.ImportFrom] = []

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
                continue
            if isinstance(child, ast.Import | ast.ImportFrom):
                found.append(child)
            visit(child)

    visit(tree)
    return found


def import_graph(root: Path = ROOT, packages: tuple[str, ...] = PACKAGES) -> dict[str, set[str]]:
    """Module -> the modules of ``packages`` it imports (see the module docstring)."""
    files = module_files(root, packages)
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets: set[str] = set()
        for node in load_time_imports(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                targets.update(alias.name for alias in node.names)
                continue
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            for alias in node.names:
                submodule = f"{base}.{alias.name}"
                targets.add(submodule if submodule in files else base)
        graph[name] = {target for target in targets if target in files and target != name}
    return graph


def tangles(graph: dict[str, set[str]]) -> list[set[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm,
    iterative): each module of one reaches every other through imports."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    components: list[set[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            for child in children:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                    break
                if child in on_stack:
                    low[node] = min(low[node], index[child])
            else:
                work.pop()
                if work:
                    parent = work[-1][0]
                    low[parent] = min(low[parent], low[node])
                if low[node] == index[node]:
                    component = set()
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.add(member)
                        if member == node:
                            break
                    if len(component) > 1:
                        components.append(component)
    return components


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One shortest cycle (``[a, b, ..., a]``) per tangle, in a stable order."""
    return sorted(shortest_cycle(graph, component) for component in tangles(graph))


def shortest_cycle(graph: dict[str, set[str]], component: set[str]) -> list[str]:
    """A shortest cycle through the first module (by name) of a strongly connected component."""
    start = min(component)
    previous: dict[str, str] = {}
    frontier = [start]
    while frontier:
        following = []
        for node in frontier:
            for child in sorted(graph[node] & component):
                if child == start:
                    path = [node]
                    while path[-1] != start:
                        path.append(previous[path[-1]])
                    return [*reversed(path), start]
                if child not in previous:
                    previous[child] = node
                    following.append(child)
        frontier = following
    raise AssertionError(f"{sorted(component)} is not strongly connected")


def test_the_graph_sees_the_packages():
    graph = import_graph()
    assert {"sim", "sim.config", "sim.algorithms.registry", "server.viewer.gui"} <= set(graph)
    assert (
        "sim.algorithms.registry" in graph["sim.config"] or "sim.algorithms" in graph["sim.config"]
    )


def test_cycles_are_found():
    """The detector itself: a two-module cycle and a longer one, not a dead end."""
    graph = {"a": {"b"}, "b": {"a", "c"}, "c": {"d"}, "d": {"e"}, "e": {"c"}, "f": {"a"}}
    assert sorted(find_cycles(graph)) == [["a", "b", "a"], ["c", "d", "e", "c"]]
    assert find_cycles({"a": {"b"}, "b": set()}) == []


def test_the_rules_of_the_graph(tmp_path):
    """Relative imports resolve, submodules named in ``from pkg import`` are edges to them,
    TYPE_CHECKING imports count, imports in functions do not, parents are not edges."""
    pkg = tmp_path / "pkg"
    (pkg / "inner").mkdir(parents=True)
    sources = {
        "__init__.py": "from pkg import sub\nfrom pkg.sub import value\n",
        "sub.py": "from . import other\nfrom .inner import deep\nvalue = 1\n",
        "other.py": (
            "from typing import TYPE_CHECKING\n"
            "if TYPE_CHECKING:\n"
            "    from pkg import value\n"
            "def later():\n"
            "    from pkg.sub import value\n"
        ),
        "inner/__init__.py": "",
        "inner/deep.py": "from ..other import later\nimport pkg.inner\n",
    }
    for name, text in sources.items():
        (pkg / name).write_text(text)
    graph = import_graph(tmp_path, ("pkg",))
    assert graph == {
        "pkg": {"pkg.sub"},
        "pkg.sub": {"pkg.other", "pkg.inner.deep"},
        "pkg.other": {"pkg"},
        "pkg.inner": set(),
        "pkg.inner.deep": {"pkg.other", "pkg.inner"},
    }
    assert find_cycles(graph) == [["pkg", "pkg.sub", "pkg.other", "pkg"]]
    (pkg / "other.py").write_text("def later():\n    from pkg import value\n")
    assert find_cycles(import_graph(tmp_path, ("pkg",))) == []


def test_no_import_cycles():
    graph = import_graph()
    lines = []
    for component in sorted(tangles(graph), key=min):
        lines.append(" -> ".join(shortest_cycle(graph, component)))
        for name in sorted(component):
            lines.append(f"    {name} imports {', '.join(sorted(graph[name] & component))}")
    report = "\n".join(lines)
    assert not lines, f"import cycles, each with the imports inside its tangle:\n{report}"
