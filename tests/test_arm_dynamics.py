"""The arms' recursive dynamics (drakesync.dynamics) against
MultibodyPlant: the C that codegen traces from them (M, b of (1) and (7),
with the mass scale of the controller model) and the NumPy inverse dynamics
the exact engine's torques use, at random states, for the shipped arms and
the test arms (damping, welds in the chain and at the flange, geared
actuators, joint frames away from the child's origin, a branched tree);
and what they refuse."""

import ctypes

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex, MultibodyForces

from drakesync import dynamics
from drakesync.errors import RunRefused
from drakesync.native import build, codegen
from drakesync.scenario import Engine

RTOL = 1e-10
SHIPPED = ["planar_2link.urdf", "ur5e.urdf", "iiwa14.urdf", "iiwa14_payload_5kg.urdf"]
TEST_ARMS = ["damped_3joint.urdf", "welded_geared_3joint.urdf", "offset_joints_2link.sdf",
             "branched_3joint.urdf"]
_dbl_p = ctypes.POINTER(ctypes.c_double)


def _model_path(repo_root, name):
    folder = "drakesync/models" if name in SHIPPED else "tests/models"
    return repo_root / folder / name


def _plant(path):
    """A finalized plant of `path`, its root welded to the world (as
    `arm.make_controller_model` builds it)."""
    plant = MultibodyPlant(time_step=0.0)
    (instance,) = Parser(plant).AddModels(str(path))
    root = plant.get_body(plant.GetBodyIndices(instance)[0])
    plant.WeldFrames(plant.world_frame(), root.body_frame(), RigidTransform())
    plant.Finalize()
    return plant


@pytest.fixture(scope="module")
def compiled(repo_root, tmp_path_factory):
    """{model name: (plant, C function M, b of the model)}, all models in one
    library built with the native engine's compiler and flags."""
    if build.compiler() is None:
        pytest.skip("no C compiler")
    plants, parts = {}, ["#include <math.h>\n"]
    for k, name in enumerate(SHIPPED + TEST_ARMS):
        plants[name] = _plant(_model_path(repo_root, name))
        tables = dynamics.arm_tables(plants[name], where=name, engine=Engine.NATIVE)
        function = codegen.function_name(tables)
        parts.append(codegen.c_function(function, tables, where=name))
        parts.append(f"void terms{k}(const double *q, const double *v, double s, double *M, double *b,"
                     f" double *M1, double *b1) {{ {function}(q, v, s, M, b, M1, b1); }}\n")
    library, _ = build.compile_library(["\n".join(parts)], cache=tmp_path_factory.mktemp("arm-dynamics"))
    lib = ctypes.CDLL(str(library))
    out = {}
    for k, name in enumerate(SHIPPED + TEST_ARMS):
        function = getattr(lib, f"terms{k}")
        function.argtypes = [_dbl_p, _dbl_p, ctypes.c_double, _dbl_p, _dbl_p, _dbl_p, _dbl_p]
        out[name] = (plants[name], function)
    return out


def _scaled_context(plant, scale):
    context = plant.CreateDefaultContext()
    for index in range(1, plant.num_bodies()):
        body = plant.get_body(BodyIndex(index))
        body.SetMass(context, scale * body.default_mass())
    return context


def _reference(plant, context, q, v, vdot):
    """Drake's M(q), b(q, q̇) = C q̇ − τ_g + D q̇ and τ = M vdot + b."""
    plant.SetPositions(context, q)
    plant.SetVelocities(context, v)
    forces = MultibodyForces(plant)
    plant.CalcForceElementsContribution(context, forces)
    return (plant.CalcMassMatrix(context), plant.CalcInverseDynamics(context, np.zeros(len(q)), forces),
            plant.CalcInverseDynamics(context, vdot, forces))


def _forward(plant, context, tau):
    """Drake's q̈ under generalized forces `tau` (through the actuators)."""
    u = np.linalg.solve(plant.MakeActuationMatrix(), tau) if plant.num_actuators() else None
    if u is None:
        plant.get_applied_generalized_force_input_port().FixValue(context, tau)
    else:
        plant.get_actuation_input_port().FixValue(context, u)
    derivatives = plant.AllocateTimeDerivatives()
    plant.CalcTimeDerivatives(context, derivatives)
    return derivatives.get_vector().CopyToVector()[plant.num_positions():]


def _call(function, q, v, scale):
    """(M (n, n), b (n,)) at `scale` and at 1 from one call of a generated
    function."""
    n = len(q)
    out = [np.empty(n * n), np.empty(n), np.empty(n * n), np.empty(n)]
    function(*(x.ctypes.data_as(_dbl_p) for x in (q, v)), scale, *(x.ctypes.data_as(_dbl_p) for x in out))
    return out[0].reshape(n, n), out[1], out[2].reshape(n, n), out[3]


def _close(actual, reference):
    np.testing.assert_allclose(actual, reference, rtol=RTOL, atol=RTOL * np.abs(reference).max())


@pytest.mark.parametrize("name", SHIPPED + TEST_ARMS)
def test_generated_c_matches_multibody_plant(compiled, name):
    """M(q, s) and b(q, q̇, s) of the generated C at random states and mass
    scales, the same call's M(q, 1) and b(q, q̇, 1), and the forward
    dynamics M(q, 1)⁻¹(τ − b(q, q̇, 1))."""
    plant, function = compiled[name]
    n = plant.num_velocities()
    rng = np.random.default_rng(7)
    for _ in range(8):
        q, v, tau = rng.uniform(-3, 3, n), rng.uniform(-4, 4, n), rng.uniform(-20, 20, n)
        scale = rng.uniform(0.5, 2.0)
        M, b, M1, b1 = _call(function, q, v, scale)
        M_ref, b_ref, _ = _reference(plant, _scaled_context(plant, scale), q, v, np.zeros(n))
        _close(M, M_ref)
        _close(b, b_ref)
        context = _scaled_context(plant, 1.0)
        M_ref, b_ref, _ = _reference(plant, context, q, v, np.zeros(n))
        _close(M1, M_ref)
        _close(b1, b_ref)
        _close(np.linalg.solve(M1, tau - b1), _forward(plant, context, tau))


@pytest.mark.parametrize("name", SHIPPED + TEST_ARMS)
def test_numpy_inverse_dynamics_matches_multibody_plant(repo_root, name):
    """τ = M q̈ + b from `dynamics.torques` on arrays of samples (as the
    exact engine evaluates it) against CalcInverseDynamics, sample by sample."""
    plant = _plant(_model_path(repo_root, name))
    tables = dynamics.arm_tables(plant, where=name, engine=Engine.EXACT)
    n = plant.num_velocities()
    rng = np.random.default_rng(11)
    q, v, vdot = (rng.uniform(-3, 3, (5, n)) for _ in range(3))
    tau = np.array(dynamics.torques(tables, list(q.T), list(v.T), list(vdot.T))).T
    context = plant.CreateDefaultContext()
    for k in range(len(q)):
        _close(tau[k], _reference(plant, context, q[k], v[k], vdot[k])[2])


def test_a_prismatic_joint_is_refused_in_one_line(repo_root):
    plant = _plant(repo_root / "tests/models/prismatic_2joint.urdf")
    with pytest.raises(RunRefused, match=r"^arm\.urdf: engine native supports revolute and fixed joints;"
                                         r" joint 'slide' is prismatic; use engine: diagram$"):
        dynamics.arm_tables(plant, where="arm.urdf", engine=Engine.NATIVE)


def test_generated_c_stays_small(compiled):
    """The traced code grows with the joint count, not with the size of the
    closed-form expressions (which took minutes of sympy for 7 joints):
    about 75 lines for the 2-link arm, 1 550 for the 7-joint arm with a
    payload, both mass scales included."""
    lines = {}
    for name in ("planar_2link.urdf", "iiwa14_payload_5kg.urdf"):
        plant, _ = compiled[name]
        tables = dynamics.arm_tables(plant, where=name, engine=Engine.NATIVE)
        lines[name] = codegen.c_function("f", tables, where=name).count("\n")
    assert lines["iiwa14_payload_5kg.urdf"] < 2000
    assert lines["planar_2link.urdf"] < 120
