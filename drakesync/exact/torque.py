"""Torques at the exact engine's logged samples: τ = M(q) q̈ + C(q, q̇) q̇ + g(q)
(7) of each arm model, as NumPy code printed from Drake's symbolic inverse
dynamics."""

from __future__ import annotations

import numpy as np
from pydrake.multibody.tree import MultibodyForces_
from pydrake.symbolic import Expression, MakeVectorVariable

from drakesync.errors import RunRefused
from drakesync.plan import Plan

# Elements per array in one chunk of the torque evaluation (bounds memory).
_TORQUE_CHUNK = 1 << 16


class TorqueModel:
    """τ = M(q) q̈ + C(q, q̇) q̇ − τ_g(q) of each robot's arm (7), as NumPy
    code generated from Drake's symbolic inverse dynamics, one function per
    model file."""

    def __init__(self, plan: Plan):
        self._groups = []
        n = plan.network.n_joints
        for model in plan.arms:
            index = list(model.robots)
            symbolic = model.plant.ToSymbolic()
            context = symbolic.CreateDefaultContext()
            q, v, a = (MakeVectorVariable(n, name) for name in ("q", "v", "a"))
            symbolic.SetPositions(context, q)
            symbolic.SetVelocities(context, v)
            forces = MultibodyForces_[Expression](symbolic)
            symbolic.CalcForceElementsContribution(context, forces)
            tau = symbolic.CalcInverseDynamics(context, a, forces)
            self._groups.append((np.array(index), _numpy_function(
                list(tau), [*q, *v, *a],
                where=f"{plan.where}: robots[{index[0]}].model")))

    def __call__(self, q: np.ndarray, v: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """τ (T, N, n) N·m at samples q, q̇, q̈ (T, N, n)."""
        T, N, n = q.shape
        tau = np.empty_like(q)
        for robots, function in self._groups:
            rows = max(1, _TORQUE_CHUNK // len(robots))
            for start in range(0, T, rows):
                chunk = slice(start, start + rows)
                args = [x[chunk][:, robots, j] for x in (q, v, qdd) for j in range(n)]
                for j, value in enumerate(function(*args)):
                    tau[chunk, robots, j] = value
        return tau


_NUMPY_NAMES = {
    "sin": "sin", "cos": "cos", "tan": "tan", "asin": "arcsin", "acos": "arccos",
    "atan": "arctan", "atan2": "arctan2", "sinh": "sinh", "cosh": "cosh",
    "tanh": "tanh", "exp": "exp", "log": "log", "sqrt": "sqrt", "abs": "abs",
    "pow": "power", "min": "minimum", "max": "maximum",
}


def _numpy_function(expressions: list, variables: list, *, where: str):
    """Compiles Drake symbolic `expressions` of `variables` into a NumPy
    function f(*arrays) -> list of arrays (one per expression), sharing
    repeated subexpressions."""
    names = {var.get_id(): f"x{k}" for k, var in enumerate(variables)}
    lines: list[str] = []
    seen: dict[str, str] = {}

    def emit(expression) -> str:
        if not isinstance(expression, Expression):
            return repr(float(expression))
        key = expression.to_string()
        if key in seen:
            return seen[key]
        function, args = expression.Unapply()
        if function is Expression:
            (arg,) = args
            code = repr(float(arg)) if isinstance(arg, (int, float)) else names[arg.get_id()]
            seen[key] = code
            return code
        parts = [emit(arg) for arg in args]
        name = function.__name__
        if name == "_reduce_add":
            code = " + ".join(parts)
        elif name == "_reduce_mul":
            code = " * ".join(parts)
        elif name == "truediv":
            code = f"{parts[0]} / {parts[1]}"
        elif name in _NUMPY_NAMES:
            code = f"np.{_NUMPY_NAMES[name]}({', '.join(parts)})"
        else:
            raise RunRefused(f"{where}: engine exact cannot evaluate '{name}' in the"
                                " arm's inverse dynamics; use engine: diagram")
        seen[key] = f"t{len(lines)}"
        lines.append(f"    t{len(lines)} = {code}")
        return seen[key]

    results = [emit(expression) for expression in expressions]
    source = (f"def f({', '.join(names.values())}):\n" + "\n".join(lines)
              + f"\n    return [{', '.join(results)}]\n")
    scope = {"np": np}
    exec(compile(source, "<inverse dynamics>", "exec"), scope)
    return scope["f"]
