"""C source of each arm model's dynamics: the recursive algorithms of
`drakesync.dynamics` traced into straight-line C.

For one model, with the controller model's mass scale s an argument (every
body's spatial inertia becomes s times its own, as
`arm.make_controller_model` scales the masses):

    M(q, s)       the mass matrix, n×n: composite-rigid-body algorithm
    b(q, v, s)    C(q, q̇)q̇ − τ_g(q) + D q̇: recursive Newton-Euler at q̈ = 0,
                  with the joints' damping D

so that the arm moves as M(q, 1) q̈ = τ + τ_ext − b(q, q̇, 1) (1) and the
controller's inverse dynamics is τ = M(q, s) v̇_des + b(q, q̇, s) (7), the
same terms as Drake's `InverseDynamics` system.  The algorithms run once in
Python on tracing scalars (`_Node`): every product or sum of two values
that are not both numbers becomes one C line, repeated ones are shared, and
products with the frames' exact zeros and ones vanish, so the code grows
with the joint count (about 1 000 lines for 7 joints) and builds in well
under a second.  One C function per model:

    static void <name>(const double *q, const double *v, double s,
                       double *M, double *b,      /* M row-major n×n, b n */
                       double *M1, double *b1)    /* NULL, or the same at s = 1 */

named by the hash of the model's numeric tables (`ArmTables.digest`), so
two files of the same arm share one function.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from drakesync import dynamics

_SOURCES = (Path(__file__).read_bytes(), Path(dynamics.__file__).read_bytes())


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


class _Trace:
    """The lines of a traced computation, each an operation on earlier
    lines, C inputs (`leaf`) or numbers; equal operations are one line."""

    def __init__(self):
        self.lines: list[tuple] = []           # (operator, a, b) or ("leaf", text, None)
        self._seen: dict[tuple, _Node] = {}

    def leaf(self, text: str) -> _Node:
        return self._add(("leaf", text, None))

    def call(self, function: str, arg: _Node) -> _Node:
        return self._add(("call", function, arg.index))

    def op(self, operator: str, a, b) -> _Node:
        a, b, operator = self._fold_negation(operator, a, b)
        if operator == "same":
            return a
        key = (operator, self._ref(a), self._ref(b))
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
            return -float(b), na, "*"
        if operator == "*" and nb is not None and not isinstance(a, _Node):
            return -float(a), nb, "*"
        return a, b, operator

    @staticmethod
    def _ref(x):
        if x is None:
            return ("none", 0.0)
        return ("node", x.index) if isinstance(x, _Node) else ("const", float(x))

    def _add(self, key: tuple) -> _Node:
        node = self._seen.get(key)
        if node is None:
            node = self._seen[key] = _Node(self, len(self.lines))
            self.lines.append(key)
        return node

    def c_body(self, outputs: list[tuple[str, object]], *, guard: str = "1",
               guarded: list[tuple[str, object]] = ()) -> list[str]:
        """C statements computing `outputs` (C lvalue, traced or number),
        then `guarded` ones under `if (guard)`, with only the lines they need."""
        needed = set()
        stack = [x.index for _, x in [*outputs, *guarded] if isinstance(x, _Node)]
        while stack:
            k = stack.pop()
            if k not in needed:
                needed.add(k)
                stack += [r[1] for r in self.lines[k][1:] if isinstance(r, tuple) and r[0] == "node"]
                if self.lines[k][0] == "call":
                    stack.append(self.lines[k][2])
        body = [f"    const double t{k} = {self._expression(k)};" for k in sorted(needed)
                if self.lines[k][0] != "leaf"]
        body += [f"    {target} = {self._text(value)};" for target, value in outputs]
        if guarded:
            body += [f"    if ({guard}) {{"]
            body += [f"        {target} = {self._text(value)};" for target, value in guarded]
            body += ["    }"]
        return body

    def _expression(self, k: int) -> str:
        operator, a, b = self.lines[k]
        if operator == "call":
            return f"{a}({self._name(b)})"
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
        return f"({value!r})" if value < 0 else repr(value)

    def _text(self, value) -> str:
        return self._name(value.index) if isinstance(value, _Node) else repr(float(value))


def function_name(tables: dynamics.ArmTables) -> str:
    """The C name of a model's function: the hash of its tables and of the
    code that prints them."""
    digest = hashlib.sha256(tables.digest())
    for source in _SOURCES:
        digest.update(source)
    return f"arm_{digest.hexdigest()[:16]}"


def c_function(name: str, tables: dynamics.ArmTables, *, where: str) -> str:
    """The C function `name` computing M(q, s) and b(q, v, s) of `tables`,
    and where M1 is not NULL also M(q, 1) and b(q, v, 1) into M1, b1 (the
    arm itself under model error: the same recursions, scaled once more)."""
    trace = _Trace()
    n = tables.n
    q = [trace.leaf(f"q[{k}]") for k in range(n)]
    v = [trace.leaf(f"v[{k}]") for k in range(n)]
    cos_q, sin_q = [trace.call("cos", x) for x in q], [trace.call("sin", x) for x in q]

    (M, b), (M1, b1) = dynamics.arm_terms(tables, cos_q, sin_q, v, [trace.leaf("s"), 1.0])

    def outputs(M, b, M_name: str, b_name: str) -> list[tuple[str, object]]:
        return ([(f"{M_name}[{r * n + c}]", M[r][c]) for r in range(n) for c in range(n)]
                + [(f"{b_name}[{k}]", b[k]) for k in range(n)])

    body = trace.c_body(outputs(M, b, "M", "b"), guard="M1", guarded=outputs(M1, b1, "M1", "b1"))
    return (f"/* M(q, s) and b(q, v, s) of {where} (and at s = 1 into M1, b1 where M1 is not NULL):\n"
            f"   composite-rigid-body and recursive Newton-Euler algorithms over the model's numbers\n"
            f"   (drakesync.dynamics). */\n"
            f"static void {name}(const double *q, const double *v, double s, double *M, double *b,\n"
            f"{' ' * (13 + len(name))}double *M1, double *b1)\n"
            "{\n    (void)q; (void)v; (void)s;\n" + "\n".join(body) + "\n}\n")

