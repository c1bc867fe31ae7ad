"""C source of each arm model's dynamics, printed from Drake's symbolic plant.

For one model file, with the controller model's mass scale s a symbol (every
body's mass m becomes s·m, as `arm.make_controller_model` scales them):

    M(q, s)       the mass matrix (`CalcMassMatrix`), n×n
    b(q, v, s)    inverse dynamics at zero acceleration with the plant's
                  force elements: C(q, q̇)q̇ − τ_g(q) + D q̇ (gravity and joint
                  damping, `CalcInverseDynamics(a = 0, force elements)`)

so that the arm moves as M(q, 1) q̈ = τ + τ_ext − b(q, q̇, 1) (1) and the
controller's inverse dynamics is τ = M(q, s) v̇_des + b(q, q̇, s) (7), the
same terms as Drake's `InverseDynamics` system.  The expressions go through
`pydrake.symbolic.to_sympy`, sympy's common-subexpression elimination and its
C printer into one C function per model:

    static void <name>(const double *q, const double *v, double s,
                       double *M, double *b)      /* M row-major n×n, b n */

Generated text is cached by the hash of the model file, Drake's and sympy's
versions and this module's own source, so a warm build runs no sympy.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
from pathlib import Path

import numpy as np

from drakesync.errors import RunRefused
from drakesync.native import build

_THIS_SOURCE = Path(__file__).read_bytes()


def model_key(model_file: Path) -> str:
    """Hex digest naming the generated code of `model_file`."""
    digest = hashlib.sha256()
    for part in (model_file.read_bytes(), importlib.metadata.version("drake").encode(),
                 importlib.metadata.version("sympy").encode(), _THIS_SOURCE):
        digest.update(hashlib.sha256(part).digest())
    return digest.hexdigest()


def function_name(key: str) -> str:
    """The C name of a model's function."""
    return f"arm_{key[:16]}"


def symbolic_terms(plant, n: int):
    """(M (n, n), b (n,), q, v, s): Drake expressions of M(q, s) and
    b(q, q̇, s) of a finalized double `plant`, and their variables."""
    from pydrake.multibody.tree import BodyIndex, MultibodyForces_
    from pydrake.symbolic import Expression, MakeVectorVariable, Variable

    symbolic = plant.ToSymbolic()
    context = symbolic.CreateDefaultContext()
    q, v = MakeVectorVariable(n, "q"), MakeVectorVariable(n, "v")
    s = Variable("s")
    for index in range(1, symbolic.num_bodies()):
        body = symbolic.get_body(BodyIndex(index))
        body.SetMass(context, s * body.default_mass())
    symbolic.SetPositions(context, q)
    symbolic.SetVelocities(context, v)
    mass_matrix = symbolic.CalcMassMatrix(context)
    forces = MultibodyForces_[Expression](symbolic)
    symbolic.CalcForceElementsContribution(context, forces)
    bias = symbolic.CalcInverseDynamics(context, np.zeros(n), forces)
    return mass_matrix, bias, q, v, s


def _c_function(name: str, plant, n: int, *, where: str) -> str:
    import sympy
    from pydrake.symbolic import to_sympy

    mass_matrix, bias, q, v, s = symbolic_terms(plant, n)
    memo = {s.get_id(): sympy.Symbol("s")}
    for k in range(n):
        memo[q[k].get_id()] = sympy.Symbol(f"q[{k}]")
        memo[v[k].get_id()] = sympy.Symbol(f"v[{k}]")
    outputs = [f"M[{k}]" for k in range(n * n)] + [f"b[{k}]" for k in range(n)]
    try:
        expressions = [to_sympy(e, memo=memo) for e in [*mass_matrix.flatten(), *bias]]
    except (TypeError, ValueError, NotImplementedError) as e:
        raise RunRefused(f"{where}: engine native cannot print the arm's dynamics as C"
                         f" ({type(e).__name__}); use engine: diagram") from None
    replacements, reduced = sympy.cse(expressions, symbols=sympy.numbered_symbols("t"))
    body = [f"    const double {symbol} = {sympy.ccode(value)};" for symbol, value in replacements]
    body += [f"    {out} = {sympy.ccode(value)};" for out, value in zip(outputs, reduced)]
    return (f"/* M(q, s) and b(q, v, s) of {where} */\n"
            f"static void {name}(const double *q, const double *v, double s,"
            f" double *M, double *b)\n{{\n    (void)s; (void)v;\n" + "\n".join(body) + "\n}\n")


def model_source(*, plant, model_file: Path, n: int, cache: Path | None) -> tuple[str, str, bool]:
    """(C name, C source, generated) of one model's function; `cache` a
    folder for generated text (None: always generate).  `plant` is the
    finalized double plant of `model_file` with n joints."""
    key = model_key(model_file)
    name = function_name(key)
    path = None if cache is None else cache / build.MODELS_DIR / f"{key}.c"
    cached = None if path is None else build.read_cached_text(path)
    if cached is not None:       # absent or damaged: generated again
        return name, cached, False
    source = _c_function(name, plant, n, where=model_file.name)
    if path is not None:
        build.write_cached_text(path, source)
    return name, source, True
