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


class _Unit:
    """One library of the arm models of one joint count (`codegen.arm_unit`,
    the native engine's compiler and flags): `terms` calls its arm_terms on
    lanes (lanes.c), `sincos` its ds_sincos."""

    def __init__(self, library, n: int):
        self.lib, self.n = ctypes.CDLL(str(library)), n
        self.lib.terms.restype = ctypes.c_int
        self.lanes = self.lib.lanes()
        self.K = np.empty(self.lib.terms(0, *[None] * 10))
        self.K_models = np.full(self.lanes, -1, dtype=np.int32)

    def terms(self, models, q, v, vdot, scales, *, want=True):
        """(τ, r, M1) of lanes `models` (indices into this unit's models) at
        q, v, vdot (lanes, n) and `scales` (lanes,): τ (lanes, n), r, M1
        (lanes, n, n) where `want`, else None."""
        count, n, L = len(models), self.n, self.lanes

        def lanes(x):
            out = np.zeros((x.shape[-1], L))
            out[:, :count] = np.asarray(x).reshape(count, -1).T
            return out
        out = [np.empty((n, L)), np.empty((n, L)), np.empty((n * n, L))]
        pointers = [_p(lanes(x)) for x in (q, v, vdot)]
        self.lib.terms(count, np.asarray(models, dtype=np.int32).ctypes.data_as(ctypes.POINTER(ctypes.c_int)),
                       *pointers[:3], _p(np.asarray(scales, float)), _p(out[0]),
                       _p(out[1]) if want else None, _p(out[2]) if want else None, _p(self.K),
                       self.K_models.ctypes.data_as(ctypes.POINTER(ctypes.c_int)))
        tau, r, M1 = (x[:, :count].T.copy() for x in out)
        return tau, (r if want else None), (M1.reshape(count, n, n) if want else None)


def _p(array):
    array = np.ascontiguousarray(array, dtype=float)
    _p.keep.append(array)                   # alive until the call returns
    return array.ctypes.data_as(_dbl_p)


_p.keep = []


@pytest.fixture(scope="module")
def compiled(repo_root, tmp_path_factory):
    """{model name: (plant, unit, index of the model in the unit)}: one
    library per joint count holding its models."""
    if build.compiler() is None:
        pytest.skip("no C compiler")
    plants, by_n = {}, {}
    for name in SHIPPED + TEST_ARMS:
        plants[name] = _plant(_model_path(repo_root, name))
        tables = dynamics.arm_tables(plants[name], where=name, engine=Engine.NATIVE)
        traced = codegen.trace_model(tables)
        by_n.setdefault(tables.n, []).append((name, codegen.function_name(tables), traced))
    out, cache = {}, tmp_path_factory.mktemp("arm-dynamics")
    for n, models in by_n.items():
        source = (codegen.arm_unit([(c_name, traced) for _, c_name, traced in models], n=n)
                  + "int terms(int n, const int *m, const double *q, const double *v, const double *a,"
                  " const double *s, double *tau, double *r, double *M1, double *K, int *K_models)"
                  " { return arm_terms(n, m, q, v, a, s, tau, r, M1, K, K_models); }\n"
                  "int lanes(void) { return DS_LANES; }\n"
                  "void sincos_n(int n, const double *x, double *s, double *c) { ds_sincos(n, x, s, c); }\n")
        library, _ = build.compile_library([source], cache=cache)
        unit = _Unit(library, n)
        for k, (name, _, _) in enumerate(models):
            out[name] = (plants[name], unit, k)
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


def _close(actual, reference):
    np.testing.assert_allclose(actual, reference, rtol=RTOL, atol=RTOL * np.abs(reference).max())


@pytest.mark.parametrize("name", SHIPPED + TEST_ARMS)
def test_generated_c_matches_multibody_plant(compiled, name):
    """At random states, accelerations and mass scales s: the controller's
    τ = M(q, s) a + b(q, q̇, s) (7), r = τ − M(q, 1) a − b(q, q̇, 1) and
    M1 = M(q, 1) of the generated C, and the forward dynamics
    q̈ = a + M1⁻¹ (r + τ_ext) of the arm under τ + τ_ext (1)."""
    plant, unit, index = compiled[name]
    n = plant.num_velocities()
    rng = np.random.default_rng(7)
    for _ in range(8):
        q, v, vdot = rng.uniform(-3, 3, n), rng.uniform(-4, 4, n), rng.uniform(-5, 5, n)
        tau_ext, scale = rng.uniform(-20, 20, n), rng.uniform(0.5, 2.0)
        (tau,), (r,), (M1,) = unit.terms([index], q[None], v[None], vdot[None], [scale])
        _, _, tau_ref = _reference(plant, _scaled_context(plant, scale), q, v, vdot)
        _close(tau, tau_ref)
        context = _scaled_context(plant, 1.0)
        M_ref, _, tau_1 = _reference(plant, context, q, v, vdot)
        _close(r, tau_ref - tau_1)
        _close(M1, M_ref)
        _close(vdot + np.linalg.solve(M1, r + tau_ext), _forward(plant, context, tau + tau_ext))


def test_lanes_of_several_models_equal_one_model_calls(compiled):
    """Robots of different models in the lanes of one call (the 7-joint arm
    with and without a payload: one structure; the 3-joint test arms: a
    structure each), in changing orders (the lanes' numbers are kept from
    call to call and must follow the models), give each model's own
    numbers, exactly as a call with that model alone."""
    rng = np.random.default_rng(5)
    for names in (["iiwa14.urdf", "iiwa14_payload_5kg.urdf"],
                  ["damped_3joint.urdf", "welded_geared_3joint.urdf", "branched_3joint.urdf"]):
        unit = compiled[names[0]][1]
        n = unit.n
        for _ in range(4):
            chosen = rng.choice(names, unit.lanes)
            models = [compiled[name][2] for name in chosen]
            q, v, vdot = (rng.uniform(-3, 3, (unit.lanes, n)) for _ in range(3))
            scales = rng.uniform(0.5, 2.0, unit.lanes)
            together = unit.terms(models, q, v, vdot, scales)
            for lane, model in enumerate(models):
                alone = unit.terms([model], q[lane:lane + 1], v[lane:lane + 1], vdot[lane:lane + 1],
                                   scales[lane:lane + 1])
                for x, y in zip(together, alone):
                    np.testing.assert_array_equal(x[lane], y[0])


def test_a_model_of_known_frames_is_numbered_not_traced(compiled, monkeypatch):
    """The 7-joint arm's traced function given the payload model's tables
    (`trace_model`'s `like`: a process's next model of the same frames) is
    the payload model's own trace, its numbers bitwise; a model of other
    frames is traced."""
    tables = {name: dynamics.arm_tables(compiled[name][0], where=name, engine=Engine.NATIVE)
              for name in ("iiwa14.urdf", "iiwa14_payload_5kg.urdf", "ur5e.urdf")}
    bare = codegen.trace_model(tables["iiwa14.urdf"])
    payload = codegen.trace_model(tables["iiwa14_payload_5kg.urdf"])
    with monkeypatch.context() as patch:
        patch.setattr(dynamics, "arm_terms", lambda *args, **kwargs: pytest.fail("traced again"))
        renumbered = codegen.trace_model(tables["iiwa14_payload_5kg.urdf"], like=bare)
    assert renumbered == payload and renumbered.constants != bare.constants
    assert codegen.trace_model(tables["ur5e.urdf"], like=bare) == codegen.trace_model(tables["ur5e.urdf"])


def test_sincos_is_within_two_ulp_of_libm(compiled):
    """The generated code's sine and cosine (arms.c's ds_sincos) against
    NumPy's: within 2 ulp on |x| < 1e5 (of 2⁻⁸ near a zero of the function,
    where the reduced argument's rounding, 1e-16, dominates), NumPy's own
    beyond and for NaN."""
    unit = compiled["iiwa14.urdf"][1]
    rng = np.random.default_rng(9)
    x = np.concatenate([rng.uniform(-4, 4, 4000), rng.uniform(-100, 100, 4000), rng.uniform(-1e5, 1e5, 4000),
                        [0.0, -0.0, np.pi / 4, np.pi / 2, 1e5, -3e7, 1e300, np.inf, np.nan]])
    s, c = np.empty_like(x), np.empty_like(x)
    unit.lib.sincos_n(len(x), _p(x), s.ctypes.data_as(_dbl_p), c.ctypes.data_as(_dbl_p))
    small = np.abs(x) < 1e5
    with np.errstate(invalid="ignore"):
        wanted = np.sin(x), np.cos(x)
    for got, want in zip((s, c), wanted):
        ulp = np.spacing(np.maximum(np.abs(want[small]), 2.0 ** -8))
        assert np.max(np.abs(got[small] - want[small]) / ulp) <= 2.0
        np.testing.assert_array_equal(got[~small], want[~small])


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
    about 110 lines for the 2-link arm, 1 650 for the 7-joint arm (its mass
    properties, payload or none, read as numbers), τ, r and M1 included."""
    lines = {}
    for name in ("planar_2link.urdf", "iiwa14_payload_5kg.urdf"):
        plant = compiled[name][0]
        tables = dynamics.arm_tables(plant, where=name, engine=Engine.NATIVE)
        lines[name] = codegen.trace_model(tables).text.count("\n")
    assert lines["iiwa14_payload_5kg.urdf"] < 2000
    assert lines["planar_2link.urdf"] < 120
