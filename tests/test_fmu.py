"""The FMU export (issue 3): FMI 2.0 and 3.0 co-simulation units of the
paper's Diagram, run in fmpy, libcosim and (when present) ecos.

Each FMU is built once per session.  The exported scenario is
diagrams/paper.yaml (τ = 0.5 s, h = 10 ms) at integrator accuracy 1e-4 to
keep the suite short; the direct runs use the same scenario.  Runs are
short (1-2 s) except the parity runs (10 s, as the issue fixes).
"""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from paths import PAPER

fmpy = pytest.importorskip("fmpy")
pytest.importorskip("pythonfmu")
pytest.importorskip("pythonfmu3")

from fmpy import extract, read_model_description  # noqa: E402
from fmu_masters import Q_NAMES, Master  # noqa: E402

from drakesync.diagram import build_network  # noqa: E402
from drakesync.engines.diagram import make_simulator  # noqa: E402
from drakesync.network import system_name  # noqa: E402
from drakesync.scenario import load_scenario, with_overrides  # noqa: E402

EXPORT = {"simulation.integrator.accuracy": 1e-4}   # as the `fmus` fixture (conftest.py)
H = 0.01




def direct_q(duration: float, overrides: dict | None = None, tau_ext: dict | None = None):
    """q (T, 6) at every 10 ms from a direct Diagram run."""
    scenario = with_overrides(load_scenario(PAPER, overrides=EXPORT), overrides or {})
    net = build_network(scenario, logging=False)
    simulator = make_simulator(net)
    context = simulator.get_mutable_context()
    for robot, value in (tau_ext or {}).items():
        net.diagram.GetInputPort(system_name(robot, "tau_ext")).FixValue(context, np.asarray(value))
    simulator.Initialize()
    steps = int(round(duration / H))
    out = np.empty((steps + 1, 6))

    def sample(k):
        out[k] = np.concatenate([p.GetPositions(p.GetMyContextFromRoot(context)) for p in net.plants])

    sample(0)
    for k in range(1, steps + 1):
        simulator.AdvanceTo(k * H)
        sample(k)
    return out


def fmu_q(path, duration, **kwargs):
    r = fmpy.simulate_fmu(str(path), stop_time=duration, output_interval=H, output=Q_NAMES, **kwargs)
    return np.column_stack([r[name] for name in Q_NAMES])


# --- fmpy ------------------------------------------------------------------

def test_validation_is_clean(fmus):
    from fmpy.validation import validate_fmu
    for fmi, path in fmus.items():
        assert validate_fmu(str(path)) == [], f"FMI {fmi}"
        md = read_model_description(str(path))
        assert md.fmiVersion == f"{fmi}.0"
        names = {v.name for v in md.modelVariables}
        for name in ("communication.delay", "gains.lambda", "robot1.kp", "robot3.kd",
                     "network.weights_1_2", "communication.model", "external_trajectory",
                     "robot2.tau_ext[1]", "leader.q_d[2]", "robot3.q[2]", "robot1.v[1]",
                     "robot2.tau[2]", "robot1.e2[1]", "q_d[1]", "tracking_error", "sync_error"):
            assert name in names, (fmi, name)


def test_parity_with_direct_run(fmus):
    """10 ms communication step, 10 s, τ = 0.5 s: every robotK.q[j] to 1e-6."""
    reference = direct_q(10.0)
    for fmi, path in fmus.items():
        q = fmu_q(path, 10.0)
        assert q.shape == reference.shape
        assert np.max(np.abs(q - reference)) < 1e-6, f"FMI {fmi}"


def test_parameters_take_effect(fmus):
    changed = {"communication.delay": 0.3, "gains.lambda": 1.5}
    reference = direct_q(1.5, changed)
    unchanged = direct_q(1.5)
    for fmi, path in fmus.items():
        q = fmu_q(path, 1.5, start_values=changed)
        assert np.max(np.abs(q - reference)) < 1e-6, f"FMI {fmi}"
    assert np.max(np.abs(reference - unchanged)) > 1e-3


def test_external_torque_input(fmus):
    """A constant disturbance on robot 2 equals the direct run with it."""
    torque = [3.0, -2.0]
    reference = direct_q(1.5, tau_ext={1: torque})
    signals = np.array([(0.0, *torque), (10.0, *torque)],
                       dtype=[("time", float), ("robot2.tau_ext[1]", float), ("robot2.tau_ext[2]", float)])
    q = fmu_q(fmus[2], 1.5, input=signals)
    assert np.max(np.abs(q - reference)) < 1e-6
    assert np.max(np.abs(reference - direct_q(1.5))) > 1e-3


@pytest.mark.parametrize("fmi", [2, 3])
def test_save_restore_replay_and_reset(fmus, fmi):
    """Save at 1 s, run to 2 s, restore, run again: the same numbers to the
    integrator's accuracy (a restore starts a fresh step size), and every
    restore of that state (also through serialisation) repeats the first
    restore to 1e-12; reset returns to the initial state."""
    m = Master(fmus[fmi], fmi)
    names = Q_NAMES + ["robot1.e2[1]", "robot2.tau[1]"]

    def run(t0, t1):
        m.t = t0
        return m.run(t1, H, on_grid=True, names=names)

    try:
        m.start()
        start = m.get(names)
        q1 = run(0.0, 1.0)
        state = m.get_state()
        serialized = m.serialize(state)
        first = run(1.0, 2.0)
        m.set_state(state)
        assert np.max(np.abs(m.get(names) - q1)) <= 1e-12
        again = run(1.0, 2.0)
        assert np.max(np.abs(again - first)) <= 1e-5          # accuracy 1e-4; measured 3.9e-7
        m.set_state(m.deserialize(serialized))
        assert np.max(np.abs(run(1.0, 2.0) - again)) <= 1e-12
        assert np.max(np.abs(first - q1)) > 1e-3
        m.fmu.reset()
        m.start()
        assert np.max(np.abs(m.get(names) - start)) <= 1e-12
        assert np.max(np.abs(run(0.0, 1.0) - q1)) <= 1e-12
    finally:
        m.close()


DIVERGING = {"network.weights_1_2": 20.0, "network.weights_1_3": 20.0,
             "network.weights_2_3": 20.0}


@pytest.mark.parametrize("fmi", [2, 3])
def test_diverging_parameters_discard_with_log(fmus, fmi, capfd):
    """Weights of 20 with τ = 0.5 s diverge near t = 1 s: the step is
    discarded with the reason in the log, fmpy ends the run at the last
    good time (or raises), and the same process goes on simulating."""
    try:
        r = fmpy.simulate_fmu(str(fmus[fmi]), stop_time=2.0, output_interval=H,
                              start_values=DIVERGING, debug_logging=True, output=Q_NAMES)
        assert r["time"][-1] < 1.5
    except Exception as e:
        assert "discard" in str(e).lower() or "error" in str(e).lower()
    assert "diverged at t = " in capfd.readouterr().out
    assert fmu_q(fmus[fmi], 0.05).shape == (6, 6)


@pytest.mark.parametrize("values, reason", [
    ({"communication.delay": -0.1}, "must be non-negative"),
    ({"communication.delay": 0.005}, "not a whole number of communication periods"),
    ({"robot2.kp": -1.0}, "Kp must be positive"),
    ({"robot1.kd": 0.0}, "Kd must be positive"),
])
def test_bad_parameters_refused_at_initialization(fmus, values, reason):
    m = Master(fmus[2], 2)
    messages = []
    try:
        m.enter(**values)
        with pytest.raises(Exception, match="status 3"):        # fmi2Error
            m.fmu.exitInitializationMode()
        with pytest.raises(Exception, match="status 3"):
            m.fmu.doStep(0.0, H)
    finally:
        m.close()
    # The reason reaches the log (fmpy's default logger prints it).
    from drakesync.fmu.runtime import NetworkRuntime
    runtime = NetworkRuntime(_resources(fmus[2]), lambda m, level: messages.append((level, m)))
    for name, value in values.items():
        runtime.set(name, value)
    assert not runtime.initialize()
    assert messages and messages[0][0] == "error" and reason in messages[0][1], messages


def _resources(path) -> Path:
    folder = Path(extract(str(path)))
    return folder / "resources"


def test_fmpy_command_line(fmus, tmp_path):
    out = tmp_path / "out.csv"
    run = subprocess.run(
        [sys.executable, "-m", "fmpy.command_line", "simulate", str(fmus[2]), "--stop-time", "0.2",
         "--start-values", "communication.delay", "0.5", "--output-file", str(out)],
        capture_output=True, text=True, timeout=120)
    if run.returncode != 0 and "No module named fmpy.command_line" in run.stderr:
        fmpy_cli = Path(sys.executable).with_name("fmpy")
        run = subprocess.run([str(fmpy_cli), "simulate", str(fmus[2]), "--stop-time", "0.2",
                              "--start-values", "communication.delay", "0.5",
                              "--output-file", str(out)],
                             capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    header = out.read_text().splitlines()[0]
    assert "robot1.q[1]" in header and "sync_error" in header


# --- libcosim --------------------------------------------------------------

def _libcosim_q(path, duration, start_values=None):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    execution = CosimExecution.from_step_size(int(round(H * 1e9)))
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(path), instance_name="net"))
    refs = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
    for name, value in (start_values or {}).items():
        execution.real_initial_value(index, refs[name], float(value))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    ok = execution.simulate_until(int(round(duration * 1e9)))
    q = np.array(observer.last_real_values(index, [refs[name] for name in Q_NAMES]))
    return ok, q, execution


def test_libcosim_matches_fmpy(fmus):
    pytest.importorskip("libcosimpy")
    ok, q, _ = _libcosim_q(fmus[2], 1.0)
    assert ok
    assert np.max(np.abs(q - fmu_q(fmus[2], 1.0)[-1])) < 1e-9


def test_libcosim_survives_divergence(fmus):
    pytest.importorskip("libcosimpy")
    ok, q, execution = _libcosim_q(fmus[2], 2.0, DIVERGING)
    assert not ok
    assert execution.status().current_time < int(1.5e9)


# --- ecos (a C++ host) -----------------------------------------------------

def _ecos_binary():
    try:
        import importlib.util
        spec = importlib.util.find_spec("ecospy")
    except Exception:
        spec = None
    if spec is None:
        return None, "ecospy is not installed"
    ecos = Path(spec.origin).parent / "binaries" / "ecos"
    if not ecos.is_file():
        return None, f"{ecos} is missing"
    for program in ("ecos", "proxyfmu"):
        p = ecos.with_name(program)
        if p.is_file() and not os.access(p, os.X_OK):
            try:
                p.chmod(p.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
            except OSError:
                return None, f"{p} is not executable (chmod +x it)"
    check = subprocess.run(["ldd", str(ecos)], capture_output=True, text=True)
    if "not found" in check.stdout:
        missing = [line.split()[0] for line in check.stdout.splitlines() if "not found" in line]
        return None, f"ecos needs {', '.join(missing)} (Debian: apt-get install libtbb12)"
    return ecos, ""


def _libpython():
    import sysconfig
    name = sysconfig.get_config_var("INSTSONAME")
    folder = sysconfig.get_config_var("LIBDIR")
    path = Path(folder) / name if name and folder else None
    return path if path is not None and path.is_file() else None


@pytest.mark.parametrize("fmi", [2, 3])
def test_ecos_command_line_master(fmus, fmi, tmp_path):
    """The FMU in a C++ host (ecos from ecospy), no LD_PRELOAD: the FMU's
    binary loads libpython of the environment named in DRAKESYNC_FMU_PYTHON."""
    ecos, why = _ecos_binary()
    libpython = _libpython()
    if ecos is None or libpython is None:
        reason = why or "no shared libpython3.11 (build Python with --enable-shared)"
        print(f"skipped: {reason}")
        pytest.skip(reason)
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    env["DRAKESYNC_FMU_PYTHON"] = sys.prefix
    run = subprocess.run([str(ecos), "simulate", "--path", str(fmus[fmi]), "--stopTime", "0.5",
                          "--stepSize", str(H)],
                         capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    (table,) = list(tmp_path.glob("*.csv"))
    lines = table.read_text().splitlines()
    header = [h.strip() for h in lines[0].split(",")]
    last = [x.strip() for x in lines[-1].split(",")]
    t = float(last[header.index("time")])
    reference = fmu_q(fmus[fmi], 0.5)[int(round(t / H))]
    for k, name in enumerate(Q_NAMES):
        column = header.index(f"instance::{name}[REAL]")
        assert abs(float(last[column]) - reference[k]) < 2e-6, name   # the CSV has 6 decimals


def test_accumulated_communication_points_cost_no_extra_steps(fmus):
    """A master that adds up its step sizes (t += h) misses the Diagram's
    event times k·h by rounding; the FMU snaps its targets back onto the
    grid, so it takes exactly the integrator steps of a run advanced to k·h
    (without the snap: one extra step per doStep that misses), and lands on
    the same state."""
    from drakesync.fmu.runtime import NetworkRuntime
    resources = _resources(fmus[2])
    runs = []
    for accumulate in (False, True):
        runtime = NetworkRuntime(resources, lambda message, level: None)
        assert runtime.initialize()
        t = 0.0
        for k in range(100):
            assert runtime.step(t, H)
            t = t + H if accumulate else (k + 1) * H
        assert accumulate or t == 100 * H
        integrator = runtime.simulator.get_integrator()
        runs.append((integrator.get_num_steps_taken(), list(runtime.outputs)))
    assert t != 100 * H                       # the accumulated time did drift
    assert runs[0][0] == runs[1][0]
    assert runs[0][1] == runs[1][1]


def test_outputs_equal_the_diagram_ports(fmus):
    """Every output value the FMU serves (one `signals` Eval per step) equals
    the Diagram's own ports at the same time, and the two errors equal
    simulate's formulas."""
    from drakesync.fmu.runtime import NetworkRuntime
    from drakesync.results import sync_error, tracking_error
    runtime = NetworkRuntime(_resources(fmus[2]), lambda message, level: None)
    assert runtime.initialize()
    for k in range(50):
        assert runtime.step(k * H, H)
    diagram, context = runtime.net.diagram, runtime.simulator.get_context()
    q = []
    for i in range(3):
        x = diagram.GetOutputPort(system_name(i, "state")).Eval(context)
        e2 = diagram.GetOutputPort(system_name(i, "e2")).Eval(context)
        tau = diagram.GetOutputPort(system_name(i, "tau")).Eval(context)
        for key, values in (("q", x[:2]), ("v", x[2:]), ("e2", e2), ("tau", tau)):
            for j in range(2):
                assert runtime.get(f"robot{i + 1}.{key}[{j + 1}]") == values[j]
        q.append(x[:2])
    q = np.array(q)[None]
    q_d = np.sin(np.full(2, context.get_time()))[None]       # paper.yaml: q_d = sin t
    assert np.allclose([runtime.get(f"q_d[{j}]") for j in (1, 2)], q_d[0], atol=1e-15)
    assert runtime.get("tracking_error") == pytest.approx(tracking_error(q, q_d)[0], abs=1e-15)
    assert runtime.get("sync_error") == pytest.approx(sync_error(q)[0], abs=1e-15)
