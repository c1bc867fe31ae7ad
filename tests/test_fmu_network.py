"""The FMUs' network parameters: loss, jitter and seed (Integer / Int32),
per-link delays, directed weights; the Diagram FMU's schedule against the
master's stop time; what export refuses.

FMUs: the paper's Diagram FMUs of conftest's `fmus` (30 s, accuracy 1e-4),
ring5.yaml (per-link delays) and a directed 3-robot paper network as
Diagram and native FMUs, exported once per module; runs are ≤ 3 s."""

from __future__ import annotations

import numpy as np
import pytest
from paths import PAPER, REPO_ROOT

fmpy = pytest.importorskip("fmpy")

from fmpy import read_model_description  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402
from fmu_masters import Master  # noqa: E402

from drakesync.errors import ScenarioError  # noqa: E402
from drakesync.fmu.export import export_fmu  # noqa: E402
from drakesync.native import NATIVE  # noqa: E402
from drakesync.network import Network  # noqa: E402
from drakesync.scenario import load_scenario  # noqa: E402
from drakesync.schedule import make_schedule  # noqa: E402
from drakesync.simulate import simulate  # noqa: E402

RING5 = REPO_ROOT / "diagrams" / "ring5.yaml"
H = 0.01
ACCURACY = {"simulation.integrator.accuracy": 1e-4}
LOSSY = {"communication.loss": 0.3, "communication.jitter": 2, "communication.seed": 5}
# Robot 1 leads (listens to nobody), robot 2 listens to 1, robot 3 to 1 and 2.
DIRECTED = {"network.weights": [[0.0, 0.0, 0.0], [0.8, 0.0, 0.0], [0.3, 0.6, 0.0]]}
Q = [f"robot{i}.q[{j}]" for i in (1, 2, 3) for j in (1, 2)]
Q5 = [f"robot{i}.q[{j}]" for i in range(1, 6) for j in (1, 2)]


def _run(fmu, *, stop: float, names=Q, start_values=None) -> np.ndarray:
    """(steps + 1, len(names)) at every 10 ms communication point of fmpy."""
    result = fmpy.simulate_fmu(str(fmu), stop_time=stop, output_interval=H, step_size=H,
                               start_values=start_values or {}, output=names)
    return np.column_stack([result[name] for name in names])


def _q(result, names) -> np.ndarray:
    """A Result's q (samples, N, n) as (samples, len(names)) in the FMU's
    name order (`robotI.q[j]`)."""
    return np.column_stack([result.q[:, int(n.split(".")[0][5:]) - 1, int(n[-2]) - 1] for n in names])


def _errors(master: Master) -> list[str]:
    return [text for status, text in master.log if status >= 3]


@pytest.fixture(scope="module")
def ring5(tmp_path_factory):
    """ring5.yaml: {"diagram": FMI 2 Diagram FMU, "native": FMI 2 native FMU}."""
    folder = tmp_path_factory.mktemp("ring5")
    return {"diagram": export_fmu(RING5, folder / "ring5.fmu", overrides=ACCURACY),
            "native": export_fmu(RING5, folder / "ring5_native.fmu", native=True)}


@pytest.fixture(scope="module")
def directed(tmp_path_factory):
    """The directed paper network: {"diagram": FMI 3 Diagram FMU, "native": FMI 3 native FMU}."""
    folder = tmp_path_factory.mktemp("directed")
    overrides = {**DIRECTED, **ACCURACY}
    return {"diagram": export_fmu(PAPER, folder / "directed.fmu", fmi=3, overrides=overrides),
            "native": export_fmu(PAPER, folder / "directed_native.fmu", fmi=3, native=True,
                                 overrides=overrides)}


# --- loss, jitter, seed ------------------------------------------------------------

@pytest.mark.parametrize("fmi", [2, 3])
def test_lossy_jittery_parameters_run_as_simulate(fmus, fmi):
    fmu_q = _run(fmus[fmi], stop=3.0, start_values=LOSSY)
    scenario = load_scenario(PAPER, overrides={**LOSSY, **ACCURACY, "simulation.duration": 3.0})
    direct = simulate(scenario)
    assert direct.schedule is not None                       # the links are scheduled
    assert np.max(np.abs(fmu_q - _q(direct, Q))) < 1e-6
    assert np.array_equal(fmu_q, _run(fmus[fmi], stop=3.0, start_values=LOSSY))
    other = _run(fmus[fmi], stop=3.0, start_values={**LOSSY, "communication.seed": 6})
    assert np.max(np.abs(other - fmu_q)) > 1e-3


def test_no_loss_no_jitter_is_the_run_without_them(fmus):
    unset = _run(fmus[2], stop=1.0)
    zero = _run(fmus[2], stop=1.0, start_values={"communication.loss": 0.0, "communication.jitter": 0,
                                                 "communication.seed": 9})
    assert np.array_equal(unset, zero)
    direct = simulate(load_scenario(PAPER, overrides={**ACCURACY, "simulation.duration": 1.0}))
    assert direct.schedule is None
    assert np.max(np.abs(unset - _q(direct, Q))) < 1e-6


@pytest.mark.parametrize("fmi", [2, 3])
def test_schedule_is_drawn_up_to_the_stop_time(fmus, fmi):
    """30 s bundled: a stop time of 30.5 s draws the schedule that far; without
    a stop time a step past 30 s is an Error with one line and the fix."""
    for stop_time in (30.5, None):
        m = Master(fmus[fmi], fmi, keep_log=True)
        if fmi == 2:
            m.fmu.setupExperiment(startTime=0.0, stopTime=stop_time)
            m.fmu.enterInitializationMode()
            m.fmu.setReal([m.vr["communication.loss"]], [0.3])
            m.fmu.setInteger([m.vr["communication.jitter"]], [2])
        else:
            m.fmu.enterInitializationMode(startTime=0.0, stopTime=stop_time)
            m.fmu.setFloat64([m.vr["communication.loss"]], [0.3])
            m.fmu.setInt32([m.vr["communication.jitter"]], [2])
        m.fmu.exitInitializationMode()
        if stop_time is not None:
            m.fmu.doStep(0.0, 30.5)
            assert np.all(np.isfinite(m.get(Q))) and not _errors(m)
        else:
            with pytest.raises(fmpy.fmi1.FMICallException):
                m.fmu.doStep(0.0, 30.5)
            (line,) = _errors(m)
            assert "\n" not in line and "ends at t = 30.01 s" in line
            assert "give the experiment a stop time" in line
            m.fmu.doStep(0.0, 1.0)                           # the instance is unchanged
        m.close()


# --- per-link delays --------------------------------------------------------------

def test_link_delay_parameters_run_as_simulate(ring5):
    md = read_model_description(str(ring5["diagram"]))
    delays = {v.name: float(v.start) for v in md.modelVariables if v.name.startswith("communication.link")}
    assert delays["communication.link_delays_1_2"] == 0.10 and delays["communication.link_delays_5_4"] == 0.45
    assert len(delays) == 10 and "communication.delay" not in {v.name for v in md.modelVariables}
    edited = load_scenario(RING5).communication.link_delays
    edited[0][1] = 0.3
    overrides = {"communication.link_delays": edited, "simulation.duration": 3.0, **ACCURACY}
    start = {"communication.link_delays_1_2": 0.3}
    diagram = _run(ring5["diagram"], stop=3.0, names=Q5, start_values=start)
    native = _run(ring5["native"], stop=3.0, names=Q5, start_values=start)
    assert np.max(np.abs(diagram - _q(simulate(load_scenario(RING5, overrides=overrides)), Q5))) < 1e-6
    assert np.max(np.abs(native - _q(NATIVE.run(load_scenario(RING5, overrides=overrides)), Q5))) < 1e-9
    assert np.max(np.abs(native - diagram)) < 1e-5          # 1.1e-6 here (accuracy 1e-4)
    unedited = _run(ring5["native"], stop=3.0, names=Q5)
    assert np.max(np.abs(unedited - native)) > 1e-2          # the parameter is used


# --- directed graphs ------------------------------------------------------------

def test_directed_weights_are_per_ordered_pair(directed):
    for fmu in directed.values():
        md = read_model_description(str(fmu))
        weights = {v.name: (float(v.start), v.description) for v in md.modelVariables
                   if v.name.startswith("network.weights")}
        assert sorted(weights) == [f"network.weights_{i}_{j}" for i in (1, 2, 3) for j in (1, 2, 3) if i != j]
        assert weights["network.weights_2_1"][0] == 0.8 and weights["network.weights_1_2"][0] == 0.0
        assert "robot 3 listens to robot 2" in weights["network.weights_3_2"][1]
    K = [row[:] for row in DIRECTED["network.weights"]]
    K[0][2] = 0.4                                             # robot 1 now listens to robot 3, one way
    overrides = {"network.weights": K, "simulation.duration": 2.0, **ACCURACY}
    start = {"network.weights_1_3": 0.4}
    diagram = _run(directed["diagram"], stop=2.0, start_values=start)
    native = _run(directed["native"], stop=2.0, start_values=start)
    assert np.max(np.abs(diagram - _q(simulate(load_scenario(PAPER, overrides=overrides)), Q))) < 1e-6
    assert np.max(np.abs(native - _q(NATIVE.run(load_scenario(PAPER, overrides=overrides)), Q))) < 1e-9
    assert np.max(np.abs(native - _run(directed["native"], stop=2.0))) > 1e-3


def test_directed_native_fmu_refuses_a_graph_without_spanning_tree(directed):
    m = Master(directed["native"], 3, keep_log=True)
    m.enter()
    m.set("network.weights_2_1", 0.0)       # robot 2 hears nobody: {robot1}, {robot2} are roots
    with pytest.raises(fmpy.fmi1.FMICallException):
        m.fmu.exitInitializationMode()
    (line,) = _errors(m)
    assert ("network.weights: the directed graph has no spanning tree (no robot's messages reach every"
            " robot): the groups {robot1}; {robot2} listen to no robot outside themselves") in line
    m.close()


# --- the variables ------------------------------------------------------------------

def test_integer_variables_and_validation(fmus, ring5, directed):
    for fmu, tag in ((fmus[2], "Integer"), (fmus[3], "Int32"), (ring5["diagram"], "Integer"),
                     (ring5["native"], "Integer"), (directed["diagram"], "Int32"),
                     (directed["native"], "Int32")):
        md = read_model_description(str(fmu))
        types = {v.name: (v.type, v.start) for v in md.modelVariables}
        assert types["communication.jitter"] == (tag, "0") and types["communication.seed"] == (tag, "0")
        assert types["communication.loss"][0] in ("Real", "Float64")
        assert "drakesync.stop_time" not in types
        assert validate_fmu(str(fmu)) == []


@pytest.mark.parametrize(("name", "value", "words"), [
    ("communication.loss", 1.5, "communication.loss: must be a probability in [0, 1], got 1.5"),
    ("communication.jitter", -1, "communication.jitter: expected a whole number of periods J"),
    ("communication.link_delays_2_3", 0.305,
     "communication.link_delays_2_3: 0.305 s is not a whole number of communication periods h = 0.01 s"),
])
@pytest.mark.parametrize("kind", ["diagram", "native"])
def test_refused_values_name_the_variable(ring5, kind, name, value, words):
    m = Master(ring5[kind], 2, keep_log=True)
    m.enter()
    (m.fmu.setInteger if isinstance(value, int) else m.fmu.setReal)([m.vr[name]], [value])
    with pytest.raises(fmpy.fmi1.FMICallException):
        m.fmu.exitInitializationMode()
    (line,) = _errors(m)
    assert line.startswith("parameters refused: ring5: ") and words in line and "\n" not in line
    m.close()


def test_native_fmu_draws_the_schedule_of_per_link_delays(ring5):
    """ring5's ten links of 0.10 ... 0.45 s with LOSSY: the native engine's run."""
    native = _run(ring5["native"], stop=3.0, names=Q5, start_values=LOSSY)
    scenario = load_scenario(RING5, overrides={**LOSSY, "simulation.duration": 3.0})
    assert np.max(np.abs(native - _q(NATIVE.run(scenario), Q5))) < 1e-9
    assert np.max(np.abs(native - _run(ring5["native"], stop=3.0, names=Q5))) > 1e-3


# --- export refusals -------------------------------------------------------------

def test_export_refuses_what_one_parameter_cannot_carry(tmp_path):
    scenario = load_scenario(PAPER, overrides={"communication.loss": 0.2, "simulation.duration": 1.0})
    schedule = tmp_path / "schedule.npz"
    make_schedule(scenario, Network.from_scenario(scenario)).save(schedule)
    cases = {
        "communication.loss": {"communication.loss": [[0, 0.1, 0.2], [0.1, 0, 0.1], [0.2, 0.1, 0]]},
        "communication.loss_model": {"communication.loss_model": "gilbert_elliott",
                                     "communication.gilbert_elliott": {"good_to_bad": 0.1,
                                                                       "bad_to_good": 0.3}},
        "communication.jitter": {"communication.jitter": [0.5, 0.3, 0.2]},
        "communication.schedule": {"communication.loss": 0.2, "communication.schedule": str(schedule)},
    }
    for key, overrides in cases.items():
        with pytest.raises(ScenarioError) as e:
            export_fmu(PAPER, tmp_path / "x.fmu", overrides=overrides)
        message = str(e.value)
        assert message.startswith(f"{key}: ") and "\n" not in message
        assert "one loss probability" in message or "one J parameter" in message
        assert not (tmp_path / "x.fmu").exists()
