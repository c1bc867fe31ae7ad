"""Property: whatever document or `--set` it is given, the scenario loader
either returns a valid `Scenario` or raises `ScenarioError` with a one-line
message, and every warning it gives is one line; never another exception.

Documents are mutations of diagrams/paper.yaml's data (a value replaced by a
wrong type, a negative number, NaN/inf, text, a list of the wrong length; a
key deleted or added); `--set` values are read the way the command line
reads them (YAML).  About 10 s in all.
"""

import copy
import math
import warnings

import yaml
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from paths import PAPER as PAPER_YAML
from pydrake.common.yaml import yaml_dump_typed, yaml_load, yaml_load_typed

from drakesync.scenario import (
    Scenario,
    ScenarioError,
    gain_matrix,
    known_paths,
    load_scenario,
    scenario_from_dict,
    validate,
)

PAPER = yaml.safe_load(PAPER_YAML.read_text())

SETTINGS = settings(max_examples=150, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow])

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-3, 40), st.integers(min_value=10**300, max_value=10**400),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([-1.0, 0.0, 1e-300, 0.5, 1e308]),
    st.text(max_size=6), st.sampled_from(["1e-4", "paper", "local", "../x", "/abs", "a\0b", "radau3"]))
values = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=8)


def _node_paths(node, prefix=()):
    """Every (key or index) path into the document, the root's children first."""
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    paths = []
    for key, child in items:
        paths.append(prefix + (key,))
        paths += _node_paths(child, prefix + (key,))
    return paths


def _parent(doc, path):
    for key in path[:-1]:
        doc = doc[key]
    return doc


@st.composite
def documents(draw):
    doc = copy.deepcopy(PAPER)
    for _ in range(draw(st.integers(1, 3))):
        paths = _node_paths(doc)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent, key = _parent(doc, path), path[-1]
        action = draw(st.sampled_from(["replace", "delete", "add", "negate", "resize", "non-finite"]))
        old = parent[key]
        if action == "replace":
            parent[key] = draw(values)
        elif action == "delete":
            del parent[key]
        elif action == "add" and isinstance(old, dict):
            old[draw(st.sampled_from(["extra", "kp", "delay", "model", "lambda", "q0"]))] = draw(values)
        elif action == "negate" and isinstance(old, (int, float)) and not isinstance(old, bool):
            parent[key] = -old
        elif action == "resize" and isinstance(old, list):
            parent[key] = old[: draw(st.integers(0, max(0, len(old) - 1)))] or old * 2
        elif action == "non-finite":
            parent[key] = draw(st.sampled_from([math.nan, math.inf, -math.inf, 10**400]))
    return doc


def _assert_valid(scenario):
    assert isinstance(scenario, Scenario)
    validate(scenario)                                     # still valid as returned
    n, m = scenario.n_robots, scenario.n_joints
    assert n >= 1 and m >= 1
    for gain in (scenario.gains.kp, scenario.gains.kd, scenario.gains.lam):
        assert gain_matrix(gain, n, m).shape == (n, m)


def _load_or_refuse(load):
    """Runs `load()`; a Scenario must be valid, an error a one-line
    ScenarioError; every warning one line."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            scenario = load()
        except ScenarioError as e:
            assert str(e) and "\n" not in str(e), repr(str(e))
            event("refused")
        else:
            _assert_valid(scenario)
            event("loaded")
    for w in caught:
        assert issubclass(w.category, UserWarning) and "\n" not in str(w.message), str(w.message)


@SETTINGS
@given(doc=documents())
def test_any_mutated_document_loads_or_is_refused_in_one_line(doc):
    _load_or_refuse(lambda: scenario_from_dict(doc, origin="mutated.yaml"))


PATHS = st.one_of(st.sampled_from(known_paths()),
                  st.sampled_from(["gains", "simulation", "communication", "network", "robots.0",
                                   "gains.kp.x", "", ".", "a..b", "simulation.integrator"]),
                  st.text(alphabet="abcdegiklmnoprstuy._", max_size=20))
SET_VALUES = st.one_of(
    st.sampled_from(["5", "-1", "0", "1e-4", "nan", ".inf", "null", "[1, 2]", "[[1, 2], [3, 4]]",
                     "{kp: 1}", "{}", "[]", "true", "paper", "../x", "/abs/path", "'a b'",
                     "velocity_implicit_euler", "1e400", "0.5", "30"]),
    st.text(max_size=12))


@SETTINGS
@given(sets=st.lists(st.tuples(PATHS, SET_VALUES), min_size=1, max_size=3))
def test_any_set_strings_load_or_are_refused_in_one_line(sets):
    overrides = {}
    for path, text in sets:
        try:
            overrides[path] = yaml_load(data=f"value: {text}")["value"]   # as `--set` reads it
        except Exception:
            continue                                        # the CLI refuses it before the loader
    _load_or_refuse(lambda: load_scenario(PAPER_YAML, overrides=overrides))


# One typed constructor: a valid document gives the same Scenario from its
# file (`load_scenario`), from its data (`scenario_from_dict`, as sweeps, the
# FMU runtime and `with_overrides` build them) and through Drake's own typed
# loader (`yaml_load_typed` of the Scenario's typed dump): the same values
# of the same Python types (`repr` tells 1 from 1.0 and '1e-1' from 0.1).

positive = st.one_of(st.integers(1, 40), st.floats(0.05, 40.0), st.sampled_from(["1e-1", "2e1"]))
probability = st.one_of(st.sampled_from([0, 1, "1e-1"]), st.floats(0.0, 1.0))


def _matrix(entry):
    """3×3 with a zero diagonal (entries drawn off it)."""
    return st.lists(entry, min_size=6, max_size=6).map(
        lambda v: [[0, v[0], v[1]], [v[2], 0, v[3]], [v[4], v[5], 0]])


GAINS = st.one_of(positive, st.lists(positive, min_size=3, max_size=3),
                  st.lists(st.lists(positive, min_size=2, max_size=2), min_size=3, max_size=3))
TRAJECTORY = st.one_of(positive, st.lists(positive, min_size=2, max_size=2))
JITTER = st.one_of(st.none(), st.integers(0, 3), st.sampled_from([[1.0], [0.5, 0.5], [0.25, 0.25, 0.5]]))


@st.composite
def valid_documents(draw):
    doc = copy.deepcopy(PAPER)
    for key in ("kp", "kd", "lambda"):
        doc["gains"][key] = draw(GAINS)
    for key in ("amplitude", "frequency", "phase", "offset"):
        doc["trajectory"][key] = draw(TRAJECTORY)
    doc["network"]["weights"] = draw(_matrix(st.sampled_from([0.2, 0.8, 1, "5e-1"])).filter(
        lambda K: all(K[i][j] == K[j][i] for i in range(3) for j in range(3))) | st.just(PAPER["network"]
                                                                                       ["weights"]))
    comm = doc["communication"]
    comm["delay"] = draw(st.sampled_from([0, 0.5, 1, "1e-1"]))
    comm["seed"] = draw(st.integers(0, 2**62) | st.sampled_from([0.0, 3.0, "7"]))
    comm["loss"] = draw(st.none() | probability | _matrix(probability))
    comm["jitter"] = draw(JITTER)
    doc["robots"][0]["v0"] = draw(st.none() | st.lists(positive, min_size=2, max_size=2))
    doc["simulation"]["integrator"] = {"accuracy": draw(st.sampled_from([1e-3, "1e-5", 0.5])),
                                       "error_control": draw(st.booleans())}
    return doc


@settings(max_examples=40, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(doc=valid_documents())
def test_file_dict_and_drake_typed_load_build_the_same_scenario(doc, tmp_path_factory):
    path = tmp_path_factory.getbasetemp() / "document.yaml"
    path.write_text(yaml.safe_dump(doc))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")            # a jitter or loss on few links warns: not the point
        from_file = load_scenario(path)
        from_dict = scenario_from_dict(doc, origin=str(path), base_dir=path.parent)
    through_drake = yaml_load_typed(schema=Scenario, data=yaml_dump_typed(from_dict))
    assert repr(from_file) == repr(from_dict) == repr(through_drake)
    assert isinstance(from_dict.communication.seed, int) and isinstance(from_dict.communication.delay, float)
