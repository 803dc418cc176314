"""The layering of docs/architecture.md, checked on the source: the flow runs one way and has no cycle.

    cli  ->  stages (record, calibrate, localize, bench, simulate)  ->  algorithms, io  ->  model, errors

Every ``import`` of a ``uwbcli`` module is counted, at module level or inside a function (a lazy import is
still a dependency). ``TYPE_CHECKING`` imports count too: a type that lives in the wrong layer is a wrong-way
dependency all the same.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "uwbcli"

# layer of each top-level part of the package; a module may import its own layer's modules or lower layers
LAYERS = {"errors": 0, "model": 1, "algorithms": 2, "io": 2, "record": 3, "calibrate": 3, "localize": 3,
          "bench": 3, "simulate": 3, "survey": 3, "plan": 3, "doctor": 3, "cli": 4, "api": 4,
          "parallel": 2}  # parallel: where work units run (local processes, Dask); imports errors only
# stages may use one another only in this direction (bench runs localize; the Monte Carlo simulates)
STAGE_USES = {"bench": {"localize", "simulate", "calibrate"}, "calibrate": {"localize"}, "simulate": set(),
              "localize": set(), "record": set(), "survey": {"localize", "calibrate"}, "plan": {"bench"},
              "doctor": {"localize", "calibrate"}}
MAX_LINES = 400


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path) -> set[str]:
    """Every uwbcli module ``path`` imports (absolute names)."""
    tree = ast.parse(path.read_text(), str(path))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("uwbcli"))
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("uwbcli"):
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)  # `from uwbcli.io import track`
    modules = {module_name(p) for p in PACKAGE.rglob("*.py")}
    return {name for name in found if name in modules}


def part(module: str) -> str:
    pieces = module.split(".")
    return pieces[1] if len(pieces) > 1 else ""


SOURCES = sorted(PACKAGE.rglob("*.py"))
GRAPH = {module_name(p): imports(p) for p in SOURCES}


@pytest.mark.parametrize("module", sorted(m for m in GRAPH if part(m)))
def test_imports_flow_one_way(module: str) -> None:
    own = part(module)
    assert own in LAYERS, f"{module}: a new top-level part; give it a layer here and in docs/architecture.md"
    for target in GRAPH[module]:
        other = part(target)
        if not other or other == own:
            continue
        assert LAYERS[other] <= LAYERS[own], f"{module} imports {target}: {own} may not depend on {other}"
        if LAYERS[other] == LAYERS[own] == 3:
            assert other in STAGE_USES[own], f"{module} imports {target}: stage {own} may not use stage {other}"
        if LAYERS[other] == LAYERS[own] == 2:
            pytest.fail(f"{module} imports {target}: algorithms and io do not depend on each other")


def test_no_import_cycle() -> None:
    """No cycle among modules (a package's __init__ re-exporting its submodules is not a cycle)."""
    def edges(m: str) -> set[str]:
        return {t for t in GRAPH[m] if not (m.startswith(t + ".") or t.startswith(m + "."))}

    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for t in edges(m):
            if state.get(t) == 1:
                cycle = stack[stack.index(t):] + [t]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state:
            visit(m)


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_module_size(path: Path) -> None:
    lines = len(path.read_text().splitlines())
    assert lines <= MAX_LINES, f"{path.relative_to(PACKAGE)}: {lines} lines (split it: one concern per module)"


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_generated_source(path: Path) -> None:
    """No source is built at run time: no exec, eval or compile() of Python code."""
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in ("exec", "eval",
                                                                                             "compile"):
            pytest.fail(f"{path.relative_to(PACKAGE)}:{node.lineno}: {node.func.id}() builds code at run time")
