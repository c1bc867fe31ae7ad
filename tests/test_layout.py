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
    "network": 2, "arm": 2, "dynamics": 2, "trajectory": 2, "schedule": 2,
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


# --- the shape of the code (issue 20): sizes, and no spelled-out choices ----

MAX_MODULE_LINES = 600          # Python and C (the C core, the FMU glue)
MAX_FUNCTION_LINES = 60


def _sources():
    return sorted(p for p in PACKAGE.rglob("*") if p.suffix in (".py", ".c", ".inc", ".h"))


def test_no_module_over_600_lines():
    long = [f"{p.relative_to(PACKAGE)}: {n} lines" for p in _sources()
            if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES]
    assert not long, "\n".join(long)


def test_no_function_over_60_lines():
    long = [f"{p.relative_to(PACKAGE)}:{node.lineno} {node.name}: {node.end_lineno - node.lineno + 1} lines"
            for p in _sources() if p.suffix == ".py"
            for node in ast.walk(ast.parse(p.read_text()))
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
            and node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES]
    assert not long, "\n".join(long)


def _choices() -> dict[str, str]:
    """Every value of the enums of a choice -> the enum's name."""
    from drakesync.results import RunStatus
    from drakesync.scenario import ControllerKind, DelayModel, Engine, LossModel
    return {str(m): e.__name__ for e in (DelayModel, LossModel, ControllerKind, Engine, RunStatus) for m in e}


# Arguments and keywords whose value is a choice.
_CHOICE_NAMES = {"model", "models", "engine", "controller", "loss_model", "status"}


def _strings(node):
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        yield node
    elif isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        for element in node.elts:
            yield from _strings(element)


def _spelled_choices(tree: ast.AST, choices: dict[str, str]):
    """String constants of a choice where code compares, passes or lists
    them (a docstring or a label that shares the word is not one)."""
    for node in ast.walk(tree):
        found = []
        if isinstance(node, ast.Compare):
            found = [c for operand in (node.left, *node.comparators) for c in _strings(operand)]
        elif isinstance(node, ast.keyword) and node.arg in _CHOICE_NAMES:
            found = list(_strings(node.value))
        elif isinstance(node, ast.arguments):
            named = node.args[len(node.args) - len(node.defaults):] + node.kwonlyargs
            found = [c for arg, default in zip(named, [*node.defaults, *node.kw_defaults])
                     if default is not None and arg.arg in _CHOICE_NAMES for c in _strings(default)]
        elif isinstance(node, (ast.Tuple, ast.List, ast.Set)) and len(node.elts) > 1:
            words = list(_strings(node))
            if len(words) == len(node.elts) and len({choices.get(c.value) for c in words}) == 1:
                found = words
        yield from (c for c in found if c.value in choices)


def _unique(constants):
    return {(c.lineno, c.col_offset): c for c in constants}.values()


def test_no_choice_is_spelled_outside_its_enum():
    """`"paper"`, `"exact"`, `"converged"`: the StrEnums, everywhere."""
    choices = _choices()
    spelled = [f"{p.relative_to(PACKAGE)}:{c.lineno}: {c.value!r} (use {choices[c.value]})"
               for p in _sources() if p.suffix == ".py"
               for c in _unique(_spelled_choices(ast.parse(p.read_text()), choices))]
    assert not spelled, "\n".join(spelled)
