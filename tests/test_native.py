"""The native engine: generated dynamics against MultibodyPlant, runs against
the Diagram integrated tightly and against the exact engine, the C core's
stepping and state copy, the build cache and the missing compiler.

The issue asks for agreement over 30 s; the Diagram at RK5 accuracy 1e-10
costs about 0.5 s of wall time per simulated second for 3 arms, so these
runs cover DIAGRAM_S seconds (the transient, where the engines' errors grow:
the native engine's difference to the Diagram stops growing once the robots
converge).  docs/native.md gives the 30 s figures.
"""

import dataclasses

import numpy as np
import pytest
from paths import DIAGRAMS
from paths import TEST_MODELS as MODELS
from pydrake.multibody.tree import BodyIndex, MultibodyForces

from drakesync import arm
from drakesync.diagram import build_network
from drakesync.engines.diagram import make_simulator
from drakesync.errors import RunRefused, SignalNotLogged
from drakesync.native import NATIVE, Simulation, engine, program
from drakesync.plan import prepare
from drakesync.random_networks import random_network
from drakesync.scenario import load_scenario, scenario_from_dict, scenario_to_dict
from drakesync.simulate import simulate
from drakesync.trajectory import desired

DIAGRAM_S = 4.0
TIGHT = {"simulation.integrator.scheme": "runge_kutta5", "simulation.integrator.accuracy": 1e-10,
         "simulation.integrator.max_step": 0.01, "simulation.integrator.error_control": True}
DIAGRAM_TOL_RAD = 1e-7
EXACT_TOL_RAD = 1e-8


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    """Every test builds into one fresh cache of this session."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path_factory.getbasetemp() / "xdg-cache"))


def _paper(name="paper.yaml", **overrides):
    return load_scenario(DIAGRAMS / name, overrides={"simulation.duration": DIAGRAM_S, **overrides})


def _with_models(scenario, models: list[str | None], q0=None):
    """The scenario with robots' model files (None: the shipped arm),
    relative to tests/models, and optionally other initial joints."""
    raw = scenario_to_dict(scenario)
    for k, robot in enumerate(raw["robots"]):
        robot["model"] = models[k]
        if q0 is not None:
            robot["q0"] = q0[k]
    return scenario_from_dict(raw, origin=scenario.name, base_dir=str(MODELS))


def _max_diff(a, b) -> float:
    assert a.q.shape == b.q.shape
    return float(np.max(np.abs(a.q - b.q)))


# --- the generated dynamics --------------------------------------------------


@pytest.mark.parametrize("model", [None, "damped_3joint.urdf", "planar_2link_heavy.urdf"])
def test_generated_terms_match_multibody_plant(model):
    """The engine's arm_terms (ds_arm_terms, one lane) against Drake: the
    controller's τ at mass scale s, r = τ − M(q, 1) a − b(q, q̇, 1) and M(q, 1)."""
    n = 3 if model == "damped_3joint.urdf" else 2
    scenario = _with_models(_paper(), [model] * 3, q0=[[0.1] * n] * 3)
    lib = program(scenario).library
    plant, _ = arm.make_controller_model(scenario=scenario, robot_index=0)
    lanes = lib.ds_lanes()
    K = np.empty(lib.ds_arm_terms(0, *[None] * 10))
    K_models = np.full(lanes, -1, dtype=np.int32)
    rng = np.random.default_rng(3)
    for _ in range(20):
        q, v, vdot = rng.uniform(-3, 3, n), rng.uniform(-5, 5, n), rng.uniform(-5, 5, n)
        scale = np.array([rng.uniform(0.5, 2.0)])
        references = []
        for s in (scale[0], 1.0):
            context = plant.CreateDefaultContext()
            for index in range(1, plant.num_bodies()):
                body = plant.get_body(BodyIndex(index))
                body.SetMass(context, s * body.default_mass())
            plant.SetPositions(context, q)
            plant.SetVelocities(context, v)
            forces = MultibodyForces(plant)
            plant.CalcForceElementsContribution(context, forces)
            references.append((plant.CalcMassMatrix(context),
                               plant.CalcInverseDynamics(context, vdot, forces)))
        (_, tau_ref), (M_ref, tau_1) = references
        inputs = [np.repeat(x[:, None], lanes, axis=1) for x in (q, v, vdot)]
        tau, r, M1 = np.empty((n, lanes)), np.empty((n, lanes)), np.empty((n * n, lanes))
        model_index = np.zeros(1, dtype=np.int32)
        lib.ds_arm_terms(1, model_index.ctypes.data_as(engine._int_p), *(engine._out(x) for x in inputs),
                         engine._out(scale), *(engine._out(x) for x in (tau, r, M1, K)),
                         K_models.ctypes.data_as(engine._int_p))
        for got, want in ((tau[:, 0], tau_ref), (r[:, 0], tau_ref - tau_1), (M1[:, 0].reshape(n, n), M_ref)):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


# --- against the Diagram -------------------------------------------------------


def _diagram(scenario):
    return simulate(load_like(scenario, engine="diagram"))


def load_like(scenario, **simulation):
    """The scenario with `simulation` fields replaced."""
    return dataclasses.replace(scenario, simulation=dataclasses.replace(scenario.simulation,
                                                                         **simulation))


@pytest.mark.parametrize("name, delay", [("paper.yaml", 0.0), ("paper.yaml", 0.5), ("paper.yaml", 1.0),
                                         ("paper_local.yaml", 0.0), ("paper_local.yaml", 0.5),
                                         ("paper_local.yaml", 1.0)])
def test_paper_scenario_agrees_with_the_diagram(name, delay):
    scenario = _paper(name, **TIGHT, **{"communication.delay": delay})
    native = NATIVE.run(scenario)
    reference = _diagram(scenario)
    assert native.metrics.engine == "native"
    assert _max_diff(native, reference) < DIAGRAM_TOL_RAD
    for key in ("v", "e2"):
        assert np.max(np.abs(getattr(native, key) - getattr(reference, key))) < 1e-5
    np.testing.assert_allclose(native.tau, reference.tau, atol=1e-3 * np.abs(reference.tau).max())
    np.testing.assert_array_equal(native.t, reference.t)


@pytest.mark.parametrize("case", ["ring5", "mass_scale", "damped_3joint", "mixed_models",
                                  "ring5_mixed_model_error", "random10_link_delays"])
def test_other_networks_agree_with_the_diagram(case):
    if case == "ring5":
        scenario = load_scenario(DIAGRAMS / "ring5.yaml", overrides={"simulation.duration": 2.0, **TIGHT})
    elif case == "ring5_mixed_model_error":
        # Five arms under model error: the arms' terms four robots a call and
        # one more, lanes of one structure (the 2-link arm, heavy or not) and
        # of another (joint frames away from the child's origin).
        ring = load_scenario(DIAGRAMS / "ring5.yaml", overrides={"simulation.duration": 2.0, **TIGHT,
                                                                  "controller_model.mass_scale": 1.2})
        scenario = _with_models(ring, [None, "planar_2link_heavy.urdf", "offset_joints_2link.sdf", None,
                                       "planar_2link_heavy.urdf"])
    elif case == "mass_scale":
        scenario = _paper(**TIGHT, **{"controller_model.mass_scale": 1.3})
    elif case == "damped_3joint":
        # With model error, so that the loop evaluates the spatial arm's terms.
        scenario = _with_models(_paper(**TIGHT, **{"controller_model.mass_scale": 1.2}),
                                ["damped_3joint.urdf"] * 3,
                                q0=[[1.0, 0.5, -0.5], [-1.0, 0.2, 0.8], [0.5, -0.6, 1.2]])
    elif case == "mixed_models":
        scenario = _with_models(_paper(**TIGHT), [None, "planar_2link_heavy.urdf", None])
    else:
        raw = scenario_to_dict(random_network(10, 4, delay=0.3, per_link_delays=True, duration=1.0))
        raw["simulation"]["integrator"].update(scheme="runge_kutta5", accuracy=1e-10)
        scenario = scenario_from_dict(raw, origin="random10")
    native = NATIVE.run(scenario)
    assert native.status != "diverged"
    assert _max_diff(native, _diagram(scenario)) < DIAGRAM_TOL_RAD


def _diagram_with_torque_step(scenario, *, at: float, torque: np.ndarray):
    """The Diagram with tau_ext = 0 until `at` (s), then `torque` (N, n)."""
    net = build_network(scenario)
    simulator = make_simulator(net)
    simulator.Initialize()
    simulator.AdvanceTo(at)
    for i in range(scenario.n_robots):
        net.diagram.GetInputPort(f"robot{i + 1}.tau_ext").FixValue(
            simulator.get_mutable_context(), torque[i])
    simulator.AdvanceTo(scenario.simulation.duration)
    return net.layout.split(net.log.FindLog(simulator.get_context()).data().T)["q"]


def test_external_torque_step_agrees_with_the_diagram():
    scenario = _paper(**TIGHT, **{"controller_model.mass_scale": 1.3})
    at, torque = 1.5, np.array([[3.0, -2.0], [0.0, 5.0], [-4.0, 1.0]])
    reference = _diagram_with_torque_step(scenario, at=at, torque=torque)
    native = NATIVE.run(scenario, tau_ext=lambda t: torque * (t >= at - 1e-12))
    free = NATIVE.run(scenario)
    assert np.max(np.abs(native.q - free.q)) > 1e-2          # the torque moves the arms
    assert np.max(np.abs(native.q - reference)) < DIAGRAM_TOL_RAD


# --- against the exact engine --------------------------------------------------


@pytest.mark.parametrize("name, delay", [("paper.yaml", 0.0), ("paper.yaml", 0.5),
                                         ("paper_local.yaml", 1.0)])
def test_agrees_with_the_exact_engine(name, delay):
    scenario = load_scenario(DIAGRAMS / name, overrides={"communication.delay": delay})
    native = NATIVE.run(scenario)
    exact = simulate(load_like(scenario, engine="exact"))
    assert _max_diff(native, exact) < EXACT_TOL_RAD
    assert native.status == exact.status != "diverged"


def test_converges_to_the_exact_engine_at_sixth_order():
    scenario = load_scenario(DIAGRAMS / "paper.yaml")
    exact = simulate(load_like(scenario, engine="exact"))
    errors = [_max_diff(NATIVE.run(scenario, substeps=m), exact) for m in (1, 2, 4)]
    assert errors[-1] < 1e-11
    for coarse, fine in zip(errors, errors[1:]):
        assert 40 < coarse / fine < 100                       # 2**6 = 64


# --- the C core ----------------------------------------------------------------


def test_step_to_and_state_copy_reproduce_one_run():
    scenario = _paper(**{"controller_model.mass_scale": 1.2, "simulation.duration": 1.0})
    prog = program(scenario)
    whole = Simulation(prog, scenario)
    (q_run, *_), diverged = whole.run(prepare(scenario).grid.log_times)
    assert not diverged
    pieces = Simulation(prog, scenario)
    for t in (0.25, 0.5):                     # on the period grid: the same steps
        assert pieces.step_to(t) == 0
    saved = pieces.get_state()
    pieces.step_to(1.0)
    end = pieces.outputs()["q"]
    np.testing.assert_array_equal(end, q_run[-1])
    split = Simulation(prog, scenario)
    split.step_to(0.123)                      # off the grid: one period in two steps
    split.step_to(1.0)
    np.testing.assert_allclose(split.outputs()["q"], end, rtol=0, atol=1e-9)
    pieces.set_state(saved)
    assert pieces.time == 0.5
    pieces.step_to(1.0)
    np.testing.assert_array_equal(pieces.outputs()["q"], end)
    pushed = Simulation(prog, scenario)
    pushed.step_to(1.0, tau_ext=np.ones((3, 2)))
    assert np.max(np.abs(pushed.outputs()["q"] - end)) > 1e-3
    with pytest.raises(ValueError):
        pushed.step_to(0.5)


def test_start_at_and_the_held_leader():
    """start_at(t0): on the grid in period t0/h with its messages still to
    sample, off it at t0 with the initial messages held until the next
    boundary; start_at(0) is a fresh simulation bit for bit.  desired() is
    the sine, or the held leader (which then drives the controllers)."""
    scenario = _paper(**{"simulation.duration": 1.0})
    prog = program(scenario)
    fresh = Simulation(prog, scenario)
    sim = Simulation(prog, scenario)
    sim.step_to(0.3)
    sim.start_at(0.0)
    np.testing.assert_array_equal(sim.get_state(), fresh.get_state())
    for t0, header in ((0.5, [0.5, 50, 0]), (0.505, [0.505, 50, 1])):
        sim.start_at(t0)
        np.testing.assert_allclose(sim.get_state()[:3], header, rtol=1e-14)
        np.testing.assert_array_equal(sim.get_state()[3:], fresh.get_state()[3:])
    q_d, qd_dot, qd_ddot = desired(scenario, np.array([0.505]))
    np.testing.assert_allclose(sim.desired(), np.concatenate([q_d, qd_dot, qd_ddot]), rtol=0, atol=1e-15)
    held = np.array([[0.2, -0.1], [0.0, 0.0], [0.0, 0.0]])
    sim.hold_leader(held)
    np.testing.assert_array_equal(sim.desired(3.0), held)
    sim.step_to(0.8)
    moved = sim.outputs()["q"]
    sim.hold_leader(None)
    np.testing.assert_allclose(sim.desired(0.8)[0], desired(scenario, np.array([0.8]))[0][0], atol=1e-15)
    sim.start_at(0.505)
    sim.step_to(0.8)
    assert np.max(np.abs(sim.outputs()["q"] - moved)) > 1e-3


def test_divergence_stops_the_run():
    strong = [[0, 8, 5], [8, 0, 2], [5, 2, 0]]          # ten times the paper's K
    scenario = _paper(**{"network.weights": strong, "simulation.duration": 30.0})
    result = NATIVE.run(scenario)
    assert result.status == "diverged"
    assert result.metrics.diverged_at_s == result.t[-1] < 10.0
    assert np.max(np.abs(result.q[-1])) > 1e3 or not np.all(np.isfinite(result.q[-1]))
    assert np.max(np.abs(result.q[-2])) <= 1e3


def test_signals_left_out_are_not_logged():
    """Logging q alone (what a sweep's metrics need) follows the same run:
    q and the metrics bit for bit; the Result says what it logged and
    refuses the others by name."""
    scenario = _paper(**{"simulation.duration": 3.0})
    every = NATIVE.run(scenario)
    q_only = NATIVE.run(scenario, signals=("q",))
    np.testing.assert_array_equal(q_only.q, every.q)
    assert q_only.logged == ("q",) and every.logged == ("q", "v", "e2", "tau")
    with pytest.raises(SignalNotLogged, match=r"^paper: this run did not log tau \(it logged q\)$"):
        _ = q_only.tau
    assert q_only.metrics.final_sync_error == every.metrics.final_sync_error
    with pytest.raises(ValueError, match="unknown signals"):
        NATIVE.run(scenario, signals=("torque",))
    # τ, computed after the run from the logged q, q̇ and v̇_des, is the
    # controller's torque that the core's outputs give at that instant.
    stepped = Simulation(program(scenario), scenario)
    stepped.step_to(every.t[-1])
    np.testing.assert_allclose(every.tau[-1], stepped.outputs()["tau"], rtol=0, atol=1e-12)
    assert every.metrics.output_time_s > 0 and q_only.metrics.output_time_s == 0


def test_log_period_off_the_period_grid():
    scenario = _paper(**TIGHT, **{"simulation.log_period": 0.015, "controller_model.mass_scale": 0.8})
    native = NATIVE.run(scenario)
    assert len(native.t) == int(DIAGRAM_S / 0.015) + 1
    assert _max_diff(native, _diagram(scenario)) < DIAGRAM_TOL_RAD


# --- build ---------------------------------------------------------------------


def test_build_is_cached_across_network_sizes(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    first = program(_paper())
    assert not first.cache_hit and first.path.parent == tmp_path / "drakesync" / "native"
    again = program(random_network(20, 2))
    assert again.cache_hit and again.path == first.path
    assert again.generate_s < 0.2
    assert str(tmp_path) not in first.source


def test_no_compiler_is_refused_in_one_line(monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.raises(RunRefused) as error:
        NATIVE.run(_paper())
    message = str(error.value)
    assert "\n" not in message and "engine: diagram" in message and "exact" in message


def test_failing_compiler_is_refused_in_one_line_and_leaves_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setenv("CC", "false")                   # a compiler that fails without a word
    with pytest.raises(RunRefused) as error:
        program(_paper())
    assert "\n" not in str(error.value) and "the C compiler failed" in str(error.value)
    cache = tmp_path / "drakesync" / "native"
    assert not list(cache.glob(".build-*")) and not list(cache.glob("*.o")) and not list(cache.glob("*.so"))


def test_cancelled_terms_equal_the_full_dynamics():
    """Where the controller's model is the arm, q̈ = v̇_des + M⁻¹ τ_ext is an
    identity: the loop that uses it and the loop that evaluates both sides
    (as the Diagram does) agree to rounding, with and without a torque."""
    scenario = _paper(**{"simulation.duration": 3.0})
    push = np.array([[2.0, -1.0], [0.5, 0.0], [0.0, 3.0]])
    for tau_ext in (None, lambda t: push * (t >= 1.0)):
        cancelled = NATIVE.run(scenario, tau_ext=tau_ext)
        full = NATIVE.run(scenario, tau_ext=tau_ext, full_dynamics=True)
        assert _max_diff(cancelled, full) < 1e-12
        np.testing.assert_allclose(cancelled.tau, full.tau, rtol=0, atol=1e-9)


def test_a_run_in_chunks_is_the_same_run(monkeypatch):
    """The C run returns every CHUNK_PERIODS periods (signals are handled
    between two), stopping unlogged inside a long gap between logged
    instants: 13-period chunks against a log every 50 periods give the
    one-call run bit for bit, and a divergence is still cut at the first
    logged sample past the bound."""
    scenario = _paper(**{"simulation.duration": 3.0, "simulation.log_period": 0.5})
    whole = NATIVE.run(scenario)
    monkeypatch.setattr(engine, "CHUNK_PERIODS", 13)
    chunked = NATIVE.run(scenario)
    for key in ("t", "q", "v", "e2", "tau"):
        np.testing.assert_array_equal(chunked.arrays[key], whole.arrays[key])
    unstable = _paper(**{"communication.delay": 1.5, "gains.lambda": 0.5, "simulation.duration": 30.0,
                         "simulation.log_period": 0.5})
    diverged = NATIVE.run(unstable)
    assert diverged.status == "diverged"
    monkeypatch.setattr(engine, "CHUNK_PERIODS", 1_000_000)
    np.testing.assert_array_equal(NATIVE.run(unstable).q, diverged.q)
