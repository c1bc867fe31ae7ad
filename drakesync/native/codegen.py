"""C source of each arm model's dynamics: the recursive algorithms of
`drakesync.dynamics` traced into straight-line C, computed for several
robots at once (one per lane of a vector, lanes.c).

For one model, with the controller model's mass scale s (every body's
spatial inertia s times its own, as `arm.make_controller_model` scales the
masses) and an acceleration a (the controller's v̇_des):

    tau           M(q, s) a + b(q, v, s), the controller's torque (7): one
                  recursive Newton-Euler pass at q̈ = a, with gravity and the
                  joints' damping D
    r             tau − M(q, 1) a − b(q, v, 1) = (s − 1) τ_rb
    M1            M(q, 1), the arm's mass matrix: composite-rigid-body algorithm

so that the arm driven by tau + τ_ext moves as q̈ = a + M1⁻¹ (r + τ_ext)
(1), the same terms as Drake's `InverseDynamics` system and plant.  The
algorithms run once in Python on tracing scalars (`_Node`): every product
or sum of two values that are not both numbers becomes one C line,
repeated ones are shared, and products with the frames' exact zeros and
ones vanish, so the code grows with the joint count (about 1 650 lines for
7 joints) and builds in well under a second.  The mass properties are
traced as named numbers (`_Number`), read from a table K: two models with
the same joints and frames (the iiwa with and without a payload) trace
the same function, and robots of either share the lanes of one call.  The
functions are named by the hash of their text; each model's numbers
`<name>_K`, by the hash of its tables (`function_name`); `arm_unit` joins
them with the dispatch `arm_terms` that the core calls.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import numpy as np

from drakesync import dynamics

LANES = (Path(__file__).parent / "lanes.c").read_text()
FRAME = (Path(__file__).parent / "arms.c").read_text()
ARM_TERMS = ("int arm_terms(int n, const int *model, const double *q, const double *v, const double *a,"
             " const double *s, double *tau, double *r, double *M1, double *K, int *K_models)")

_SOURCES = (Path(__file__).read_bytes(), Path(dynamics.__file__).read_bytes(), LANES.encode(), FRAME.encode())


class _Node:
    """A traced scalar: the index of its line in a `_Trace`."""

    __slots__ = ("trace", "index")

    def __init__(self, trace: _Trace, index: int):
        self.trace, self.index = trace, index

    def __add__(self, other):
        return self.trace.op("+", self, other)

    def __radd__(self, other):
        return self.trace.op("+", other, self)

    def __sub__(self, other):
        return self.trace.op("-", self, other)

    def __rsub__(self, other):
        return self.trace.op("-", other, self)

    def __mul__(self, other):
        return self.trace.op("*", self, other)

    def __rmul__(self, other):
        return self.trace.op("*", other, self)

    def __neg__(self):
        return self.trace.op("neg", self, None)


class _Number:
    """A model's mass property (an entry of a joint group's m, h, Io, its
    damping or reflected inertia) or a number computed from them and from
    the frames' numbers: folded like a number, but never skipped as an
    exact 0 or ±1, and named in the C code by how it was computed (`key`,
    an id of the trace), not by its value, so that models whose frames
    agree trace one structure whatever their masses (a payload, or none)."""

    __slots__ = ("trace", "value", "key")

    def __init__(self, trace: _Trace, value: float, key: int):
        self.trace, self.value, self.key = trace, value, key

    def _combine(self, operator: str, other, swap: bool = False):
        if isinstance(other, _Node):
            return NotImplemented
        a, b = (other, self) if swap else (self, other)
        value = _OPERATIONS[operator](*(x.value if isinstance(x, _Number) else float(x) for x in (a, b)))
        return self.trace.number(value, (operator, *(self.trace.ref(x) for x in (a, b))))

    def __add__(self, other):
        return self._combine("+", other)

    def __radd__(self, other):
        return self._combine("+", other, swap=True)

    def __sub__(self, other):
        return self._combine("-", other)

    def __rsub__(self, other):
        return self._combine("-", other, swap=True)

    def __mul__(self, other):
        return self._combine("*", other)

    def __rmul__(self, other):
        return self._combine("*", other, swap=True)

    def __neg__(self):
        return self.trace.number(-self.value, ("neg", self.trace.ref(self)))


class _Trace:
    """The lines of a traced computation, each an operation on earlier
    lines, C inputs (`leaf`) or numbers; equal operations are one line."""

    def __init__(self):
        self.lines: list[tuple] = []           # (operator, a, b) or ("leaf", text, None)
        self._seen: dict[tuple, _Node] = {}
        self._numbers: dict[tuple, _Number] = {}

    def number(self, value: float, how: tuple) -> _Number:
        """The `_Number` computed as `how` (a mass property's name, or an
        operation on refs), one per `how`."""
        found = self._numbers.get(how)
        if found is None:
            found = self._numbers[how] = _Number(self, value, len(self._numbers))
        return found

    def leaf(self, text: str) -> _Node:
        return self._add(("leaf", text, None))

    def op(self, operator: str, a, b) -> _Node:
        a, b, operator = self._fold_negation(operator, a, b)
        if operator == "same":
            return a
        key = (operator, self.ref(a), self.ref(b))
        if operator in "+*" and key[1] > key[2]:
            key = (operator, key[2], key[1])
        return self._add(key)

    def _negated(self, x):
        """y where x is the traced −y, else None."""
        if isinstance(x, _Node) and self.lines[x.index][0] == "neg":
            return _Node(self, self.lines[x.index][1][1])
        return None

    def _fold_negation(self, operator: str, a, b):
        """(a, b, operator) with a negated operand folded in: −(−y) = y
        ("same"), a + (−y) = a − y, a − (−y) = a + y, c·(−y) = (−c)·y."""
        na, nb = self._negated(a), self._negated(b)
        if operator == "neg" and na is not None:
            return na, None, "same"
        if operator in "+-" and nb is not None:
            return a, nb, "-" if operator == "+" else "+"
        if operator == "+" and na is not None:
            return b, na, "-"
        if operator == "*" and na is not None and not isinstance(b, _Node):
            return -b, na, "*"
        if operator == "*" and nb is not None and not isinstance(a, _Node):
            return -a, nb, "*"
        return a, b, operator

    @staticmethod
    def ref(x):
        """An operand's name in the trace."""
        if x is None:
            return ("none", 0.0)
        if isinstance(x, _Number):
            return ("number", x.key)
        return ("node", x.index) if isinstance(x, _Node) else ("const", float(x))

    def _add(self, key: tuple) -> _Node:
        node = self._seen.get(key)
        if node is None:
            node = self._seen[key] = _Node(self, len(self.lines))
            self.lines.append(key)
        return node

    def _needs(self, values) -> set[int]:
        """The lines that traced `values` read, themselves included."""
        needed = set()
        stack = [x.index for x in values if isinstance(x, _Node)]
        while stack:
            k = stack.pop()
            if k not in needed:
                needed.add(k)
                stack += [r[1] for r in self.lines[k][1:] if isinstance(r, tuple) and r[0] == "node"]
        return needed

    def _statements(self, lines, outputs, indent: str) -> list[str]:
        return ([f"{indent}const ds_vd t{k} = {self._expression(k)};" for k in sorted(lines)
                 if self.lines[k][0] != "leaf"]
                + [f"{indent}{target} = {self._text(value)};" for target, value in outputs])

    def c_body(self, outputs: list[tuple[str, object]],
               guarded: list[tuple[str, list[tuple[str, object]]]] = ()) -> list[str]:
        """C statements computing `outputs` (C lvalue, traced or number),
        then each group of `guarded` (guard, outputs) under `if (guard)`,
        with only the lines they need: a line that one group alone needs
        is computed inside that group's block.  Numbers are read from
        K[index], in the order of `constants` (refs, first use first)."""
        self.constants = {}
        needs = [self._needs(value for _, value in group) for _, group in guarded]
        common = self._needs(value for _, value in outputs)
        for k, need in enumerate(needs):
            common |= need & set().union(*needs[k + 1:])
        body = self._statements(common, outputs, "    ")
        for (guard, group), need in zip(guarded, needs):
            body += [f"    if ({guard}) {{", *self._statements(need - common, group, "        "), "    }"]
        return body

    def _expression(self, k: int) -> str:
        operator, a, b = self.lines[k]
        if operator == "neg":
            return f"-{self._operand(a)}"
        return f"{self._operand(a)} {operator} {self._operand(b)}"

    def _name(self, k: int) -> str:
        operator, text, _ = self.lines[k]
        return text if operator == "leaf" else f"t{k}"

    def _operand(self, ref) -> str:
        kind, value = ref
        if kind == "node":
            return self._name(value)
        return self._constant(ref)

    def _constant(self, ref) -> str:
        return f"K[{self.constants.setdefault(ref, len(self.constants))}]"

    def _text(self, value) -> str:
        return self._name(value.index) if isinstance(value, _Node) else self._constant(self.ref(value))

    def recipes(self) -> list[tuple]:
        """Each `_Number`'s recipe (`number`'s `how`), by key."""
        return list(self._numbers)

    def constant_values(self) -> tuple[float, ...]:
        """The numbers K of the last `c_body`, in their order."""
        values = {number.key: number.value for number in self._numbers.values()}
        return tuple(values[x] if kind == "number" else x for kind, x in self.constants)


@dataclasses.dataclass(frozen=True)
class Traced:
    """One model's traced terms: its structure's C function (`text`, named
    `name`: the hash of the text, so that models of one structure share
    it) and the model's numbers, K of that function; how they were computed
    (`numbers`: each `_Number`'s recipe, by key; `refs`: what each entry of
    K is) from the mass properties of tables whose frames were `frames`
    (`frames_digest`), so that another model of those frames needs no
    tracing (`trace_model`'s `like`)."""

    name: str
    text: str
    constants: tuple[float, ...]
    frames: bytes
    numbers: tuple[tuple, ...]
    refs: tuple[tuple, ...]


# The JointTable field of each mass property's name in a `_Number` recipe.
_MASS_FIELDS = {"m": "mass", "h": "first_moment", "Io": "inertia", "D": "damping",
                "rho": "reflected_inertia"}
_OPERATIONS = {"+": lambda x, y: x + y, "-": lambda x, y: x - y, "*": lambda x, y: x * y}


def frames_digest(tables: dynamics.ArmTables) -> bytes:
    """What the traced code's structure depends on: the tree, the frames,
    the motion subspaces and gravity (not the mass properties)."""
    parts = [tables.gravity] + [np.concatenate([[j.parent], np.ravel(j.rotation), np.ravel(j.position),
                                                j.motion]) for j in tables.joints]
    return b"".join(np.ascontiguousarray(p, dtype=float).tobytes() for p in parts)


def _renumbered(like: Traced, tables: dynamics.ArmTables) -> tuple[float, ...]:
    """K of `like`'s function for the mass properties of `tables`: its
    numbers' recipes evaluated again, in the order (and so with the
    roundings) of the tracing."""
    values: list[float] = []

    def value(ref) -> float:
        return ref[1] if ref[0] == "const" else values[ref[1]]
    for how in like.numbers:
        if isinstance(how[0], int):
            joint, field, entry = how
            values.append(float(np.ravel(getattr(tables.joints[joint], _MASS_FIELDS[field]))[entry]))
        elif how[0] == "neg":
            values.append(-value(how[1]))
        else:
            values.append(_OPERATIONS[how[0]](value(how[1]), value(how[2])))
    return tuple(value(ref) for ref in like.refs)


def function_name(tables: dynamics.ArmTables) -> str:
    """A model's C name: the hash of its tables and of the code that prints
    them (the name of its numbers, `<name>_K`)."""
    digest = hashlib.sha256(tables.digest())
    for source in _SOURCES:
        digest.update(source)
    return f"arm_{digest.hexdigest()[:16]}"


def _numbers(trace: _Trace, joint: int, field: str, values) -> np.ndarray:
    """The mass property `field` of `joint` (an array) as the trace's `_Number`s."""
    flat = [trace.number(float(x), (joint, field, e)) for e, x in enumerate(np.ravel(values))]
    return np.array(flat, dtype=object).reshape(np.shape(values))


def _with_numbers(tables: dynamics.ArmTables, trace: _Trace) -> dynamics.ArmTables:
    """`tables` with each joint's mass properties as the trace's `_Number`s."""
    joints = [dataclasses.replace(
        j, mass=_numbers(trace, k, "m", j.mass)[()], first_moment=_numbers(trace, k, "h", j.first_moment),
        inertia=_numbers(trace, k, "Io", j.inertia), damping=_numbers(trace, k, "D", j.damping)[()],
        reflected_inertia=_numbers(trace, k, "rho", j.reflected_inertia)[()])
        for k, j in enumerate(tables.joints)]
    return dataclasses.replace(tables, joints=tuple(joints))


def trace_model(tables: dynamics.ArmTables, *, like: Traced | None = None) -> Traced:
    """The terms of `tables` (`dynamics.arm_terms`) as a lanes function
    (lanes.c's ds_lanes_fn): the controller's τ (7) at mass scale s and
    acceleration a, and where not NULL r = τ − (M(q, 1) a + b(q, v, 1)) and
    the arm's M1 = M(q, 1).  Where `like` was traced from tables of the same
    frames, its function with the numbers of `tables`, without tracing."""
    frames = frames_digest(tables)
    if like is not None and like.frames == frames:
        return dataclasses.replace(like, constants=_renumbered(like, tables))
    trace = _Trace()
    n = tables.n
    q, v, a = ([trace.leaf(f"{x}[{k}]") for k in range(n)] for x in "qva")
    cos_q, sin_q = ([trace.leaf(f"{x}[{k}]") for k in range(n)] for x in ("cos_q", "sin_q"))
    tau, r, M1 = dynamics.arm_terms(_with_numbers(tables, trace), cos_q, sin_q, v, a, trace.leaf("s"))
    body = trace.c_body([(f"tau[{k}]", tau[k]) for k in range(n)],
                        [("r", [(f"r[{k}]", r[k]) for k in range(n)]),
                         ("M1", [(f"M1[{i * n + k}]", M1[i][k]) for i in range(n) for k in range(n)])])
    text = ("(const ds_vdu *K, const ds_vdu *q, const ds_vdu *v, const ds_vdu *a,\n"
            "    const ds_vdu *scale, ds_vdu *tau, ds_vdu *r, ds_vdu *M1)\n"
            "{\n    const ds_vd s = *scale;\n    (void)K; (void)v; (void)a; (void)s;\n"
            f"    ds_vdu cos_q[{n}], sin_q[{n}];\n"
            f"    ds_sincos({n} * DS_LANES, (const double *)q, (double *)sin_q, (double *)cos_q);\n"
            + "\n".join(body) + "\n}\n")
    name = f"arm_terms_{hashlib.sha256(text.encode()).hexdigest()[:16]}"
    return Traced(name=name, text=f"static void {name}{text}", constants=trace.constant_values(),
                  frames=frames, numbers=tuple(trace.recipes()), refs=tuple(trace.constants))


def arm_unit(models: list[tuple[str, Traced]], *, n: int) -> str:
    """C source of the arm models `models` ((C name, traced), model index
    = position) of n joints: lanes.c, arms.c, each structure's function
    once, each model's numbers, and their dispatch

        int arm_terms(int n, const int *model, const double *q, const double *v,
                      const double *a, const double *s, double *tau, double *r, double *M1,
                      double *K, int *K_models)

    for n ≤ DS_LANES robots, lane l of model model[l] at mass scale s[l],
    lanes interleaved (lanes.c): q, v, a and tau, r NJ entries per lane, M1
    NJ × NJ; r and M1 where not NULL.  K (as many doubles as arm_terms
    returns; n = 0: only that) keeps the lanes' numbers from call to call,
    K_models (DS_LANES, −1 at first) the models they are of."""
    functions = {traced.name: traced.text for _, traced in models}
    numbers = [f"static const double {name}_K[] = {{{', '.join(map(repr, traced.constants)) or '0.0'}}};"
               for name, traced in models]
    table = ",\n".join(f"        {{{traced.name}, {name}_K, {len(traced.constants)}}}"
                       for name, traced in models)
    most = max(len(traced.constants) for _, traced in models) or 1
    dispatch = (f"{ARM_TERMS}\n{{\n    static const ds_arm_model models[] = {{\n{table}\n    }};\n"
                "    if (n > 0)\n"
                "        ds_arm_lanes(models, n, model, q, v, a, s, tau, r, M1, (ds_vdu *)K, K_models);\n"
                f"    return {most} * DS_LANES;\n}}\n")
    return "\n".join([f"#include <math.h>\n#include <stddef.h>\n\n#define NJ {n}\n", LANES, FRAME,
                      *functions.values(), *numbers, "", dispatch])
