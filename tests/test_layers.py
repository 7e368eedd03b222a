"""The shape of the house: no import cycle between packages, and a functional core (services/core) that
imports no bus, no CLI and no service."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

from conftest import ROOT

CORE_MAY_IMPORT = {"schemas", "services.core", "numpy", "pydantic", "cv2"}


def imports_of(path: Path) -> set[str]:
    """Every absolute module name a file imports (at the top or inside a function)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return names


def package_of(module: str) -> str:
    """services.robot_io.twin.robot -> services.robot_io; schemas.keys -> schemas; services.cli -> services.cli."""
    parts = module.split(".")
    return ".".join(parts[:2]) if parts[0] == "services" and len(parts) > 1 else parts[0]


def package_graph() -> dict[str, dict[str, list[str]]]:
    """package -> {package it imports: [the files that do]}, ours only, without self-imports."""
    graph: dict[str, dict[str, list[str]]] = defaultdict(lambda: defaultdict(list))
    for path in sorted([*(ROOT / "services").rglob("*.py"), *(ROOT / "schemas").rglob("*.py")]):
        rel = path.relative_to(ROOT)
        source = package_of(".".join(rel.with_suffix("").parts))
        for name in imports_of(path):
            target = package_of(name)
            if name.split(".")[0] in ("services", "schemas") and target != source:
                graph[source][target].append(str(rel))
    return graph


def cycles(graph: dict[str, dict[str, list[str]]]) -> list[list[str]]:
    """The strongly connected components of more than one package (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.get(v, {}):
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

    for v in list(graph):
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_a_cycle_and_only_one():
    graph = {"a": {"b": ["a.py"]}, "b": {"c": ["b.py"]}, "c": {"a": ["c.py"]}, "d": {"a": ["d.py"]}}
    assert cycles(graph) == [["a", "b", "c"]]
    assert cycles({"a": {"b": ["a.py"]}, "b": {}}) == []


def test_no_import_cycle_between_packages():
    graph = package_graph()
    assert graph["services.robot_io"] and graph["services.controller"]  # the walk found the imports
    found = cycles(graph)
    assert found == [], "\n".join(f"{a} -> {b}: {graph[a][b]}" for c in found for a in c for b in c if b in graph[a])


def test_the_core_imports_no_bus_no_cli_and_no_service():
    core = ROOT / "services" / "core"
    wrong = {f"{path.relative_to(ROOT)}: {name}" for path in core.rglob("*.py") for name in imports_of(path)
             if not any(name == ok or name.startswith(ok + ".") for ok in CORE_MAY_IMPORT)
             and name.split(".")[0] not in ("__future__", "base64", "collections", "dataclasses", "math", "threading",
                                            "typing")}
    assert wrong == set()
