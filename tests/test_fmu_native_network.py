"""The native FMU's lossy and jittery links: `communication.loss`,
`.jitter` and `.seed` against the native engine (1e-9 rad) and the Diagram
FMU (1e-6 rad); the schedule drawn up to the master's stop time, a step
past it an Error in the Diagram FMU's words; the memory check counting the
rings; state save and restore with a schedule; the source FMU; a scenario
with loss in its file exported with --native.

FMUs of diagrams/paper.yaml (native, FMI 2 and 3, and one with the loss in
its file), exported once per module; the Diagram FMU is conftest's `fmus`
(accuracy 1e-4); runs are ≤ 5 s but one 30.5 s doStep of the native core."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from paths import PAPER

fmpy = pytest.importorskip("fmpy")

from fmpy import read_model_description  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402
from fmu_masters import Q_NAMES, Master, status  # noqa: E402
from test_fmu_native import _build_from_sources, _torque  # noqa: E402

from drakesync.errors import RunRefused  # noqa: E402
from drakesync.fmu.export import export_fmu  # noqa: E402
from drakesync.limits import check_memory  # noqa: E402
from drakesync.native import NATIVE  # noqa: E402
from drakesync.plan import estimate_memory  # noqa: E402
from drakesync.scenario import load_scenario  # noqa: E402

H = 0.01
LOSSY = {"communication.loss": 0.3, "communication.jitter": 2, "communication.seed": 5}


@pytest.fixture(scope="module")
def native(tmp_path_factory, native_fmus):
    """{2: FMI 2, 3: FMI 3 native FMU of paper.yaml (conftest), "lossy": FMI 2
    native FMU of paper.yaml with LOSSY in its file (through the command line)}."""
    folder = tmp_path_factory.mktemp("native_network")
    sets = [word for key, value in LOSSY.items() for word in ("--set", f"{key}={value}")]
    run = subprocess.run([sys.executable, "-m", "drakesync.cli", "export-fmu", str(PAPER), "--native",
                          *sets, "-o", str(folder / "lossy.fmu")], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    return {**native_fmus, "lossy": folder / "lossy.fmu"}


@pytest.fixture(scope="module")
def diagram_fine(tmp_path_factory):
    """The FMI 2 Diagram FMU of paper.yaml at integrator accuracy 1e-8
    (conftest's, at 1e-4, is 1.9e-6 rad from the native FMU over 5 s with LOSSY)."""
    folder = tmp_path_factory.mktemp("diagram_fine")
    return export_fmu(PAPER, folder / "paper_fine.fmu", overrides={"simulation.integrator.accuracy": 1e-8})


def _trace(fmu, fmi: int, stop: float, **parameters) -> np.ndarray:
    """q (steps + 1, 6) at every 10 ms communication point, fmpy's
    simulate_fmu (its stop time given to the FMU) with `parameters`."""
    result = fmpy.simulate_fmu(str(fmu), fmi_type="CoSimulation", stop_time=stop, step_size=H,
                               output_interval=H, start_values=parameters, output=Q_NAMES)
    return np.column_stack([result[name] for name in Q_NAMES])


def _engine(stop: float, **overrides) -> np.ndarray:
    """q (samples, 6) of the native engine on paper.yaml with overrides."""
    result = NATIVE.run(load_scenario(PAPER, overrides={**overrides, "simulation.duration": stop}))
    return result.q.reshape(len(result.q), -1)


def _errors(master: Master) -> list[str]:
    return [text for level, text in master.log if level >= 3]


def _lossy_master(fmu, fmi: int, stop_time: float | None = None, *, unzipped=None) -> Master:
    """A started instance with LOSSY, the master's stop time given where
    not None (`unzipped`: as Master's)."""
    m = Master(fmu, fmi, unzipped=unzipped, keep_log=True)
    if fmi == 2:
        m.fmu.setupExperiment(startTime=0.0, stopTime=stop_time)
        m.fmu.enterInitializationMode()
    else:
        m.fmu.enterInitializationMode(startTime=0.0, stopTime=stop_time)
    for name, value in LOSSY.items():
        if isinstance(value, int):
            (m.fmu.setInteger if fmi == 2 else m.fmu.setInt32)([m.vr[name]], [value])
        else:
            m.set(name, value)
    m.fmu.exitInitializationMode()
    return m


# --- against the native engine and the Diagram FMU -------------------------------

@pytest.mark.parametrize("fmi", [2, 3])
def test_lossy_jittery_parameters_equal_the_native_engine(native, fmi):
    q = _trace(native[fmi], fmi, 5.0, **LOSSY)
    reference = _engine(5.0, **LOSSY)
    assert q.shape == reference.shape == (501, 6)
    assert np.max(np.abs(q - reference)) < 1e-9                     # 7.8e-16 here
    other = _trace(native[fmi], fmi, 5.0, **{**LOSSY, "communication.seed": 6})
    assert np.max(np.abs(other - q)) > 1e-3                         # 8.7e-3 here
    assert np.max(np.abs(_trace(native[fmi], fmi, 5.0) - q)) > 1e-2  # lossless: 4.4e-2 away


def test_lossy_native_fmu_equals_the_diagram_fmu(native, diagram_fine):
    diagram = _trace(diagram_fine, 2, 5.0, **LOSSY)
    assert np.max(np.abs(_trace(native[2], 2, 5.0, **LOSSY) - diagram)) < 1e-6   # 9.4e-9 here


def test_loss_in_the_file_exports_and_runs_as_the_parameters(native):
    md = read_model_description(str(native["lossy"]))
    start = {v.name: v.start for v in md.modelVariables if v.name in LOSSY}
    assert start == {"communication.loss": "0.3", "communication.jitter": "2", "communication.seed": "5"}
    assert validate_fmu(str(native["lossy"])) == []
    assert np.array_equal(_trace(native["lossy"], 2, 2.0), _trace(native[2], 2, 2.0, **LOSSY))


# --- the schedule's end -------------------------------------------------------------

@pytest.mark.parametrize("fmi", [2, 3])
def test_stop_time_past_the_bundled_duration_runs(native, fmi):
    """30 s bundled, stop time 30.5 s: one doStep to 30.5 s is the native
    engine's 30.5 s run (its schedule drawn that far)."""
    m = _lossy_master(native[fmi], fmi, stop_time=30.5)
    m.fmu.doStep(0.0, 30.5)
    q = m.get(Q_NAMES)
    m.close()
    assert not _errors(m)
    assert np.max(np.abs(q - _engine(30.5, **LOSSY)[-1])) < 1e-9


@pytest.mark.parametrize("fmi", [2, 3])
def test_step_past_the_schedule_is_an_error_in_the_diagram_fmus_words(native, fmus, fmi):
    """No stop time: the schedule ends at 30.01 s; a doStep to 30.5 s or
    past 30.01 s is an Error with the Diagram FMU's one line, the instance
    unchanged (it steps on, saves its state, resets)."""
    lines = []
    for fmu in (fmus[fmi], native[fmi]):
        m = _lossy_master(fmu, fmi)
        with pytest.raises(fmpy.fmi1.FMICallException):
            m.fmu.doStep(0.0, 30.5)
        lines += _errors(m)
        m.close()
    diagram_line, native_line = lines
    assert native_line == diagram_line == (
        "doStep to t = 30.5 s: the arrival schedule of the lossy/jittery links ends at t = 30.01 s;"
        " give the experiment a stop time or set communication.horizon (it is drawn up to the later of the"
        " two)")
    m = _lossy_master(native[fmi], fmi)
    m.fmu.doStep(0.0, 30.01)                                        # the schedule's last period
    assert np.max(np.abs(m.get(Q_NAMES) - _engine(30.01, **LOSSY)[-1])) < 1e-9
    assert status(m.fmu.doStep, 30.01, H) == 3
    assert "ends at t = 30.01 s" in _errors(m)[-1]
    m.get_state()
    m.fmu.reset()
    m.start(**{"communication.loss": 0.3})
    assert np.isfinite(m.run(0.2, H)).all()
    m.close()


# --- memory ------------------------------------------------------------------------

def test_memory_check_counts_the_rings(native, monkeypatch):
    """A limit one byte under limits' lossy estimate: the lossless run
    passes, the lossy one is refused with check_memory's words."""
    scenario = load_scenario(PAPER, overrides=LOSSY)
    peak = estimate_memory(scenario).peak_bytes
    assert peak > estimate_memory(load_scenario(PAPER)).peak_bytes     # the rings are deeper
    with pytest.raises(RunRefused) as refused:
        check_memory(scenario, limit_bytes=peak - 1)
    monkeypatch.setenv("DRAKESYNC_MEMORY_LIMIT", str(peak - 1))
    m = Master(native[2], 2, keep_log=True)
    m.start()                                                        # lossless: fits
    m.fmu.reset()
    m.enter(**{"communication.loss": 0.3})
    m.fmu.setInteger([m.vr["communication.jitter"], m.vr["communication.seed"]], [2, 5])
    with pytest.raises(fmpy.fmi1.FMICallException):
        m.fmu.exitInitializationMode()
    (line,) = _errors(m)
    assert line == "parameters refused: paper: " + str(refused.value).split(": ", 1)[1]
    monkeypatch.setenv("DRAKESYNC_MEMORY_LIMIT", str(peak))
    m.fmu.reset()
    m.enter(**{"communication.loss": 0.3})
    m.fmu.setInteger([m.vr["communication.jitter"], m.vr["communication.seed"]], [2, 5])
    m.fmu.exitInitializationMode()
    m.close()


# --- state, sources ------------------------------------------------------------------

@pytest.mark.parametrize("fmi", [2, 3])
def test_state_save_restore_replays_with_loss(native, fmi):
    """With LOSSY: a restore replays bit for bit, in the same instance and
    in a fresh one (which redraws the schedule); the serialized state holds
    the deeper rings (larger than a lossless one)."""
    plain = _lossy_master(native[fmi], fmi)
    reference = plain.run(1.0, H, _torque)
    plain.close()
    m = _lossy_master(native[fmi], fmi)
    m.run(0.6, H, _torque)
    state, saved_at = m.get_state(), m.t
    data = bytes(m.serialize(state))
    assert np.array_equal(m.run(1.0, H, _torque), reference)
    m.set_state(state)
    m.t = saved_at
    assert np.array_equal(m.run(1.0, H, _torque), reference)
    m.close()
    fresh = Master(native[fmi], fmi, keep_log=True)
    fresh.start()
    lossless = bytes(fresh.serialize(fresh.get_state()))
    assert len(data) > len(lossless)
    fresh.set_state(fresh.deserialize(data))
    fresh.t = saved_at
    assert np.array_equal(fresh.run(1.0, H, _torque), reference)
    assert not _errors(fresh)
    fresh.close()


@pytest.mark.parametrize("fmi", [2, 3])
def test_source_fmu_builds_the_same_numbers_with_loss(native, fmi, tmp_path):
    rebuilt = _build_from_sources(native[fmi], fmi, tmp_path / "rebuilt")
    runs = []
    for unzipped in (None, str(rebuilt)):
        m = _lossy_master(native[fmi], fmi, unzipped=unzipped)
        runs.append(m.run(1.0, H))
        m.close()
    assert np.array_equal(runs[0], runs[1])
    assert np.max(np.abs(runs[0] - _engine(1.0, **LOSSY)[-1])) < 1e-9
