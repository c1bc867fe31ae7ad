"""The self-contained (native) FMU (issue 15): `drakesync export-fmu
--native`, FMI 2 and 3, against the Diagram and the native engine; the
parameters at exit-initialization with the loader's words; state save,
restore and serialization; the source FMU built from its sources alone;
masters without Python (ecos with `env -i`, libcosimpy, fmutool -check).

FMUs of diagrams/paper.yaml, built once per module; runs are short (≤ 2 s
simulated, the Diagram references at accuracy 1e-8)."""

from __future__ import annotations

import csv
import ctypes
import os
import shutil
import stat
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from paths import PAPER, REPO_ROOT

fmpy = pytest.importorskip("fmpy")

from fmpy import extract, read_model_description  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402
from fmu_masters import LEADER_NAMES, Q_NAMES, Master, master_run, status  # noqa: E402

from drakesync.diagram import build_network  # noqa: E402
from drakesync.engines.diagram import make_simulator  # noqa: E402
from drakesync.errors import ScenarioError  # noqa: E402
from drakesync.fmu import binary, native  # noqa: E402
from drakesync.fmu.export import export_fmu  # noqa: E402
from drakesync.fmu.variables import overrides_from_values, spec_for, variable_table  # noqa: E402
from drakesync.limits import check_memory  # noqa: E402
from drakesync.native import NATIVE, engine  # noqa: E402
from drakesync.network import system_name  # noqa: E402
from drakesync.scenario import apply_overrides, load_scenario, read_raw, scenario_from_dict  # noqa: E402
from drakesync.trajectory import desired  # noqa: E402

H = 0.01


def _torque(t: float) -> np.ndarray:
    """(3, 2) N·m: a sine on robot 1's joint 1, a step at 0.7 s on robot 3's joint 2."""
    tau = np.zeros((3, 2))
    tau[0, 0] = 2.0 * np.sin(3.0 * t)
    tau[2, 1] = 1.5 if t >= 0.7 else 0.0
    return tau


def _diagram(overrides: dict, stop: float, dt: float, torque=None) -> np.ndarray:
    """q (6,) of the Diagram at accuracy 1e-8 stepped as a master steps an FMU."""
    scenario = load_scenario(PAPER, overrides={**overrides, "simulation.integrator.accuracy": 1e-8})
    net = build_network(scenario, logging=False)
    simulator = make_simulator(net)
    context = simulator.get_mutable_context()
    ports = [net.diagram.GetInputPort(system_name(i, "tau_ext")) for i in range(3)]
    simulator.Initialize()
    t = 0.0
    while t < stop - 1e-9:
        tau = np.zeros((3, 2)) if torque is None else torque(t)
        for i, port in enumerate(ports):
            port.FixValue(context, tau[i])
        t += dt
        simulator.AdvanceTo(t)
    return np.concatenate([p.GetPositions(p.GetMyContextFromRoot(context)) for p in net.plants])


# --- self-contained --------------------------------------------------------

@pytest.mark.parametrize("fmi", [2, 3])
def test_binary_needs_only_libc_and_libm(native_fmus, fmi):
    with zipfile.ZipFile(native_fmus[fmi]) as z:
        names = z.namelist()
        root = ElementTree.fromstring(z.read("modelDescription.xml"))
        (so,) = [n for n in names if n.startswith(f"binaries/{binary.PLATFORMS[fmi]}/")]
        data = z.read(so)
    assert root.find("CoSimulation").get("needsExecutionTool") == "false"
    assert not [n for n in names if n.endswith(".py") or "resources/" in n]
    path = Path(extract(str(native_fmus[fmi]))) / so
    dynamic = subprocess.run(["readelf", "-d", str(path)], capture_output=True, text=True).stdout
    needed = sorted(line.split("[")[1].rstrip("]") for line in dynamic.splitlines() if "(NEEDED)" in line)
    assert needed == ["libc.so.6", "libm.so.6"]
    assert b"python" not in data.lower() and b"drake_" not in data
    assert validate_fmu(str(native_fmus[fmi])) == []


def test_same_variables_as_the_diagram_fmu(native_fmus):
    """Names, causality, variability, units, starts and value references of
    the shared variable table (what the Diagram FMU registers in order)."""
    scenario = load_scenario(PAPER)
    spec = spec_for(scenario, scenario_file="", model_identifier="paper", module_name="",
                    versions={"drakesync": "0"})
    table = variable_table(spec)
    for fmi, first in ((2, 0), (3, 1)):
        md = read_model_description(str(native_fmus[fmi]))
        variables = [v for v in md.modelVariables if v.name != "time"]
        assert [v.name for v in variables] == [v.name for v in table]
        assert [v.valueReference for v in variables] == list(range(first, first + len(table)))
        assert [v.causality for v in variables] == [v.kind for v in table]
        assert [v.unit for v in variables] == [v.unit for v in table]
        assert [v.description for v in variables] == [v.description for v in table]


# --- parity ------------------------------------------------------------------

@pytest.mark.parametrize("fmi, overrides, dt, torque", [
    (2, {}, 0.01, _torque),
    (3, {}, 0.015, _torque),
    (2, {"communication.model": "local", "communication.delay": 1.0}, 0.01, None),
    (3, {"communication.delay": 0.0}, 0.015, None),
])
def test_equals_the_diagram(native_fmus, fmi, overrides, dt, torque):
    """2 s against the Diagram at accuracy 1e-8 stepped the same way: within
    1e-6 rad (the parameters set at initialization, not exported)."""
    m = Master(native_fmus[fmi], fmi, keep_log=True)
    try:
        m.start(**overrides)
        q = m.run(2.0, dt, torque)
    finally:
        m.close()
    assert np.max(np.abs(q - _diagram(overrides, 2.0, dt, torque))) < 1e-6


PARITY_ACCURACY = 1e-6
PARITY_CASES = [(2, 0.01, model, delay) for model in ("paper", "local") for delay in (0.0, 0.5, 1.0)]
PARITY_CASES.append((3, 0.015, "paper", 0.5))


@pytest.fixture(scope="module")
def parity_diagram_fmus(tmp_path_factory):
    """{2, 3: the paper scenario's Diagram FMU at integrator accuracy 1e-6}:
    the session fixture's 1e-4 leaves up to 3.4e-6 rad over 30 s against
    the native FMU (measured), 1e-6 leaves ≤ 4e-8 (1e-8: 9e-9 at 4× the time)."""
    pytest.importorskip("pythonfmu")
    pytest.importorskip("pythonfmu3")
    folder = tmp_path_factory.mktemp("parity_diagram_fmu")
    return {fmi: export_fmu(PAPER, folder / f"diagram{fmi}.fmu", fmi=fmi,
                            overrides={"simulation.integrator.accuracy": PARITY_ACCURACY})
            for fmi in (2, 3)}


@pytest.mark.slow
@pytest.mark.parametrize("fmi, dt, model, delay", PARITY_CASES,
                         ids=[f"fmi{f}-h{dt}-{m}-tau{d}" for f, dt, m, d in PARITY_CASES])
def test_parity_grid_with_the_diagram_fmu(native_fmus, parity_diagram_fmus, fmi, dt, model, delay):
    """The issue's grid: native and Diagram FMU (accuracy 1e-6, fixture
    above) through fmpy for 30 s, the torque input (a sine on robot 1's
    joint 1, a step on robot 3's joint 2), communication.delay and
    communication.model set at initialization: max |Δq| over every robot,
    joint and communication point < 1e-6 rad.  The native FMU also moves
    off that run without the torque and at another delay (> 1e-3 rad), so
    the inputs and parameters reach it.  About 10 s a case on 2 shared cores."""
    parameters = {"communication.delay": delay, "communication.model": model}
    native = master_run(native_fmus[fmi], fmi, 30.0, dt, _torque, **parameters)
    diagram = master_run(parity_diagram_fmus[fmi], fmi, 30.0, dt, _torque, **parameters)
    assert native.shape == diagram.shape == (int(round(30.0 / dt)) + 1, 6)
    error = np.max(np.abs(native - diagram))
    print(f"\nparity FMI {fmi}, step {dt} s, {model}, tau = {delay} s: max |dq| = {error:.2e} rad")
    assert error < 1e-6
    assert np.max(np.abs(native - master_run(native_fmus[fmi], fmi, 30.0, dt, None, **parameters))) > 1e-3
    other = {**parameters, "communication.delay": 1.0 if delay == 0.5 else 0.5}
    assert np.max(np.abs(native - master_run(native_fmus[fmi], fmi, 30.0, dt, _torque, **other))) > 1e-3


def test_equals_the_native_engine(native_fmus):
    """3 s, paper model, τ = 0.5, external torque per period: the same core
    as `simulate_native`, so equal to 1e-12 rad."""
    reference = NATIVE.run(load_scenario(PAPER, overrides={"simulation.duration": 3.0}),
                                tau_ext=_torque)
    for fmi in (2, 3):
        m = Master(native_fmus[fmi], fmi, keep_log=True)
        m.start()
        q = m.run(3.0, H, _torque)
        m.close()
        assert np.max(np.abs(q - reference.q[-1].ravel())) < 1e-12, fmi


# --- leader trajectory ------------------------------------------------------------

def _sine(t: float) -> np.ndarray:
    """(3, 2): the scenario's q_d, q̇_d, q̈_d at t, what a leader sends."""
    return np.stack([d[0] for d in desired(load_scenario(PAPER), np.array([t]))])


def _leader_start(t0: float = 0.0) -> dict:
    """external_trajectory on, the leader inputs at the start time."""
    return {"external_trajectory": True, **dict(zip(LEADER_NAMES, np.ravel(_sine(t0)).tolist()))}


@pytest.mark.parametrize("fmi, dt", [(2, 0.01), (3, 0.015)])
def test_leader_held_over_each_step(native_fmus, fmi, dt):
    """external_trajectory: the sine fed as the leader inputs at every
    communication point and held over the step (the Diagram FMU fixes its
    ports so) gives the native engine stepped with the same held leader,
    to 1e-12 rad over 2 s; q_d is the leader's."""
    scenario = load_scenario(PAPER)
    sim = engine.Simulation(engine.program(scenario), scenario)
    t = last = 0.0
    while t < 2.0 - 1e-9:
        sim.hold_leader(_sine(t))
        last, t = t, t + dt
        sim.step_to(t)
    assert np.array_equal(sim.desired(0.0), _sine(last))
    m = Master(native_fmus[fmi], fmi, keep_log=True)
    try:
        m.start(**_leader_start())
        assert np.array_equal(m.get(["q_d[1]", "q_d[2]"]), _sine(0.0)[0])
        q = m.follow(2.0, dt, _sine)
        assert m.get(["q_d[1]", "q_d[2]"]) == pytest.approx(_sine(last)[0], abs=1e-15)
    finally:
        m.close()
    assert np.max(np.abs(q - sim.outputs()["q"].ravel())) < 1e-12


@pytest.mark.slow
def test_leader_equals_the_diagram_fmu(native_fmus, tmp_path):
    """The same held leader into the Diagram FMU (accuracy 1e-8): within
    1e-6 rad over 2 s, with a torque input."""
    diagram = export_fmu(PAPER, tmp_path / "diagram2.fmu", fmi=2,
                         overrides={"simulation.integrator.accuracy": 1e-8})
    q = {}
    for name, path in (("native", native_fmus[2]), ("diagram", diagram)):
        m = Master(path, 2, keep_log=True)
        try:
            m.start(**_leader_start())
            q[name] = m.follow(2.0, H, _sine, _torque)
        finally:
            m.close()
    assert np.max(np.abs(q["native"] - q["diagram"])) < 1e-6


# --- parameters ---------------------------------------------------------------

def _loader_message(name, value) -> str:
    """The Diagram FMU's words for a refused parameter value."""
    scenario = load_scenario(PAPER)
    spec = spec_for(scenario, scenario_file="", model_identifier="paper", module_name="",
                    versions={"drakesync": "0"})
    values = {**spec.start, "external_trajectory": False, name: value}
    try:
        raw = apply_overrides(read_raw(PAPER), overrides_from_values(spec, values))
        check_memory(scenario_from_dict(raw, origin="paper"))
    except ScenarioError as e:
        return f"parameters refused: {e}"
    raise AssertionError(f"{name} = {value} is not refused")


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("name, value", [
    ("communication.delay", -0.1), ("communication.delay", 0.005), ("communication.delay", 1e6),
    ("gains.lambda", float("nan")), ("robot2.kp", -1.0), ("robot3.kd", float("inf")),
    ("network.weights_2_3", -0.5), ("communication.model", "lossy")])
def test_refused_parameter_is_an_error_with_the_loaders_words(native_fmus, fmi, name, value):
    m = Master(native_fmus[fmi], fmi, keep_log=True)
    try:
        m.enter(**{name: value})
        assert status(m.fmu.exitInitializationMode) == 3
        assert m.log == [(3, _loader_message(name, value))]
        assert status(m.fmu.doStep, 0.0, H) == 3
    finally:
        m.close()


def test_parameters_read_at_exit_initialization(native_fmus):
    """delay 0.3, local model, Kp, K_12 set before exit-initialization:
    the native engine on the overridden scenario (1e-12); afterwards a
    parameter is fixed (Error, the value kept)."""
    overrides = {"communication.delay": 0.3, "communication.model": "local",
                 "robot1.kp": 25.0, "network.weights_1_2": 0.4}
    scenario = load_scenario(PAPER, overrides={
        "communication.delay": 0.3, "communication.model": "local", "simulation.duration": 1.0,
        "gains.kp": [25, 10, 15], "network.weights": [[0, 0.4, 0.5], [0.4, 0, 0.2], [0.5, 0.2, 0]]})
    m = Master(native_fmus[2], 2, keep_log=True)
    m.start(**overrides)
    q = m.run(1.0, H)
    assert status(m.fmu.setReal, [m.vr["robot1.kp"]], [1.0]) == 3
    m.close()
    assert np.max(np.abs(q - NATIVE.run(scenario).q[-1].ravel())) < 1e-12


# --- sequence, inputs, instances ----------------------------------------------

@pytest.mark.parametrize("fmi", [2, 3])
def test_wrong_time_is_an_error_and_nan_input_a_discard(native_fmus, fmi):
    m = Master(native_fmus[fmi], fmi, keep_log=True)
    try:
        m.start()
        m.step(H)
        assert status(m.fmu.doStep, 0.5, H) == 3                       # not the FMU's time
        m.set("robot2.tau_ext[1]", float("nan"))
        before = m.get(Q_NAMES)
        assert status(m.fmu.doStep, m.t, H) == 2
        assert "robot2.tau_ext[1] is nan" in m.log[-1][1]
        assert np.array_equal(m.get(Q_NAMES), before)
        m.set("robot2.tau_ext[1]", 0.0)
        q = m.run(0.2, H)
        assert np.isfinite(q).all() and not np.array_equal(q, before)
    finally:
        m.close()


@pytest.mark.parametrize("fmi", [2, 3])
def test_divergence_is_a_discard_and_the_instance_stays_usable(native_fmus, fmi):
    """Weights 20 diverge before 1.5 s: that doStep is a Discard with one
    log line, the next an Error; getFMUstate and reset still work."""
    m = Master(native_fmus[fmi], fmi, keep_log=True)
    try:
        m.enter(**{name: 20.0 for name in ("network.weights_1_2", "network.weights_1_3",
                                           "network.weights_2_3")})
        m.fmu.exitInitializationMode()
        code = 0
        while code == 0 and m.t < 1.5:
            code = status(m.fmu.doStep, m.t, H)
            m.t += H
        assert code == 2 and m.t < 1.5
        assert m.log[-1][0] == 2 and "diverged at t = " in m.log[-1][1]
        assert status(m.fmu.doStep, m.t, H) == 3
        m.get_state()
        m.fmu.reset()
        m.start()
        assert np.isfinite(m.run(0.1, H)).all()
    finally:
        m.close()


def test_start_time_reset_and_two_interleaved_instances(native_fmus):
    """Start 5 s: q_d(5) = sin 5 and the native engine's run shifted by 5 s
    agrees with a second instance; reset returns to the start values; two
    instances with different delays interleaved equal each run alone."""
    a = Master(native_fmus[2], 2, name="a", keep_log=True)
    b = Master(native_fmus[2], 2, name="b", keep_log=True)
    a.start(5.0)
    assert a.get(["q_d[1]"])[0] == pytest.approx(np.sin(5.0), abs=1e-15)
    b.start(**{"communication.delay": 0.2})
    for _ in range(30):
        a.step(H)
        b.step(H)
    qa, qb = a.get(Q_NAMES), b.get(Q_NAMES)
    a.fmu.reset()
    a.start(5.0)
    assert np.array_equal(a.run(5.3, H), qa)
    a.close()
    b.fmu.freeInstance()
    c = Master(native_fmus[2], 2, name="c", keep_log=True)
    c.start(**{"communication.delay": 0.2})
    assert np.array_equal(c.run(0.3, H), qb)
    c.close()


# --- state ----------------------------------------------------------------------

@pytest.mark.parametrize("fmi", [2, 3])
def test_state_save_restore_serialize(native_fmus, fmi):
    """A save in the middle changes nothing; a restore replays bit for bit;
    the serialized state round-trips; a corrupt or short one is an Error."""
    plain = Master(native_fmus[fmi], fmi, keep_log=True)
    plain.start()
    reference = plain.run(1.0, H, _torque)
    plain.close()
    m = Master(native_fmus[fmi], fmi, keep_log=True)
    m.start()
    m.run(0.6, H, _torque)
    state, saved_at = m.get_state(), m.t
    assert np.array_equal(m.run(1.0, H, _torque), reference)
    data = bytes(m.serialize(state))
    m.set_state(state)
    m.t = saved_at
    assert np.array_equal(m.run(1.0, H, _torque), reference)
    m.set_state(m.deserialize(data))
    m.t = saved_at
    assert np.array_equal(m.run(1.0, H, _torque), reference)
    for broken in (data[:-9], data[:40], data[:100] + bytes([data[100] ^ 1]) + data[101:]):
        assert status(m.deserialize, broken) == 3
    assert "deserializeFMUstate" in m.log[-1][1]
    m.close()


def test_get_state_is_cheap(native_fmus):
    """getFMUstate + setFMUstate of the paper network (3 robots, τ = 0.5)
    under 50 µs a pair (measured through ctypes, 1000 pairs; about 2.5 µs here)."""
    import time
    m = Master(native_fmus[2], 2, keep_log=True)
    m.start()
    m.run(0.6, H)
    lib, component = m.fmu.dll, m.fmu.component
    state = ctypes.c_void_p()
    lib.fmi2GetFMUstate(component, ctypes.byref(state))
    start = time.perf_counter()
    for _ in range(1000):
        lib.fmi2GetFMUstate(component, ctypes.byref(state))
        lib.fmi2SetFMUstate(component, state)
    per_pair = (time.perf_counter() - start) / 1000
    lib.fmi2FreeFMUstate(component, ctypes.byref(state))
    m.close()
    assert per_pair < 50e-6


# --- the source FMU ----------------------------------------------------------

def _build_from_sources(fmu: Path, fmi: int, folder: Path) -> Path:
    """An unzipped copy of `fmu` whose binary is compiled from its sources
    alone (the files its model or build description names, FMI headers)."""
    unzipped = Path(extract(str(fmu), str(folder)))
    md = read_model_description(str(fmu))
    ident = md.coSimulation.modelIdentifier
    if fmi == 2:
        root = ElementTree.parse(unzipped / "modelDescription.xml").getroot()
        units = [f.get("name") for f in root.find("CoSimulation/SourceFiles")]
        options = list(native.CFLAGS)
    else:
        config = ElementTree.parse(unzipped / "sources" / "buildDescription.xml").getroot()[0]
        fileset = config.find("SourceFileSet")
        units = [f.get("name") for f in fileset.findall("SourceFile")]
        options = fileset.get("compilerOptions").split()
    target = unzipped / "binaries" / binary.PLATFORMS[fmi] / f"{ident}.so"
    target.unlink()
    run = subprocess.run(["cc", *options, "-shared", "-I", str(binary.headers()), "-o", str(target),
                          *(str(unzipped / "sources" / u) for u in units), "-lm"],
                         capture_output=True, text=True)
    assert run.returncode == 0 and run.stderr == "", run.stderr
    return unzipped


@pytest.mark.parametrize("fmi", [2, 3])
def test_source_fmu_builds_the_same_numbers(native_fmus, fmi, tmp_path):
    rebuilt = _build_from_sources(native_fmus[fmi], fmi, tmp_path / "rebuilt")
    runs = []
    for unzipped in (None, str(rebuilt)):
        m = Master(native_fmus[fmi], fmi, unzipped=unzipped, keep_log=True)
        m.start()
        runs.append(m.run(1.0, 0.015, _torque))
        m.close()
    assert np.array_equal(runs[0], runs[1])


def test_scenarios_it_cannot_carry_are_refused(tmp_path):
    with pytest.raises(ScenarioError, match="gilbert_elliott is not in the FMU"):
        export_fmu(REPO_ROOT / "diagrams" / "paper.yaml", tmp_path / "x.fmu", native=True,
                   overrides={"communication.loss_model": "gilbert_elliott",
                              "communication.gilbert_elliott": {"good_to_bad": 0.1, "bad_to_good": 0.3}})


# --- masters without Python ------------------------------------------------------

def _ecos() -> Path | None:
    try:
        import ecospy
    except ImportError:
        return None
    folder = Path(ecospy.__file__).parent / "binaries"
    program = folder / "ecos"
    for tool in folder.iterdir():
        if tool.is_file() and not tool.suffix:
            tool.chmod(tool.stat().st_mode | stat.S_IXUSR)
    return program if program.is_file() else None


@pytest.mark.parametrize("fmi", [2, 3])
def test_ecos_in_a_clean_environment(native_fmus, fmi, tmp_path):
    """`env -i` (no PATH, no LD_PRELOAD, no Python): the ecos master runs
    1 s and writes the same q as fmpy (its CSV has 6 decimals)."""
    ecos = _ecos()
    if ecos is None:
        pytest.skip("ecospy is not installed")
    fmu = tmp_path / f"paper{fmi}.fmu"
    shutil.copy2(native_fmus[fmi], fmu)
    run = subprocess.run(["env", "-i", str(ecos), "simulate", "--path", str(fmu), "--stopTime", "1",
                          "--stepSize", "0.01"], capture_output=True, text=True, cwd=tmp_path)
    assert run.returncode == 0, run.stdout + run.stderr
    (table,) = list(tmp_path.glob("**/*.csv"))
    rows = list(csv.reader(table.read_text().splitlines()))
    column = [k for k, name in enumerate(rows[0]) if "robot1.q[1]" in name][0]
    t = float(rows[-1][1])
    assert t > 0.98
    m = Master(native_fmus[fmi], fmi, keep_log=True)
    m.start()
    assert float(rows[-1][column]) == pytest.approx(m.run(t, H)[0], abs=1e-6)
    m.close()


def test_libcosimpy_runs_two_instances_on_its_threads(native_fmus):
    """libcosim steps its slaves on a thread pool: two instances with
    different delays in one execution equal fmpy's runs of each."""
    pytest.importorskip("libcosimpy")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    execution = CosimExecution.from_step_size(int(round(H * 1e9)))
    delays = {"a": 0.5, "b": 0.2}
    index = {name: execution.add_local_slave(CosimLocalSlave(fmu_path=str(native_fmus[2]),
                                                             instance_name=name)) for name in delays}
    refs = {v.name.decode(): v.reference for v in execution.slave_variables(index["a"])}
    execution.real_initial_value(index["b"], refs["communication.delay"], 0.2)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    assert execution.simulate_until(int(1e9))
    for name, delay in delays.items():
        q = np.array(observer.last_real_values(index[name], [refs[n] for n in Q_NAMES]))
        m = Master(native_fmus[2], 2, keep_log=True)
        m.start(**{"communication.delay": delay})
        assert np.max(np.abs(q - m.run(1.0, H))) < 1e-12, name
        m.close()


def test_fmutool_check_passes(native_fmus):
    fmutool = Path(sys.executable).with_name("fmutool")
    if not fmutool.is_file():
        pytest.skip("fmu-manipulation-toolbox is not installed")
    for path in native_fmus.values():
        run = subprocess.run([str(fmutool), "-input", str(path), "-check"], capture_output=True,
                             text=True, env={**os.environ, "PYTHONWARNINGS": "ignore"})
        text = run.stdout + run.stderr
        assert run.returncode == 0 and "seems to be compliant" in text, text
        assert "No semantic error" in text, text
