"""The import graph of src/: no circle, and no module imports an entry point (issue 15).

Every import counts, those inside functions included: an import placed in a function to
dodge a circle is still a circle."""

from __future__ import annotations

import ast
from pathlib import Path

from tests.conftest import REPO

# The command-line entry points: they sit on top and only import downwards.
ENTRY_POINTS = {"src.train", "src.evaluate", "src.encode", "src.export", "src.report",
                "src.bench", "src.data.download"}


def _modules() -> dict[str, Path]:
    mods = {}
    for path in sorted((REPO / "src").rglob("*.py")):
        parts = path.relative_to(REPO).with_suffix("").parts
        mods[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return mods


def import_graph() -> dict[str, set[str]]:
    """{module: the src modules it imports anywhere in its file}."""
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                graph[name] |= {a.name for a in node.names if a.name in mods}
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    kept = package.split(".")[:len(package.split(".")) - node.level + 1]
                    base = ".".join(kept + ([base] if base else []))
                for alias in node.names:
                    target = f"{base}.{alias.name}"
                    if target in mods or base in mods:
                        graph[name].add(target if target in mods else base)
        graph[name].discard(name)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_import_graph_has_no_circle():
    assert _cycles(import_graph()) == []


def test_the_graph_walk_sees_imports_inside_functions():
    graph = import_graph()
    assert "src.sweep" in graph["src.scoring"]  # a top-level import
    # src.evaluation.tasks imports src.evaluation.cluster only inside _evaluate():
    assert "src.evaluation.cluster" in graph["src.evaluation.tasks"]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_module_imports_an_entry_point():
    graph = import_graph()
    assert ENTRY_POINTS <= set(graph)
    upward = sorted((m, t) for m, targets in graph.items() for t in targets & ENTRY_POINTS
                    if m not in ENTRY_POINTS)
    assert upward == []
