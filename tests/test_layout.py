"""The package's floors: each module imports only modules on its own floor
or below, and no import cycle exists anywhere in drakesync (function-level
imports included)."""

import ast
from pathlib import Path

import pytest
from paths import PACKAGE

# Module (or package) -> floor, as ../shared/DESIGN.md's table; a module
# inside a package takes the package's floor unless named itself.  Where this
# differs from the table: timegrid sits with the scenario (its checks count
# periods too), random_networks builds scenarios, network_link is a Drake
# system like the controllers, plots sits with the analysis (both the
# analysis and the sweep pictures build on its figure helpers).
FLOORS = {
    "errors": 0, "style": 0,
    "scenario": 1, "random_networks": 1, "timegrid": 1,
    "network": 2, "arm": 2, "trajectory": 2, "schedule": 2,
    "plan": 3, "limits": 3,
    "controller": 4, "controller_compiled": 4, "network_link": 4,
    "diagram": 5, "results": 5,
    "engines": 6, "simulate": 6, "exact": 6, "native": 6,
    "fmu": 7, "analysis": 7, "plots": 7,
    "sweep": 8, "animation": 8, "figures": 8,
    "cli": 9,
}


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """drakesync modules that `path` imports, anywhere in the file."""
    found = set()
    package = _module_name(path)
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("drakesync")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + (path.name == "__init__.py")]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            if module.startswith("drakesync"):
                found.add(module)
                found |= {f"{module}.{a.name}" for a in node.names}
    return found


def _graph() -> dict[str, set[str]]:
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")
               if "slave" not in p.relative_to(PACKAGE).parts}
    return {name: {m for m in _imports(path) if m in modules and m != name}
            for name, path in modules.items()}


def _floor(module: str) -> int:
    parts = module.split(".")[1:]
    for k in range(len(parts), 0, -1):
        if ".".join(parts[:k]) in FLOORS:
            return FLOORS[".".join(parts[:k])]
    raise KeyError(f"{module}: no floor in FLOORS (add it)")


def test_every_module_has_a_floor():
    for module in _graph():
        if module != "drakesync":
            _floor(module)


def test_no_module_imports_a_higher_floor():
    bad = [f"{a} (floor {_floor(a)}) imports {b} (floor {_floor(b)})"
           for a, targets in _graph().items() if a != "drakesync"
           for b in targets if b != "drakesync" and _floor(b) > _floor(a)]
    assert not bad, "\n".join(bad)


def test_no_import_cycle():
    graph = {a: {b for b in targets if not a.startswith(b + ".")} for a, targets in _graph().items()}
    state: dict[str, int] = {}

    def visit(node, path):
        state[node] = 1
        for nxt in graph.get(node, ()):
            if state.get(nxt) == 1:
                pytest.fail("import cycle: " + " -> ".join(path[path.index(nxt):] + [nxt]))
            if nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for node in graph:
        if node not in state:
            visit(node, [node])
