"""The scenario loader through its Python API: loading, overrides, the
round trip through `scenario_to_dict`, gain shapes, the choices, and every
refusal and warning (a table of bad documents -> message pattern).

Paths come from `Path(__file__)`: the tests pass from any working directory
(`in_tmp` moves there to make sure).
"""

import copy
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from paths import DIAGRAMS
from paths import PAPER as PAPER_YAML
from pydrake.common.yaml import yaml_dump

from drakesync.scenario import (
    INTEGRATORS,
    UNUSABLE_SCHEMES,
    ControllerKind,
    DelayModel,
    Engine,
    Scenario,
    ScenarioError,
    apply_overrides,
    gain_matrix,
    graph_components,
    is_directed,
    known_paths,
    load_scenario,
    read_raw,
    scenario_from_dict,
    scenario_to_dict,
    warn_if_disconnected,
    with_overrides,
)

RING5_YAML = DIAGRAMS / "ring5.yaml"
PAPER = yaml.safe_load(PAPER_YAML.read_text())


@pytest.fixture(autouse=True)
def in_tmp(tmp_path, monkeypatch):
    """Every test runs in an empty folder (nothing may depend on the cwd)."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _paper(**overrides) -> Scenario:
    return load_scenario(PAPER_YAML, overrides=overrides)


# Loading and the values it gives.

def test_paper_loads_with_table_1_values():
    s = _paper()
    assert (s.name, s.n_robots, s.n_joints) == ("paper", 3, 2)
    assert s.source == str(PAPER_YAML) and Path(s.base_dir) == DIAGRAMS
    assert s.communication.delay == 0.5 and s.communication.period == 0.01
    assert s.communication.model == DelayModel.PAPER == "paper"
    assert s.simulation.engine == Engine.DIAGRAM and s.simulation.controller == ControllerKind.COMPILED
    np.testing.assert_array_equal(gain_matrix(s.gains.kp, 3, 2), [[18, 18], [10, 10], [15, 15]])
    np.testing.assert_array_equal(gain_matrix(s.gains.kd, 3, 2), [[20, 20], [15, 15], [25, 25]])
    np.testing.assert_array_equal(gain_matrix(s.gains.lam, 3, 2), np.full((3, 2), 2.0))
    assert s.network.weights[0] == [0.0, 0.8, 0.5] and s.network.beta is None


def test_every_shipped_scenario_loads_without_a_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        names = [load_scenario(path).name for path in sorted(DIAGRAMS.glob("*.yaml"))]
    assert {"paper", "paper_local", "ring5"} <= set(names)


@pytest.mark.parametrize("value, expected", [
    (4, np.full((3, 2), 4.0)),
    ([1, 2, 3], [[1, 1], [2, 2], [3, 3]]),
    ([[1, 2], [3, 4], [5, 6]], [[1, 2], [3, 4], [5, 6]]),
    ("1e-4", np.full((3, 2), 1e-4)),            # YAML 1.1 reads 1e-4 as text
])
def test_gain_forms_give_n_by_n_joint_matrices(value, expected):
    s = _paper(**{"gains.kp": value})
    m = gain_matrix(s.gains.kp, s.n_robots, s.n_joints)
    assert m.shape == (3, 2)
    np.testing.assert_allclose(m, expected)


def test_overrides_set_nested_keys_and_leave_the_file_alone():
    s = _paper(**{"communication.delay": 0.2, "simulation.integrator.scheme": "radau3",
                  "trajectory.amplitude": [1.0, 0.5]})
    assert s.communication.delay == 0.2 and s.simulation.integrator.scheme == "radau3"
    assert s.trajectory.amplitude == [1.0, 0.5]
    assert _paper().communication.delay == 0.5


def test_with_overrides_returns_a_validated_copy():
    s = _paper()
    t = with_overrides(s, {"communication.model": "local", "gains.lambda": 1.5})
    assert (t.communication.model, t.gains.lam) == ("local", [[1.5]])
    assert (s.communication.model, s.gains.lam) == ("paper", [[2.0]])
    with pytest.raises(ScenarioError, match=rf"^{re.escape(str(PAPER_YAML))}: communication\.delay: must"):
        with_overrides(s, {"communication.delay": -1})
    with pytest.raises(ScenarioError, match=rf"^{re.escape(str(PAPER_YAML))}: gains\.kpp: unknown key path"):
        with_overrides(s, {"gains.kpp": 1})
    assert with_overrides(t, {"gains.kp": 3}).source == str(PAPER_YAML)


def test_scenario_to_dict_round_trips_through_yaml():
    s = _paper(**{"network.beta": [[0, 1, 1], [1, 0, 1], [1, 1, 0]]})
    data = scenario_to_dict(s)
    assert "lambda" in data["gains"] and "base_dir" not in data and "source" not in data
    text = yaml_dump(data)                    # plain YAML: no enum or Path objects inside
    again = scenario_from_dict(yaml.safe_load(text), origin=s.source, base_dir=s.base_dir)
    assert again == s


def test_known_paths_name_every_leaf():
    paths = known_paths()
    assert {"communication.delay", "gains.lambda", "simulation.integrator.scheme",
            "robots", "name", "controller_model.mass_scale"} <= set(paths)
    assert "simulation" not in paths and "base_dir" not in paths and "source" not in paths


def test_choices_are_str_enums_with_the_yaml_values():
    assert [str(m) for m in DelayModel] == ["paper", "local"]
    assert [str(m) for m in ControllerKind] == ["python", "compiled"]
    assert [str(m) for m in Engine] == ["diagram", "exact", "native"]
    assert {"runge_kutta3", "radau3", "implicit_euler"} <= set(INTEGRATORS)
    assert not set(UNUSABLE_SCHEMES) & set(INTEGRATORS)


# Refusals: a raw document (an edit of paper.yaml) -> the message.

def _set(path, value):
    def edit(data):
        *parents, leaf = path
        node = data
        for key in parents:
            node = node[key]
        node[leaf] = value
        return data
    return edit


def _delete(path):
    def edit(data):
        node = data
        for key in path[:-1]:
            node = node[key]
        del node[path[-1]]
        return data
    return edit


BAD_DOCUMENTS = {
    "missing key": (_delete(["gains", "kp"]), r"gains\.kp: missing key"),
    "unknown key": (_set(["gains", "kdd"], 3), r"gains\.kdd: unknown key \(known here: kp, kd, lambda\)"),
    "key with a newline": (_set(["gains", "k\np"], 3), r"gains\.'k\\np': unknown key"),
    "section not a mapping": (_set(["gains"], 5), r"gains: expected a mapping with kp, kd, lambda, got 5"),
    "robots not a list": (_set(["robots"], "abc"), r"robots: expected a list, got 'abc'"),
    "text for number": (_set(["communication", "delay"], "half"),
                        r"communication\.delay: expected a number, got 'half'"),
    "nan": (_set(["gains", "kp"], float("nan")), r"gains\.kp.*: must be finite"),
    "huge integer": (_set(["communication", "delay"], 10**400), r"communication\.delay: must be finite"),
    "bool for number": (_set(["communication", "period"], True), r"communication\.period: expected a number"),
    "number for bool": (_set(["simulation", "integrator"], {"error_control": 1}),
                        r"error_control: expected true or false"),
    "q0 length": (_set(["robots", 1, "q0"], [1.0]), r"robots\[1\]\.q0: has 1 angles.*same number"),
    "duplicate robot": (_set(["robots", 1, "name"], "robot1"), r"robots\[1\]\.name: 'robot1' is used twice"),
    "gain length": (_set(["gains", "kd"], [20, 15]), r"gains\.kd: has 2 entries"),
    "joint gains": (_set(["gains", "kp"], [[1, 2, 3]] * 3), r"gains\.kp: each robot's list must have 2"),
    "negative lambda": (_set(["gains", "lambda"], -1), r"gains\.lambda: Λ must be positive"),
    "no spanning tree": (_set(["network", "weights"], [[0, 0, 0], [0, 0, 0], [0.5, 0.2, 0]]),
                         r"network\.weights: the directed graph has no spanning tree"
                         r".*\{robot1\}; \{robot2\}"),
    "weights shape": (_set(["network", "weights"], [[0, 1], [1, 0]]), r"network\.weights: must be a 3×3"),
    "delay model": (_set(["communication", "model"], "lagged"),
                    r"communication\.model: unknown delay model 'lagged' \(use one of: paper, local\)"),
    "delay not multiple": (_set(["communication", "delay"], 0.505), r"communication\.delay: 0\.505 s is not"),
    "link delays shape": (_set(["communication", "link_delays"], [[0, 0.1]]),
                          r"communication\.link_delays: must be a 3×3"),
    "trajectory length": (_set(["trajectory", "phase"], [0, 1, 2]), r"trajectory\.phase: must be one number"),
    "engine": (_set(["simulation", "engine"], "fast"),
               r"simulation\.engine: unknown engine 'fast' \(use one of: diagram, exact, native\)"),
    "controller": (_set(["simulation", "controller"], "cpp"),
                   r"simulation\.controller: unknown controller 'cpp' \(use one of: python, compiled\)"),
    "scheme": (_set(["simulation", "integrator"], {"scheme": "rk45"}),
               r"simulation\.integrator\.scheme: unknown scheme 'rk45' \(use one of: .*runge_kutta3"),
    "velocity implicit euler": (
        _set(["simulation", "integrator"], {"scheme": "velocity_implicit_euler"}),
        r"velocity_implicit_euler cannot be used here: .*\(q, v, z\).*implicit_euler"),
    "log period past the run": (_set(["simulation", "log_period"], 30),
                                r"simulation\.log_period: 30 s is not shorter than simulation\.duration"),
    "mass scale": (_set(["controller_model"], {"mass_scale": 0}), r"controller_model\.mass_scale: must be"),
    "name with a slash": (_set(["name"], "../../x"), r"name: '\.\./\.\./x' must be a plain file name"),
    "absolute name": (_set(["name"], "/abs/path"), r"name: '/abs/path' must be a plain file name"),
    "name dot dot": (_set(["name"], ".."), r"name: '\.\.' must be a plain file name"),
    "blank name": (_set(["name"], "  "), r"name: must not be empty"),
    "name with NUL": (_set(["name"], "a\0b"), r"name: 'a\\x00b' must be a plain file name"),
    "model with NUL": (_set(["robots", 0, "model"], "a\0b.urdf"), r"robots\[0\]\.model: no such model file"),
    "top level a list": (lambda data: [1, 2], r"expected a mapping of keys at the top level, got \[1, 2\]"),
    # Issue 23: an empty burst chain is refused as an absent one is (it never lost a message).
    "empty gilbert_elliott": (_set(["communication"], {"loss_model": "gilbert_elliott",
                                                       "gilbert_elliott": {}}),
                              r"communication\.gilbert_elliott\.good_to_bad: missing key \(loss_model"
                              r" gilbert_elliott needs good_to_bad and bad_to_good"),
    "half a gilbert_elliott": (_set(["communication"], {"loss_model": "gilbert_elliott",
                                                        "gilbert_elliott": {"good_to_bad": 0.1}}),
                               r"communication\.gilbert_elliott\.bad_to_good: missing key"),
    "absent gilbert_elliott": (_set(["communication"], {"loss_model": "gilbert_elliott"}),
                               r"communication\.gilbert_elliott: missing key \(loss_model gilbert_elliott"
                               r" needs good_to_bad and bad_to_good"),
    "accuracy 10": (_set(["simulation", "integrator"], {"accuracy": 10}),
                    r"simulation\.integrator\.accuracy: must be in \(0, 1\), got 10: the target relative"),
    "loss text": (_set(["communication", "loss"], "abc"),
                  r"communication\.loss: expected a probability \(one number for every link\) or an N×N"
                  r" matrix of probabilities .*, got 'abc'$"),
    "loss true": (_set(["communication", "loss"], True),
                  r"communication\.loss: expected a probability .* got True$"),
    "loss flat list": (_set(["communication", "loss"], [0.1, 0.2, 0.3]),
                       r"communication\.loss: expected a probability .* got \[0\.1, 0\.2, 0\.3\]$"),
    "negative jitter": (_set(["communication", "jitter"], [1.5, -0.5]),
                        r"communication\.jitter\[1\]: -0\.5 is negative: the probabilities of 0, 1, \.\.\."
                        r" extra periods must be ≥ 0 and sum to 1$"),
}


@pytest.mark.parametrize("case", list(BAD_DOCUMENTS))
def test_bad_document_gives_one_line_naming_the_key(case):
    edit, pattern = BAD_DOCUMENTS[case]
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(edit(copy.deepcopy(PAPER)), origin="bad.yaml")
    message = str(info.value)
    assert message.startswith("bad.yaml: ") and "\n" not in message, message
    assert re.search(pattern, message), message


# Refusals of files and overrides.

def test_a_directory_is_named_as_such(tmp_path):
    with pytest.raises(ScenarioError, match=r"is a directory, not a scenario file"):
        load_scenario(tmp_path)
    with pytest.raises(ScenarioError, match=r"nothere\.yaml: no such scenario file"):
        load_scenario(tmp_path / "nothere.yaml")


def test_duplicate_keys_are_refused_with_both_lines(tmp_path):
    text = PAPER_YAML.read_text() + "gains:\n  kp: 1\n  kd: 1\n"
    path = tmp_path / "twice.yaml"
    path.write_text(text)
    first = 1 + next(k for k, line in enumerate(text.splitlines()) if line.startswith("gains:"))
    last = len(text.splitlines()) - 2
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value) == (f"{path}: line {last}: duplicate key 'gains' (first at line {first});"
                               " YAML would silently keep the later one: remove one")


def test_duplicate_keys_nested_and_merge_keys(tmp_path):
    path = tmp_path / "nested.yaml"
    path.write_text("a:\n  x: 1\n  x: 2\n")
    with pytest.raises(ScenarioError, match=r"line 3: duplicate key 'x' \(first at line 2\)"):
        read_raw(path)
    # A YAML merge key is not a duplicate; `_`-prefixed top-level keys are templates.
    path.write_text("_base: &b {x: 1, y: 2}\nc:\n  <<: *b\n  y: 3\n")
    assert read_raw(path) == {"c": {"x": 1, "y": 3}}


def test_yaml_syntax_error_is_one_line(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("robots: [\n  - {name: a")
    with pytest.raises(ScenarioError, match=r"broken\.yaml: YAML syntax error: ") as info:
        load_scenario(path)
    assert "\n" not in str(info.value)


def test_overrides_on_a_document_that_is_not_a_mapping(tmp_path):
    path = tmp_path / "list.yaml"
    path.write_text("- 1\n- 2\n")
    with pytest.raises(ScenarioError, match=rf"^{re.escape(str(path))}: expected a mapping of keys at the"
                                            r" top level, got \[1, 2\]$"):
        load_scenario(path, overrides={"simulation.duration": 0.2})
    with pytest.raises(ScenarioError, match=r"top level"):
        load_scenario(path)


@pytest.mark.parametrize("overrides, pattern", [
    ({"communication.dlay": 0.5}, r"communication\.dlay: unknown key path"),
    ({"gains": 5}, r"gains: expected a mapping with kp, kd, lambda, got 5"),
    ({"gains.kp.x": 5}, r"unknown key path"),
    ({"name": "/abs/path"}, r"name: '/abs/path' must be a plain file name"),
    ({"name": "../x"}, r"must be a plain file name"),
    ({"simulation.log_period": 0.5, "simulation.duration": 0.5}, r"log_period: 0\.5 s is not shorter"),
])
def test_bad_overrides_name_the_file_and_key(overrides, pattern):
    with pytest.raises(ScenarioError) as info:
        _paper(**overrides)
    assert str(info.value).startswith(f"{PAPER_YAML}: ") and re.search(pattern, str(info.value))


def test_override_through_a_scalar_section():
    raw = copy.deepcopy(PAPER)
    raw["gains"] = 5
    with pytest.raises(ScenarioError, match=r"^gains: expected a mapping of keys, got 5 \(setting gains\.kp"):
        apply_overrides(raw, {"gains.kp": 3})
    raw["simulation"] = None                 # an empty section takes the override
    assert apply_overrides(raw, {"simulation.duration": 2})["simulation"] == {"duration": 2}


def test_uniform_delay_with_link_delays_is_refused():
    with pytest.raises(ScenarioError) as info:
        load_scenario(RING5_YAML, overrides={"communication.delay": 1.0})
    assert re.match(rf"{re.escape(str(RING5_YAML))}: communication\.delay: a uniform delay .* does not"
                    r" apply to a scenario with communication\.link_delays", str(info.value))
    # Dropping the per-link delays makes the uniform delay mean what it says.
    s = load_scenario(RING5_YAML, overrides={"communication.delay": 1.0,
                                             "communication.link_delays": None})
    assert s.communication.link_delays is None and s.communication.delay == 1.0
    # Editing the per-link delays themselves is fine.
    raw = read_raw(RING5_YAML)
    delays = np.asarray(raw["communication"]["link_delays"]) * 2
    s = load_scenario(RING5_YAML, overrides={"communication.link_delays": delays.tolist()})
    assert s.communication.link_delays[0][1] == pytest.approx(0.2)


# Warnings: legal values that are probably not meant.

@pytest.mark.parametrize("overrides, pattern", [
    ({"communication.delay": 2.0, "simulation.duration": 1.0},
     r"communication\.delay: a delay of 2 s is longer than the run \(simulation\.duration = 1 s\)"),
    ({"communication.period": 2.0, "communication.delay": 0.0, "simulation.duration": 1.0},
     r"communication\.period: 2 s is longer than the run"),
    ({"simulation.duration": 1.005},
     r"simulation\.duration: 1\.005 s is not a whole number of log periods \(0\.01 s\): the last sample"
     r" is at 1 s"),
    ({"communication.link_delays": [[0, 0.1, 0.1], [0.1, 0.2, 0.1], [0.1, 0.1, 0]]},
     r"communication\.link_delays\[1\]\[1\]: 0\.2 s is ignored: it is on the diagonal"),
    ({"network.weights": [[0, 0.8, 0], [0.8, 0, 0.2], [0, 0.2, 0]],
      "communication.link_delays": [[0, 0.1, 0.3], [0.1, 0, 0.1], [0, 0.1, 0]]},
     r"communication\.link_delays\[0\]\[2\]: 0\.3 s is ignored: robots 1 and 3 are not linked"),
    # Issue 23: keys that nothing reads.
    ({"communication.link_delays": [[0, 0.1, 0.1], [0.1, 0, 0.1], [0.1, 0.1, 0]]},
     r"communication\.delay: 0\.5 s is not read: communication\.link_delays set every link's delay"),
    ({"communication.seed": 7},
     r"communication\.seed: not read: no link is lossy or jittery .* every seed gives the same run"),
    ({"communication.seed": 7, "communication.jitter": [1.0]}, r"communication\.seed: not read"),
    ({"simulation.controller": "python", "simulation.engine": "exact"},
     r"simulation\.controller: python is not read by engine exact"),
    # Issue 23: q_d faster than the messages.
    ({"trajectory.frequency": 1e4}, r"trajectory\.frequency: 10000 rad/s \(joint 1\) is above the Nyquist"
                                    r" frequency π/h = 314\.2 rad/s of communication\.period"),
])
def test_probably_unmeant_values_warn_in_one_line(overrides, pattern):
    with pytest.warns(UserWarning) as record:
        s = _paper(**overrides)
    messages = [str(w.message) for w in record]
    assert any(re.search(pattern, m) for m in messages), messages
    assert all("\n" not in m and m.startswith(f"{PAPER_YAML}: ") for m in messages)
    assert s.name == "paper"


def _messages(load) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        load()
    return [str(w.message) for w in caught]


def test_a_seed_that_draws_something_does_not_warn():
    for overrides in ({"communication.seed": 7, "communication.loss": 0.1},
                      {"communication.seed": 7, "communication.jitter": 1},
                      {"communication.seed": 7, "communication.loss_model": "gilbert_elliott",
                       "communication.gilbert_elliott": {"good_to_bad": 0.1, "bad_to_good": 0.5}}):
        assert _messages(lambda overrides=overrides: _paper(**overrides)) == [], overrides


def test_a_replayed_schedule_leaves_loss_jitter_and_seed_unread(tmp_path):
    replay = {"communication.schedule": str(tmp_path / "schedule.npz")}
    (tmp_path / "schedule.npz").write_bytes(b"")       # read by the run, not by the loader
    assert _messages(lambda: _paper(**replay)) == []
    messages = _messages(lambda: _paper(**replay, **{"communication.loss": 0.1, "communication.jitter": 2,
                                                      "communication.seed": 3}))
    assert [m.split(": ")[1] for m in messages] == ["communication.loss", "communication.jitter",
                                                    "communication.seed"]
    assert all(m.startswith(f"{PAPER_YAML}: ") and "not read: communication.schedule replays" in m
               and "\n" not in m for m in messages), messages


def test_one_robot_with_a_loss_is_told_it_has_no_links():
    raw = {"robots": [{"name": "solo", "q0": [0.5, 0.5]}], "gains": {"kp": 10, "kd": 10},
           "network": {"weights": [[0]]}, "communication": {"loss": 0.5}, "simulation": {"duration": 1}}
    messages = _messages(lambda: scenario_from_dict(raw, origin="solo.yaml"))
    assert messages == ["solo.yaml: communication.loss: 0.5 is ignored: a network of one robot has no links"]


def test_disconnected_graph_warning_names_the_file():
    s = _paper(**{"network.weights": [[0, 0.8, 0], [0.8, 0, 0], [0, 0, 0]]})
    with pytest.warns(UserWarning) as record:
        assert warn_if_disconnected(s) == [[0, 1], [2]]
    assert [str(w.message) for w in record] == [
        f"{PAPER_YAML}: network.weights: the network graph is disconnected (robot1, robot2; robot3): robots"
        " in different components cannot synchronise"]
    assert _messages(lambda: warn_if_disconnected(_paper())) == []


@pytest.mark.parametrize("weights, beta, directed, components", [
    ([[0, 1], [1, 0]], None, False, [[0, 1]]),
    ([[0, 1], [0, 0]], None, True, [[0, 1]]),                  # robot 1 listens to robot 2
    ([[0, 1], [1, 0]], [[0, 1], [0, 0]], True, [[0, 1]]),      # K symmetric, β not
    ([[0, 0, 0], [0, 0, 2], [0, 2, 0]], None, False, [[0], [1, 2]]),
])
def test_is_directed_and_graph_components(weights, beta, directed, components):
    assert is_directed(weights, beta) is directed
    assert graph_components(weights, beta) == components


# Model files.

ONE_JOINT_URDF = """<?xml version="1.0"?>
<robot name="one">
  <link name="base"/>
  <link name="rod"><inertial><mass value="1"/>
    <inertia ixx="0" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
  <joint name="j" type="continuous"><parent link="base"/><child link="rod"/>
    <axis xyz="0 -1 0"/></joint>
</robot>
"""


def test_model_file_errors_name_the_scenario_file(tmp_path):
    from drakesync.arm import make_controller_model
    (tmp_path / "one.urdf").write_text(ONE_JOINT_URDF)
    (tmp_path / "bad.urdf").write_text("<robot name='x'><link")
    data = copy.deepcopy(PAPER)
    data["robots"][2]["model"] = "one.urdf"
    data["robots"][1]["model"] = "bad.urdf"
    path = tmp_path / "models.yaml"
    path.write_text(yaml.safe_dump(data))
    s = load_scenario(path)
    with pytest.raises(ScenarioError, match=rf"^{re.escape(str(path))}: robots\[2\]\.model: model"
                                            r" 'one\.urdf' has 1 positions"):
        make_controller_model(scenario=s, robot_index=2)
    with pytest.raises(ScenarioError, match=rf"^{re.escape(str(path))}: robots\[1\]\.model: cannot load"):
        make_controller_model(scenario=s, robot_index=1)


# Why velocity_implicit_euler is refused.

def test_velocity_implicit_euler_misreads_the_diagram_state():
    """Drake's VelocityImplicitEulerIntegrator takes the first num_q entries
    of the flat continuous state as q; a network Diagram stores the state
    robot by robot, so those entries are robot 1's q and v.  Its run differs
    from RK3 by radians after one second (the reason the loader refuses it):
    if Drake ever reads the state by its parts, this test says so."""
    from pydrake.systems.analysis import ResetIntegratorFromFlags

    from drakesync.diagram import build_network
    from drakesync.engines.diagram import make_simulator

    s = _paper(**{"simulation.integrator.error_control": False, "simulation.duration": 1.0})
    net = build_network(s, logging=False)
    finals = {}
    for scheme in ("runge_kutta3", "velocity_implicit_euler"):
        simulator = make_simulator(net)
        state = simulator.get_context().get_continuous_state()
        flat = state.CopyToVector()
        q = state.get_generalized_position().CopyToVector()
        assert not np.array_equal(flat[: len(q)], q)          # not (q, v, z) in that order
        ResetIntegratorFromFlags(simulator, scheme, 1e-2)
        simulator.AdvanceTo(1.0)
        finals[scheme] = net.plants[0].GetPositions(
            net.plants[0].GetMyContextFromRoot(simulator.get_context()))
    assert np.max(np.abs(finals["velocity_implicit_euler"] - finals["runge_kutta3"])) > 1.0


def test_data_made_in_code_takes_enum_members_and_gives_plain_yaml():
    """A StrEnum member (as code passes one) is stored as its plain text,
    so that the scenario dumps as YAML; a large network builds fast."""
    from drakesync.random_networks import random_network
    s = random_network(40, 3, model=DelayModel.LOCAL, duration=1.0)
    assert type(s.communication.model) is str and s.communication.model == "local"
    assert "model: local" in yaml_dump(scenario_to_dict(s))
    assert with_overrides(s, {"gains.lambda": 1.5}).gains.lam == [[1.5]]


def test_random_networks_with_per_link_delays_do_not_warn():
    from drakesync.random_networks import random_network
    s = _messages(lambda: random_network(10, 7, delay=0.3, per_link_delays=True, duration=1.0))
    assert s == []
    t = random_network(10, 7, delay=0.3, per_link_delays=True, duration=1.0)
    assert t.communication.delay == 0.0 and np.max(t.communication.link_delays) <= 0.3
