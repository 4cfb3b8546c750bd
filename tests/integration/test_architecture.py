"""The rooms of docs/architecture.md: each imports only the rooms below it, and no module imports in a circle.

Every import counts, at the top of a module or inside a function: a lazy import is still a
dependency. Run alone: ``pytest tests/integration/test_architecture.py``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("envs", "agents", "vmap_cli")
MAY_IMPORT = {
    "envs": {"envs"},
    "agents": {"agents", "envs"},
    "vmap_cli.store": {"vmap_cli.store", "agents", "envs"},
    "vmap_cli.experiment": {"vmap_cli.experiment", "vmap_cli.store", "agents", "envs"},
    "vmap_cli.sweep": {"vmap_cli.sweep", "vmap_cli.experiment", "vmap_cli.store", "agents", "envs"},
    "vmap_cli.analysis": {"vmap_cli.analysis", "vmap_cli.experiment", "vmap_cli.store", "agents", "envs"},
    "vmap_cli.cli": {"vmap_cli", "agents", "envs"},
    "vmap_cli": {"vmap_cli.cli"},
}
"""Room -> the rooms it may import (a room is a package prefix; the longest prefix decides)."""


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    """The project modules that module ``name`` imports, anywhere in it."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parent + ([base] if base else []))
            targets = [f"{base}.{alias.name}" for alias in node.names] + [base]
        else:
            continue
        for target in targets:
            while target and target not in known:
                target = target.rpartition(".")[0]
            if target and target.split(".")[0] in PACKAGES and target != name:
                found.add(target)
    return found


def room_of(name: str) -> str:
    return max((room for room in MAY_IMPORT if name == room or name.startswith(room + ".")), key=len)


def within(name: str, rooms: set[str]) -> bool:
    return any(name == room or name.startswith(room + ".") for room in rooms)


GRAPH = {name: imports_of(name, path, set(modules())) for name, path in modules().items()}


def test_each_room_imports_only_the_rooms_below_it() -> None:
    wrong = [
        f"{name} imports {target}"
        for name, targets in sorted(GRAPH.items())
        for target in sorted(targets)
        if not within(target, MAY_IMPORT[room_of(name)])
        and not (target == "vmap_cli" or target.startswith("vmap_cli.") and room_of(target) == "vmap_cli")
    ]
    assert not wrong, "\n".join(wrong)


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each a circle of imports."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in graph.get(node, ()):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def test_no_module_imports_in_a_circle() -> None:
    # a package's __init__ and its own modules are one thing: leave parent-package edges out
    graph = {n: {t for t in ts if not n.startswith(t + ".")} for n, ts in GRAPH.items()}
    assert cycles(graph) == []


@pytest.mark.parametrize(
    ("graph", "expected"),
    [({"a": {"b"}, "b": {"a"}, "c": {"a"}}, [["a", "b"]]), ({"a": {"b"}, "b": set()}, [])],
)
def test_the_circle_finder_finds_circles(graph: dict, expected: list) -> None:
    assert cycles(graph) == expected
