"""The package's module-level import graph has no cycles (read from the source, not
by importing it)."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "prdc_torchrl"


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _top_level_imports(path: Path, name: str, modules: set[str]) -> set[str]:
    """The package modules that ``path`` imports when it is imported: module-level
    statements only (imports inside functions run later and cannot form a cycle at
    import time), ``if TYPE_CHECKING:`` blocks left out."""
    is_package = path.name == "__init__.py"
    tree = ast.parse(path.read_text())
    found = set()

    def visit(statements):
        for node in statements:
            if isinstance(node, ast.If):
                test = ast.unparse(node.test)
                if "TYPE_CHECKING" not in test:
                    visit(node.body)
                visit(node.orelse)
            elif isinstance(node, ast.Try):
                for block in (node.body, node.orelse, node.finalbody, *[h.body for h in node.handlers]):
                    visit(block)
            elif isinstance(node, ast.Import):
                found.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = name.split(".") if is_package else name.split(".")[:-1]
                    base = base[: len(base) - (node.level - 1)]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                found.add(target)
                found.update(f"{target}.{alias.name}" for alias in node.names)

    visit(tree.body)
    return {m for m in found if m in modules and m != name}


def import_graph() -> dict[str, set[str]]:
    paths = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    modules = set(paths)
    graph = {}
    for name, path in paths.items():
        graph[name] = _top_level_imports(path, name, modules)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node):
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                cycle = visit(nxt)
                if cycle:
                    return cycle
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            cycle = visit(node)
            if cycle:
                return cycle
    return None


def test_the_package_import_graph_has_no_cycles():
    graph = import_graph()
    assert len(graph) > 50
    assert find_cycle(graph) is None, " -> ".join(find_cycle(graph))


def test_the_cycle_check_finds_a_planted_cycle():
    graph = import_graph()
    # A config module importing the wiring that imports it (the layering the package avoids).
    planted = dict(graph)
    planted["prdc_torchrl.config.td3"] = graph["prdc_torchrl.config.td3"] | {"prdc_torchrl.algorithms.prdc"}
    planted["prdc_torchrl.algorithms.prdc"] = graph["prdc_torchrl.algorithms.prdc"] | {"prdc_torchrl.config.td3"}
    cycle = find_cycle(planted)
    assert cycle is not None and cycle[0] == cycle[-1]


@pytest.mark.parametrize("source, expected", [
    ("from .b import x\n", {"pkg.b", "pkg.b.x"}),
    ("from . import b\n", {"pkg", "pkg.b"}),
    ("import pkg.b\n", {"pkg.b"}),
    ("def f():\n    from .b import x\n", set()),
    ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .b import x\n", set()),
])
def test_the_graph_reads_module_level_imports_only(tmp_path, source, expected):
    path = tmp_path / "a.py"
    path.write_text(source)
    modules = {"pkg", "pkg.a", "pkg.b", "pkg.b.x"}
    assert _top_level_imports(path, "pkg.a", modules) == expected - {"pkg.a"}
