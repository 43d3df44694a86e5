"""The package's shape, measured from its source: small functions and classes, no import
cycles between modules (imports inside functions count), the mapping method told apart in
one place. (ruff, mypy and the layer contract run before the tests: Makefile, `make test`.)"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import grimp

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "platoon_slam"
MAX_FUNCTION_LINES, MAX_CLASS_LINES = 60, 250


def _definitions():
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                yield path.relative_to(PACKAGE), node, node.end_lineno - node.lineno + 1


def test_no_function_over_60_lines_and_no_class_over_250():
    long = [
        f"{path.as_posix()}:{node.lineno} {node.name} ({lines} lines)"
        for path, node, lines in _definitions()
        if lines > (MAX_CLASS_LINES if isinstance(node, ast.ClassDef) else MAX_FUNCTION_LINES)
    ]
    assert not long, long


def _cycles(graph: grimp.ImportGraph) -> list[set[str]]:
    """The strongly connected groups of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[set[str]] = []

    def visit(module: str) -> None:
        index[module] = low[module] = len(index)
        stack.append(module)
        for other in graph.find_modules_directly_imported_by(module):
            if other not in index:
                visit(other)
                low[module] = min(low[module], low[other])
            elif other in stack:
                low[module] = min(low[module], index[other])
        if low[module] == index[module]:
            group = set()
            while not group or module not in group:
                group.add(stack.pop())
            if len(group) > 1:
                found.append(group)

    for module in sorted(graph.modules):
        if module not in index:
            visit(module)
    return found


def test_the_cycle_finder_finds_a_cycle():
    graph = grimp.ImportGraph()
    for a, b in (("p.a", "p.b"), ("p.b", "p.c"), ("p.c", "p.a"), ("p.c", "p.d")):
        graph.add_import(importer=a, imported=b)
    assert _cycles(graph) == [{"p.a", "p.b", "p.c"}]


def test_no_import_cycle_between_modules():
    assert _cycles(grimp.build_graph("platoon_slam")) == []


def test_the_method_is_told_apart_only_in_the_methods_factory():
    told = [
        f"{path}:{k}"
        for path in sorted(PACKAGE.rglob("*.py"))
        for k, line in enumerate(path.read_text().splitlines(), start=1)
        if re.search(r"\.method\s*(==|!=|in\b)", line) and path.relative_to(PACKAGE).as_posix() != "mapper/methods.py"
    ]
    assert not told, told


def test_no_test_touches_a_private_attribute_of_the_mapper():
    private = re.compile(r"\bmapper\.(_[a-z]\w*)")
    touched = [
        f"{path.name}:{k}"
        for path in sorted(Path(__file__).parent.glob("test_*.py"))
        for k, line in enumerate(path.read_text().splitlines(), start=1)
        if private.search(line) and path.name != Path(__file__).name
    ]
    assert not touched, touched


def test_every_import_of_the_package_in_tests_and_benchmarks_resolves():
    """A module moved or a name renamed must take its importers along: benchmarks are not run
    by the tests, so a stale import there would only show when someone measures."""
    import importlib
    import importlib.util

    root = PACKAGE.parents[1]
    stale = []
    for path in sorted([*(root / "tests").glob("*.py"), *(root / "benchmarks").glob("*.py")]):
        for node in ast.walk(ast.parse(path.read_text())):
            if not (isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("platoon_slam")):
                continue
            module = importlib.import_module(node.module)
            for alias in node.names:
                if not hasattr(module, alias.name) and importlib.util.find_spec(f"{node.module}.{alias.name}") is None:
                    stale.append(f"{path.name}:{node.lineno} {node.module}.{alias.name}")
    assert not stale, stale
