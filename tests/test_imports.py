"""The import graph of the ``harness`` package: no circles, and no library module
imports the command line.

The graph is read with :mod:`ast` from every module's source (module-level and
function-level imports alike; ``if TYPE_CHECKING:`` blocks are left out because
they never run). Importing a module of a subpackage also runs that subpackage's
``__init__``, so such an import counts as an edge to the subpackage too, unless the
importer is inside it (its ``__init__`` has run already); the top-level
``harness/__init__`` counts only where it is imported by name.
"""

from __future__ import annotations

import ast
from pathlib import Path

import harness

ROOT = Path(harness.__file__).resolve().parent
PKG = "harness"
CLI_MODULES = {"harness.cli", "harness.__main__"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _import_nodes(tree: ast.AST):
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _is_type_checking(node):
            stack.extend(node.orelse)
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        stack.extend(ast.iter_child_nodes(node))


def _package_of(name: str, path: Path) -> str:
    return name if path.name == "__init__.py" else name.rpartition(".")[0]


def import_graph() -> dict[str, set[str]]:
    """Module -> the harness modules it imports (directly or by running a package)."""
    modules = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        package = _package_of(name, path)
        edges: set[str] = set()

        def add(target: str) -> None:
            parts = target.split(".")
            if parts[0] != PKG:
                return
            # the subpackages above the target run first; those above this module
            # have already run (or are running it), and harness/__init__ is left out
            for i in range(2, len(parts)):
                parent = ".".join(parts[:i])
                if parent in modules and not name.startswith(parent + "."):
                    edges.add(parent)
            if target in modules:
                edges.add(target)

        for node in _import_nodes(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    add(alias.name)
                continue
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            for alias in node.names:
                sub = f"{stem}.{alias.name}"
                # "from P import n": the submodule P.n, or a name defined in P itself
                add(sub if sub in modules else stem)
        edges.discard(name)
        graph[name] = edges
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle as a list of modules (first repeated at the end), or None."""
    WHITE, GREY, BLACK = 0, 1, 2
    colour = dict.fromkeys(graph, WHITE)
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        colour[node] = GREY
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if colour.get(nxt, BLACK) == GREY:
                return stack[stack.index(nxt):] + [nxt]
            if colour.get(nxt) == WHITE:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        colour[node] = BLACK
        return None

    for node in sorted(graph):
        if colour[node] == WHITE:
            found = visit(node)
            if found:
                return found
    return None


def test_graph_sees_the_package():
    graph = import_graph()
    assert {"harness.cli", "harness.spec", "harness.cases", "harness.api"} <= set(graph)
    # the reader resolves relative imports, subpackage ones included
    assert "harness.errors" in graph["harness.cases"]
    assert "harness.spec" in graph["harness.cases.base"]


def test_cycle_finder_finds_a_circle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_cycle_in_harness():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import circle: " + " -> ".join(cycle)


def test_only_the_command_line_imports_the_command_line():
    offenders = sorted(m for m, edges in import_graph().items()
                       if "harness.cli" in edges and m not in CLI_MODULES)
    assert offenders == []


def _reachable(graph: dict[str, set[str]], start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        for nxt in graph.get(todo.pop(), ()):
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return seen


def test_the_run_spec_is_a_value_below_the_cases():
    graph = import_graph()
    below = _reachable(graph, "harness.spec")
    assert not below & {"harness.cases", "harness.resolve", "harness.runner"}, below
    # the resolver sits above the cases, the cases above the spec
    assert "harness.cases" in graph["harness.resolve"]
    assert "harness.spec" in _reachable(graph, "harness.cases")

