"""Scenario files: the dataclasses, loading with `yaml_load_typed`, validation.

A scenario is read once, at the door: `load_scenario(path, overrides=...)`
reads the file (refusing a key given twice in one mapping, with both line
numbers: YAML itself keeps the later one without a word), checks every field
against the schema below (naming the file and the key path of anything
wrong), loads it with `pydrake.common.yaml.yaml_load_typed`, then checks the
values section by section (`validate`: shapes N and n, signs, a spanning
tree for a directed graph, probabilities of loss and jitter, delays that are
whole multiples of the communication period, a `name` that is a plain file
name).  Anything wrong raises `ScenarioError` with a one-line
message; nothing past this module has to doubt a `Scenario`.  Values that are
legal but probably not meant (a delay or a period longer than the run, a
`link_delays` entry where there is no link, a duration off the log grid) give
one-line `warnings.warn`s.

Key paths are fixed because other tools address them
(`--set communication.delay=0.5`).  Gains (`gains.kp`, `gains.kd`,
`gains.lambda`) accept one number (all robots and joints), a list of N numbers
(per robot) or N lists of n numbers (per robot and joint); the loaded
`Scenario` holds them as given, `gain_matrix()` turns them into (N, n) arrays.

The choices (`communication.model`, `simulation.controller`,
`simulation.engine`) are the `StrEnum`s `DelayModel`, `ControllerKind` and
`Engine`; a `Scenario` holds the plain strings of the file (a member compares
equal to its string: `scenario.communication.model == DelayModel.PAPER`).
`simulation.integrator.scheme` is one of Drake's `GetIntegrationSchemes()`
except the ones in `UNUSABLE_SCHEMES` (refused with the reason).

A uniform delay override (`communication.delay` through `apply_overrides`:
`--delay`, `--compare-delays`, a delay sweep) is refused on a scenario with
`communication.link_delays`, which set every link's delay themselves.
"""


import copy
import dataclasses
import enum
import math
import types
import typing
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.yaml import yaml_dump, yaml_load_typed
from pydrake.systems.analysis import GetIntegrationSchemes

from drakesync.errors import ScenarioError


class DelayModel(enum.StrEnum):
    """`communication.model`: which own state a robot compares with a
    neighbour's delayed message (SPEC.md)."""

    PAPER = "paper"    # its own message as delayed as the neighbour's (28)-(29)
    LOCAL = "local"    # its current state


class LossModel(enum.StrEnum):
    """`communication.loss_model`: independent losses with the probability
    `communication.loss`, or the two-state burst chain of
    `communication.gilbert_elliott` (SPEC.md: lost and late messages)."""

    BERNOULLI = "bernoulli"
    GILBERT_ELLIOTT = "gilbert_elliott"


class ControllerKind(enum.StrEnum):
    """`simulation.controller`: the readable `LeafSystem` or the one built
    from Drake's C++ systems (same ports, same numbers)."""

    PYTHON = "python"
    COMPILED = "compiled"


class Engine(enum.StrEnum):
    """`simulation.engine`: Drake's Simulator on the Diagram, the exact
    sampled-data engine, or the generated C core."""

    DIAGRAM = "diagram"
    EXACT = "exact"
    NATIVE = "native"


# Drake's integration schemes that cannot integrate a network's Diagram, and why.
UNUSABLE_SCHEMES = {
    "velocity_implicit_euler": (
        "Drake's VelocityImplicitEulerIntegrator reads the whole state vector as (q, v, z) in"
        " that order, but a Diagram of several arms and controllers stores it subsystem by"
        " subsystem, so it integrates other equations (27 rad tracking error on paper.yaml"
        " at t = 3 s, at any step size); use implicit_euler (the same method on the full state)"),
    "cenic": (
        "Drake's CENIC integrator needs the Diagram's one MultibodyPlant to be named 'plant',"
        " and a network has one plant per robot; use implicit_euler or radau3"),
}
INTEGRATORS = tuple(s for s in GetIntegrationSchemes() if s not in UNUSABLE_SCHEMES)

# The schema stores every gain as a nested list; `_GAIN_KEYS` are normalised
# on the way in (one number -> [[x]], N numbers -> [[x1], ..., [xN]]).
_GAIN_KEYS = ("kp", "kd", "lambda")


def _choices(choices) -> str:
    return ", ".join(choices)


@dataclass
class RobotConfig:
    """One arm.  `q0`, `v0` in rad and rad/s (n numbers each); `model` a
    URDF/SDF file relative to the scenario file (default: the shipped 2-link
    planar arm)."""

    name: str = ""
    q0: list[float] = field(default_factory=list)
    v0: list[float] | None = None
    model: str | None = None


@dataclass
class Gains:
    """Diagonal gains of (7).  The YAML key of `lam` is `lambda` (Λ, 1/s)."""

    kp: list[list[float]] = field(default_factory=list)
    kd: list[list[float]] = field(default_factory=list)
    lam: list[list[float]] = field(default_factory=lambda: [[2.0]])


@dataclass
class NetworkConfig:
    """Coupling weights K (N×N, symmetric, zero diagonal, ≥ 0) and β of (5)
    (defaults to K)."""

    weights: list[list[float]] = field(default_factory=list)
    beta: list[list[float]] | None = None


@dataclass
class GilbertElliott:
    """The two-state burst loss chain, per link and message: good -> bad
    with probability `good_to_bad`, bad -> good with `bad_to_good`; a
    message is lost with `loss_good` in the good state, `loss_bad` in the
    bad one (the chain starts in its stationary distribution)."""

    good_to_bad: float = 0.0
    bad_to_good: float = 1.0
    loss_good: float = 0.0
    loss_bad: float = 1.0


@dataclass
class Communication:
    """Delays in seconds.  `link_delays[i][j]` (0-based rows and columns) is
    the delay of link `i+1 -> j+1` (robot i+1's message to robot j+1) and
    overrides `delay` for that link.

    Lost and late messages (SPEC.md): `loss` the probability that a message
    is lost, [[p]] for every link or N×N per link (rows and columns as
    `link_delays`); `loss_model` bernoulli (independent losses) or
    gilbert_elliott (the burst chain `gilbert_elliott`); `jitter` the
    probabilities of 0, 1, 2, ... extra periods of delay (a number J in the
    file becomes J + 1 equal ones); `seed` the realisation; `schedule` a
    `schedule.npz` file (relative to the scenario file) replayed instead of
    drawing one.
    """

    delay: float = 0.0
    period: float = 0.01
    model: str = DelayModel.PAPER.value
    link_delays: list[list[float]] | None = None
    loss: list[list[float]] | None = None
    loss_model: str = LossModel.BERNOULLI.value
    gilbert_elliott: GilbertElliott | None = None
    jitter: list[float] | None = None
    seed: int = 0
    schedule: str | None = None


@dataclass
class Trajectory:
    """q_d,k(t) = offset_k + amplitude_k sin(frequency_k t + phase_k), rad,
    rad/s, rad; each a number for every joint or a list of n numbers."""

    amplitude: list[float] = field(default_factory=lambda: [1.0])
    frequency: list[float] = field(default_factory=lambda: [1.0])
    phase: list[float] = field(default_factory=lambda: [0.0])
    offset: list[float] = field(default_factory=lambda: [0.0])


@dataclass
class Integrator:
    """Drake integrator: `scheme` as in `ResetIntegratorFromFlags`,
    `accuracy` the target relative accuracy (error-controlled schemes),
    `max_step` in seconds (the fixed step when `error_control` is false)."""

    scheme: str = "runge_kutta3"
    accuracy: float = 1e-4
    max_step: float = 0.01
    error_control: bool = True


@dataclass
class Simulation:
    """Duration and logging period in seconds; which controller
    implementation and which engine run the scenario."""

    duration: float = 30.0
    log_period: float = 0.01
    integrator: Integrator = field(default_factory=Integrator)
    controller: str = ControllerKind.COMPILED.value
    engine: str = Engine.DIAGRAM.value


@dataclass
class ControllerModel:
    """The controller's own model of each arm: masses (and inertias) of the
    arm model scaled by `mass_scale` (1 = exact model)."""

    mass_scale: float = 1.0


@dataclass
class Scenario:
    name: str = ""
    robots: list[RobotConfig] = field(default_factory=list)
    gains: Gains = field(default_factory=Gains)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    communication: Communication = field(default_factory=Communication)
    trajectory: Trajectory = field(default_factory=Trajectory)
    simulation: Simulation = field(default_factory=Simulation)
    controller_model: ControllerModel = field(default_factory=ControllerModel)
    # Where relative model paths are resolved; not a YAML key.
    base_dir: str = field(default=".", metadata={"yaml": False})
    # The scenario file (or label) that messages about it name; not a YAML key.
    source: str = field(default="", metadata={"yaml": False})

    @property
    def n_robots(self) -> int:
        return len(self.robots)

    @property
    def n_joints(self) -> int:
        return len(self.robots[0].q0)


# Keys that must be present in the file (key path -> hint).
_REQUIRED = {
    "robots": "a list of robots, each with name and q0",
    "gains.kp": "a number, N numbers or N lists of n numbers",
    "gains.kd": "a number, N numbers or N lists of n numbers",
    "network.weights": "the N×N coupling matrix K (K_ij > 0: robot i listens to robot j)",
}


def _yaml_key(name: str) -> str:
    return "lambda" if name == "lam" else name


def _field_types(schema) -> dict[str, typing.Any]:
    hints = typing.get_type_hints(schema)
    return {
        _yaml_key(f.name): hints[f.name]
        for f in dataclasses.fields(schema)
        if f.metadata.get("yaml", True)
    }


def _optional_of(schema):
    """`X` for a schema type `X | None`, else None."""
    if typing.get_origin(schema) in (typing.Union, types.UnionType):
        return [a for a in typing.get_args(schema) if a is not type(None)][0]
    return None


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _as_number(value):
    """YAML 1.1 reads `1e-4` (no dot) as text: accept such text as a number."""
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def _is_finite(value) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:           # an int past the float range
        return False


def _show(value, limit: int = 60) -> str:
    """`repr(value)`, cut to `limit` characters (one line)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _conform(value, schema, path: str):
    """Checks raw YAML data against a schema type, raising ScenarioError with
    the key path of the first mismatch; returns the data with numbers written
    as text (`1e-4`) turned into numbers."""
    optional = _optional_of(schema)
    if optional is not None:
        return None if value is None else _conform(value, optional, path)
    if dataclasses.is_dataclass(schema):
        return _conform_mapping(value, schema, path)
    if typing.get_origin(schema) is list:
        (item_schema,) = typing.get_args(schema)
        if not isinstance(value, list):
            raise ScenarioError(f"{path or 'the file'}: expected a list, got {_show(value)}")
        return [_conform(item, item_schema, f"{path}[{k}]") for k, item in enumerate(value)]
    return _conform_scalar(value, schema, path or "the file")


def _conform_mapping(value, schema, path: str) -> dict:
    if not isinstance(value, dict):
        raise ScenarioError(f"{path or 'the file'}: expected a mapping of keys, got {_show(value)}")
    known = _field_types(schema)
    prefix = f"{path}." if path else ""
    for key in value:
        if key not in known:
            raise ScenarioError(f"{prefix}{key}: unknown key (known here: {', '.join(known)})")
    return {key: _conform(item, known[key], f"{prefix}{key}") for key, item in value.items()}


def _conform_scalar(value, schema, where: str):
    if schema is float:
        value = _as_number(value)
        if not _is_number(value):
            raise ScenarioError(f"{where}: expected a number, got {_show(value)}")
        if not _is_finite(value):
            raise ScenarioError(f"{where}: must be finite, got {_show(value)}")
        return value
    if schema is int:
        value = _as_number(value)
        if _is_number(value) and _is_finite(value) and value == int(value):
            return int(value)
        raise ScenarioError(f"{where}: expected a whole number, got {_show(value)}")
    expected = {bool: (bool, "true or false"), str: (str, "text")}.get(schema)
    if expected is None:
        raise AssertionError(f"schema type {schema} at {where} is not handled")
    if not isinstance(value, expected[0]):
        raise ScenarioError(f"{where}: expected {expected[1]}, got {_show(value)}")
    return value


def _normalise_gain(value, path: str):
    """One number -> [[x]]; a list of numbers -> [[x1], ...]; nested lists
    stay as they are."""
    value = _as_number(value)
    if _is_number(value):
        return [[value]]
    if isinstance(value, list) and all(_is_number(_as_number(v)) for v in value):
        return [[_as_number(v)] for v in value]
    if isinstance(value, list) and all(isinstance(v, list) for v in value):
        return value
    raise ScenarioError(
        f"{path}: expected a number, a list of N numbers or N lists of n"
        f" numbers, got {_show(value)}"
    )


MAX_JITTER_PERIODS = 10_000


def _uniform_jitter(value) -> list[float]:
    """`communication.jitter: J` -> J + 1 equal probabilities of 0 ... J
    extra periods."""
    value = _as_number(value)
    if not (_is_number(value) and _is_finite(value) and value == int(value)
            and 0 <= value <= MAX_JITTER_PERIODS):
        raise ScenarioError(
            f"communication.jitter: expected a whole number of periods J (0 ... {MAX_JITTER_PERIODS})"
            f" or a list of probabilities of 0, 1, ... extra periods, got {_show(value)}")
    return [1.0 / (int(value) + 1)] * (int(value) + 1)


def _normalise(raw: dict) -> dict:
    """Brings the raw YAML data to the schema's shapes (see module doc)."""
    raw = copy.deepcopy(raw)
    gains = raw.get("gains")
    if isinstance(gains, dict):
        for key in _GAIN_KEYS:
            if key in gains:
                gains[key] = _normalise_gain(gains[key], f"gains.{key}")
    communication = raw.get("communication")
    if isinstance(communication, dict):
        if _is_number(_as_number(communication.get("loss"))):
            communication["loss"] = [[_as_number(communication["loss"])]]
        if "jitter" in communication and not isinstance(communication["jitter"], list | None):
            communication["jitter"] = _uniform_jitter(communication["jitter"])
    trajectory = raw.get("trajectory")
    if isinstance(trajectory, dict):
        for key, value in trajectory.items():
            if _is_number(_as_number(value)):
                trajectory[key] = [_as_number(value)]
    return raw


def _check_required(raw: dict) -> None:
    """Every key of `_REQUIRED` is present, under sections that are mappings."""
    for path, hint in _REQUIRED.items():
        node, schema, walked = raw, Scenario, []
        for part in path.split("."):
            if not isinstance(node, dict):
                keys = ", ".join(_field_types(schema))
                raise ScenarioError(f"{'.'.join(walked)}: expected a mapping with {keys},"
                                    f" got {_show(node)}")
            if part not in node:
                raise ScenarioError(f"{path}: missing key ({hint})")
            node, schema = node[part], _field_types(schema)[part]
            walked.append(part)


def _known_paths(schema, prefix="") -> list[str]:
    paths = []
    for key, sub in _field_types(schema).items():
        sub = _optional_of(sub) or sub
        path = f"{prefix}{key}"
        if dataclasses.is_dataclass(sub):
            paths += _known_paths(sub, f"{path}.")
        else:
            paths.append(path)
    return paths


def known_paths() -> list[str]:
    """Every settable key path, e.g. `communication.delay`."""
    return _known_paths(Scenario)


def apply_overrides(raw: dict, overrides: dict[str, typing.Any]) -> dict:
    """Sets `overrides` (key path -> YAML value) in a copy of raw scenario
    data.  Unknown paths, data that is not a mapping where a path goes
    through, and a uniform `communication.delay` on a scenario with
    `communication.link_delays` raise ScenarioError."""
    if not isinstance(raw, dict):
        raise ScenarioError(f"expected a mapping of keys at the top level, got {_show(raw)}")
    raw = copy.deepcopy(raw)
    valid = known_paths()
    for path, value in overrides.items():
        if path not in valid and not any(p.startswith(path + ".") for p in valid):
            raise ScenarioError(
                f"{path}: unknown key path (e.g. communication.delay,"
                f" gains.lambda, network.weights)"
            )
        *parents, leaf = path.split(".")
        node = raw
        for depth, part in enumerate(parents):
            if node.get(part) is None:
                node[part] = {}
            node = node[part]
            if not isinstance(node, dict):
                raise ScenarioError(f"{'.'.join(parents[:depth + 1])}: expected a mapping of keys,"
                                    f" got {_show(node)} (setting {path})")
        node[leaf] = value
    if "communication.delay" in overrides and raw["communication"].get("link_delays") is not None:
        raise ScenarioError(
            "communication.delay: a uniform delay (--delay, --compare-delays, a delay sweep) does"
            " not apply to a scenario with communication.link_delays, which set every link's delay;"
            " change link_delays instead, or drop them with --set communication.link_delays=null")
    return raw


def _build(schema, data):
    """An instance of `schema` from data that `_conform` has checked."""
    if dataclasses.is_dataclass(schema):
        types_ = {f.name: t for f, t in zip(dataclasses.fields(schema),
                                            typing.get_type_hints(schema).values())}
        return schema(**{name: _build(types_[name], data[_yaml_key(name)])
                         for name in types_ if _yaml_key(name) in data})
    optional = _optional_of(schema)
    if optional is not None:
        return None if data is None else _build(optional, data)
    if typing.get_origin(schema) is list:
        (item_schema,) = typing.get_args(schema)
        return [_build(item_schema, item) for item in data]
    return float(data) if schema is float else data


def _typed(raw: dict, *, via_yaml: bool) -> Scenario:
    """A Scenario from raw data: through `yaml_load_typed` (scenario files),
    or built directly from the checked data (scenarios made in memory, where
    a YAML round trip of an N×N matrix costs minutes for N = 1000)."""
    data = _conform(_normalise(raw), Scenario, "")
    if not via_yaml:
        return _build(Scenario, data)
    gains = data.get("gains", {})
    if "lambda" in gains:
        gains["lam"] = gains.pop("lambda")
    try:
        return yaml_load_typed(schema=Scenario, data=yaml_dump(data))
    except (RuntimeError, ValueError, TypeError) as e:
        raise ScenarioError(str(e).splitlines()[0]) from None


def scenario_from_dict(
    raw: dict, *, origin: str = "<scenario>", base_dir: str = ".", via_yaml: bool = False
) -> Scenario:
    """Builds and validates a Scenario from raw YAML data (a dict);
    `via_yaml` loads it with `yaml_load_typed` (as scenario files are).
    `origin` (the file, or a label) starts every message and becomes
    `Scenario.source`."""
    try:
        if not isinstance(raw, dict):
            raise ScenarioError(f"expected a mapping of keys at the top level, got {_show(raw)}")
        _check_required(raw)
        scenario = _typed(raw, via_yaml=via_yaml)
        if not scenario.name:
            scenario.name = Path(origin).stem
        scenario.base_dir = str(base_dir)
        scenario.source = str(origin)
        validate(scenario)
    except ScenarioError as e:
        raise ScenarioError(f"{origin}: {e}") from None
    return scenario


class _UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's SafeLoader (as `pydrake.common.yaml.yaml_load` uses) that
    refuses a key given twice in one mapping instead of keeping the later."""

    def construct_mapping(self, node, deep=False):
        first_line = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=True)
            line = key_node.start_mark.line + 1
            try:
                seen = first_line.setdefault(key, line)
            except TypeError:           # an unhashable key: SafeLoader's own error follows
                continue
            if seen != line:
                raise ScenarioError(f"line {line}: duplicate key '{key}' (first at line {seen});"
                                    " YAML would silently keep the later one: remove one")
        return super().construct_mapping(node, deep=deep)


def read_raw(path: str | Path) -> dict:
    """The raw YAML data of a scenario file: ScenarioError for a missing
    file, a directory, a YAML syntax error or a duplicate key.  Top-level
    keys starting with `_` (YAML anchors, templates) are dropped, as
    `pydrake.common.yaml.yaml_load` does."""
    path = Path(path)
    if path.is_dir():
        raise ScenarioError(f"{path}: is a directory, not a scenario file (give a .yaml file)")
    if not path.is_file():
        raise ScenarioError(f"{path}: no such scenario file")
    try:
        raw = yaml.load(path.read_text(encoding="utf-8"), Loader=_UniqueKeyLoader)
    except ScenarioError as e:
        raise ScenarioError(f"{path}: {e}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"{path}: cannot read the file: {e}") from None
    except yaml.YAMLError as e:
        message = " ".join(str(e).split())
        raise ScenarioError(f"{path}: YAML syntax error: {message}") from None
    if isinstance(raw, dict):
        raw = {k: v for k, v in raw.items() if not (isinstance(k, str) and k.startswith("_"))}
    return raw if raw is not None else {}


def load_scenario(
    path: str | Path, *, overrides: dict[str, typing.Any] | None = None
) -> Scenario:
    """Loads, overrides (key path -> value) and validates a scenario file."""
    path = Path(path)
    raw = read_raw(path)
    if overrides:
        try:
            raw = apply_overrides(raw, overrides)
        except ScenarioError as e:
            raise ScenarioError(f"{path}: {e}") from None
    return scenario_from_dict(raw, origin=str(path), base_dir=path.parent, via_yaml=True)


def scenario_to_dict(scenario: Scenario) -> dict:
    """The scenario as YAML-ready data (the file's key names)."""
    data = dataclasses.asdict(scenario)
    data.pop("base_dir")
    data.pop("source")
    data["gains"]["lambda"] = data["gains"].pop("lam")
    return data


def with_overrides(scenario: Scenario, overrides: dict[str, typing.Any]) -> Scenario:
    """A validated copy of `scenario` with key paths overridden (messages
    name the scenario's file)."""
    origin = scenario.source or scenario.name
    try:
        raw = apply_overrides(scenario_to_dict(scenario), overrides)
    except ScenarioError as e:
        raise ScenarioError(f"{origin}: {e}") from None
    return scenario_from_dict(raw, origin=origin, base_dir=scenario.base_dir)


def gain_matrix(value: list[list[float]], n_robots: int, n_joints: int) -> np.ndarray:
    """A gain as an (N, n) array; `value` is a normalised gain (validated)."""
    return np.broadcast_to(np.asarray(value, dtype=float), (n_robots, n_joints)).copy()


def loss_matrix(comm: Communication, n_robots: int) -> np.ndarray:
    """The Bernoulli loss probability of every directed link as an (N, N)
    array, row the sender and column the receiver (as `link_delays`);
    zeros without `communication.loss`."""
    if comm.loss is None:
        return np.zeros((n_robots, n_robots))
    return np.broadcast_to(np.asarray(comm.loss, dtype=float), (n_robots, n_robots)).copy()


def jitter_probabilities(comm: Communication) -> np.ndarray:
    """(J + 1,): the probabilities of 0, 1, ..., J extra periods of delay
    ([1.0] without `communication.jitter`)."""
    return np.asarray(comm.jitter if comm.jitter is not None else [1.0], dtype=float)


def varying_links(comm: Communication, n_robots: int) -> np.ndarray:
    """(N, N) bool, row the sender and column the receiver: the links whose
    arrivals follow a schedule (lossy, jittery, or every link when
    `communication.schedule` replays a file)."""
    if comm.schedule is not None or comm.loss_model == LossModel.GILBERT_ELLIOTT \
            or np.any(jitter_probabilities(comm)[1:] > 0):
        return np.ones((n_robots, n_robots), dtype=bool)
    return loss_matrix(comm, n_robots) > 0


def trajectory_vector(value: list[float], n_joints: int) -> np.ndarray:
    """A trajectory parameter as an (n,) array."""
    return np.broadcast_to(np.asarray(value, dtype=float), (n_joints,)).copy()


def model_path(scenario: Scenario, robot_index: int) -> Path | None:
    """The model file of a robot, resolved against the scenario's folder
    (None: the shipped arm)."""
    model = scenario.robots[robot_index].model
    return None if model is None else Path(scenario.base_dir) / model


def is_multiple(value, period: float):
    """True where `value` (a number or an array) is a whole number of
    periods (to 1e-9 relative)."""
    value = np.asarray(value, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):
        steps = np.round(value / period)
        return np.abs(steps * period - value) <= 1e-9 * np.maximum(1.0, np.abs(value))


# Validation, one function per section.

def _fail(path: str, what: str):
    raise ScenarioError(f"{path}: {what}")


def _warn(scenario: Scenario, path: str, what: str) -> None:
    warnings.warn(f"{scenario.source}: {path}: {what}", stacklevel=3)


def validate(scenario: Scenario) -> None:
    """Checks values section by section (ScenarioError), then warns about
    legal values that are probably not meant."""
    _check_name(scenario.name)
    _check_robots(scenario)
    n_robots, n_joints = scenario.n_robots, scenario.n_joints
    _check_gains(scenario.gains, n_robots, n_joints)
    _check_network(scenario.network, n_robots)
    _check_communication(scenario.communication, n_robots)
    _check_schedule_file(scenario)
    _check_trajectory(scenario.trajectory, n_joints)
    _check_simulation(scenario.simulation)
    _check_controller_model(scenario.controller_model)
    _warn_timing(scenario)


def _check_name(name: str) -> None:
    """The name becomes a folder and file name (`results/<name>/`)."""
    if not name.strip():
        _fail("name", "must not be empty (it names the result folder)")
    if any(c in name for c in "/\\") or name in (".", "..") or any(ord(c) < 32 for c in name):
        _fail("name", f"{_show(name)} must be a plain file name (no '/', '\\', control"
              " characters, '.' or '..'): it names the result folder")


def _is_file(path: Path) -> bool:
    try:
        return path.is_file()
    except (OSError, ValueError):       # a name too long, a NUL character
        return False


def _check_robots(scenario: Scenario) -> None:
    robots = scenario.robots
    if not robots:
        _fail("robots", "at least one robot is needed")
    if not robots[0].q0:
        _fail("robots[0].q0", "needs one initial angle per joint")
    names = set()
    for k, robot in enumerate(robots):
        _check_robot(scenario, k, names)
        names.add(robot.name)


def _check_robot(scenario: Scenario, k: int, names: set[str]) -> None:
    robot, n_joints = scenario.robots[k], scenario.n_joints
    if not robot.name:
        _fail(f"robots[{k}].name", "missing key (a name for the robot)")
    if robot.name in names:
        _fail(f"robots[{k}].name", f"'{robot.name}' is used twice")
    if len(robot.q0) != n_joints:
        _fail(f"robots[{k}].q0", f"has {len(robot.q0)} angles, robot 1 has {n_joints}"
              " (every robot needs the same number of joints)")
    if robot.v0 is not None and len(robot.v0) != n_joints:
        _fail(f"robots[{k}].v0", f"must have {n_joints} numbers")
    if robot.model is not None and not _is_file(model_path(scenario, k)):
        _fail(f"robots[{k}].model", f"no such model file {_show(robot.model)}"
              f" (paths are relative to the scenario file)")


def _check_gains(gains: Gains, n_robots: int, n_joints: int) -> None:
    for key, symbol in (("kp", "Kp"), ("kd", "Kd"), ("lam", "Λ")):
        path = f"gains.{_yaml_key(key)}"
        value = getattr(gains, key)
        rows = len(value)
        widths = {len(row) for row in value}
        if rows == 1 and widths == {1}:
            pass
        elif rows != n_robots:
            _fail(path, f"has {rows} entries, expected one number, {n_robots} numbers"
                  f" (one per robot) or {n_robots} lists of {n_joints}")
        elif widths not in ({1}, {n_joints}):
            _fail(path, f"each robot's list must have {n_joints} numbers (one per joint)")
        if np.any(gain_matrix(value, n_robots, n_joints) <= 0):
            _fail(path, f"{symbol} must be positive")


def _check_matrix(path: str, value, n: int) -> np.ndarray:
    if len(value) != n or any(len(row) != n for row in value):
        _fail(path, f"must be a {n}×{n} matrix (one row and column per robot)")
    return np.asarray(value, dtype=float)


def _check_weights(path: str, value, n: int) -> np.ndarray:
    m = _check_matrix(path, value, n)
    if np.any(m < 0):
        _fail(path, "weights must be non-negative")
    if np.any(np.diag(m) != 0):
        _fail(path, "the diagonal must be zero (no robot is linked to itself)")
    return m


def _check_network(network: NetworkConfig, n_robots: int) -> None:
    """Weights ≥ 0 with a zero diagonal; an asymmetric K or β (a directed
    graph: K_ij > 0, robot i listens to robot j) needs a spanning tree, a
    robot whose messages reach every robot (a disconnected undirected graph
    only warns, `Network.warn_if_disconnected`)."""
    K = _check_weights("network.weights", network.weights, n_robots)
    beta = K if network.beta is None else _check_weights("network.beta", network.beta, n_robots)
    if np.array_equal(K, K.T) and np.array_equal(beta, beta.T):
        return
    roots = _root_groups((K + beta) > 0)
    if len(roots) > 1:
        groups = "; ".join("{" + ", ".join(f"robot{i + 1}" for i in g) + "}" for g in roots)
        path = "network.weights" if network.beta is None else "network.weights, network.beta"
        _fail(path, f"the directed graph has no spanning tree (no robot's messages reach every"
              f" robot): the groups {groups} listen to no robot outside themselves, so they"
              " cannot synchronise")


def _root_groups(listens: np.ndarray) -> list[list[int]]:
    """The strongly connected groups of robots that listen to no robot
    outside the group (`listens[i, j]`: robot i receives from robot j); the
    graph has a spanning tree exactly when there is one such group."""
    import scipy.sparse.csgraph

    _, label = scipy.sparse.csgraph.connected_components(listens, directed=True, connection="strong")
    receiver, sender = np.nonzero(listens)
    fed = set(label[receiver[label[receiver] != label[sender]]].tolist())
    return sorted((np.flatnonzero(label == g).tolist() for g in set(label.tolist()) - fed), key=min)


def _check_communication(comm: Communication, n_robots: int) -> None:
    if comm.period <= 0:
        _fail("communication.period", f"must be positive, got {comm.period}")
    if comm.model not in tuple(DelayModel):
        _fail("communication.model", f"unknown delay model {_show(comm.model)}"
              f" (use one of: {_choices(DelayModel)})")
    if comm.delay < 0:
        _fail("communication.delay", f"must be non-negative, got {comm.delay}")
    if not is_multiple(comm.delay, comm.period):
        _fail("communication.delay", f"{comm.delay} s is not a whole number of"
              f" communication periods h = {comm.period} s")
    if comm.link_delays is not None:
        _check_link_delays(comm, n_robots)
    _check_loss(comm, n_robots)
    _check_jitter(comm.jitter)
    if not 0 <= comm.seed < 2**63:
        _fail("communication.seed", f"must be a whole number in [0, 2^63), got {comm.seed}")


def _check_probability(path: str, value: float) -> None:
    if not 0 <= value <= 1:
        _fail(path, f"must be a probability in [0, 1], got {value}")


def _check_loss(comm: Communication, n_robots: int) -> None:
    if comm.loss_model not in tuple(LossModel):
        _fail("communication.loss_model", f"unknown loss model {_show(comm.loss_model)}"
              f" (use one of: {_choices(LossModel)})")
    burst = comm.loss_model == LossModel.GILBERT_ELLIOTT
    if burst and comm.gilbert_elliott is None:
        _fail("communication.gilbert_elliott", "missing key (loss_model gilbert_elliott needs"
              " good_to_bad, bad_to_good, loss_good, loss_bad)")
    if not burst and comm.gilbert_elliott is not None:
        _fail("communication.gilbert_elliott", "is only read with loss_model: gilbert_elliott"
              f" (loss_model is {comm.loss_model})")
    if burst and comm.loss is not None:
        _fail("communication.loss", "loss_model gilbert_elliott draws the losses from"
              " communication.gilbert_elliott: leave out communication.loss")
    if comm.loss is not None:
        loss = np.asarray(comm.loss, dtype=float) if len(comm.loss) == 1 and len(comm.loss[0]) == 1 \
            else _check_matrix("communication.loss", comm.loss, n_robots)
        for i, j in np.argwhere(~((loss >= 0) & (loss <= 1)))[:1]:
            where = "communication.loss" if loss.shape == (1, 1) else f"communication.loss[{i}][{j}]"
            _check_probability(where, loss[i, j])
    if burst:
        chain = comm.gilbert_elliott
        for key in ("good_to_bad", "bad_to_good", "loss_good", "loss_bad"):
            _check_probability(f"communication.gilbert_elliott.{key}", getattr(chain, key))
        if chain.good_to_bad + chain.bad_to_good == 0:
            _fail("communication.gilbert_elliott", "good_to_bad and bad_to_good are both 0:"
                  " the chain never changes state (give one of them > 0)")


def _check_jitter(jitter: list[float] | None) -> None:
    if jitter is None:
        return
    p = np.asarray(jitter, dtype=float)
    if len(p) == 0 or len(p) > MAX_JITTER_PERIODS + 1:
        _fail("communication.jitter", f"needs 1 to {MAX_JITTER_PERIODS + 1} probabilities"
              " (of 0, 1, ... extra periods)")
    if np.any(p < 0) or abs(p.sum() - 1) > 1e-9:
        _fail("communication.jitter", f"the probabilities of 0, 1, ... extra periods must be"
              f" ≥ 0 and sum to 1 (they sum to {p.sum():g})")


def _check_link_delays(comm: Communication, n_robots: int) -> None:
    d = _check_matrix("communication.link_delays", comm.link_delays, n_robots)
    for i, j in np.argwhere(d < 0)[:1]:
        _fail(f"communication.link_delays[{i}][{j}]", f"must be non-negative, got {d[i, j]}")
    for i, j in np.argwhere(~is_multiple(d, comm.period))[:1]:
        _fail(f"communication.link_delays[{i}][{j}]", f"{d[i, j]} s is not a whole"
              f" number of communication periods h = {comm.period} s")


def schedule_path(scenario: Scenario) -> Path | None:
    """The replayed `communication.schedule` file, resolved against the
    scenario's folder (None: drawn from the seed)."""
    schedule = scenario.communication.schedule
    return None if schedule is None else Path(scenario.base_dir) / schedule


def _check_schedule_file(scenario: Scenario) -> None:
    path = schedule_path(scenario)
    if path is not None and not _is_file(path):
        _fail("communication.schedule", f"no such schedule file {_show(scenario.communication.schedule)}"
              " (paths are relative to the scenario file)")


def _check_trajectory(trajectory: Trajectory, n_joints: int) -> None:
    for key in ("amplitude", "frequency", "phase", "offset"):
        if len(getattr(trajectory, key)) not in (1, n_joints):
            _fail(f"trajectory.{key}", f"must be one number or {n_joints} numbers (one per joint)")


def _check_simulation(sim: Simulation) -> None:
    if sim.duration <= 0:
        _fail("simulation.duration", f"must be positive, got {sim.duration}")
    if sim.log_period <= 0:
        _fail("simulation.log_period", f"must be positive, got {sim.log_period}")
    if sim.log_period >= sim.duration:
        _fail("simulation.log_period", f"{sim.log_period:g} s is not shorter than"
              f" simulation.duration = {sim.duration:g} s (a run needs samples after t = 0)")
    if sim.controller not in tuple(ControllerKind):
        _fail("simulation.controller", f"unknown controller {_show(sim.controller)}"
              f" (use one of: {_choices(ControllerKind)})")
    if sim.engine not in tuple(Engine):
        _fail("simulation.engine", f"unknown engine {_show(sim.engine)}"
              f" (use one of: {_choices(Engine)})")
    _check_integrator(sim.integrator)


def _check_integrator(integ: Integrator) -> None:
    if integ.scheme in UNUSABLE_SCHEMES:
        _fail("simulation.integrator.scheme", f"{integ.scheme} cannot be used here:"
              f" {UNUSABLE_SCHEMES[integ.scheme]}")
    if integ.scheme not in INTEGRATORS:
        _fail("simulation.integrator.scheme", f"unknown scheme {_show(integ.scheme)}"
              f" (use one of: {_choices(INTEGRATORS)})")
    if integ.accuracy <= 0:
        _fail("simulation.integrator.accuracy", "must be positive")
    if integ.max_step <= 0:
        _fail("simulation.integrator.max_step", "must be positive")


def _check_controller_model(model: ControllerModel) -> None:
    if model.mass_scale <= 0:
        _fail("controller_model.mass_scale", "must be positive")


def _warn_unlinked(scenario: Scenario, key: str, value: np.ndarray) -> None:
    """A per-link `communication.<key>` entry (row sender, column receiver)
    set where no link is."""
    network = scenario.network
    listens = np.asarray(network.weights, float) > 0
    if network.beta is not None:
        listens |= np.asarray(network.beta, float) > 0
    unit = " s" if key == "link_delays" else ""
    for i, j in np.argwhere((value != 0) & ~listens.T)[:1]:
        why = ("it is on the diagonal" if i == j else f"robots {i + 1} and {j + 1} are not linked"
               if not listens[i, j] else f"robot {j + 1} does not listen to robot {i + 1}")
        _warn(scenario, f"communication.{key}[{i}][{j}]", f"{value[i, j]:g}{unit} is ignored: {why}")


def _warn_timing(scenario: Scenario) -> None:
    """Warnings for a valid scenario: delays and periods past the end of the
    run, `link_delays` entries where no link is, a duration off the log grid."""
    comm, sim = scenario.communication, scenario.simulation
    delays = np.asarray(comm.link_delays if comm.link_delays is not None else comm.delay, float)
    if np.max(delays) > sim.duration:
        path = "communication.link_delays" if comm.link_delays is not None else "communication.delay"
        _warn(scenario, path, f"a delay of {np.max(delays):g} s is longer than the run"
              f" (simulation.duration = {sim.duration:g} s): that message never arrives")
    if comm.period > sim.duration:
        _warn(scenario, "communication.period", f"{comm.period:g} s is longer than the run"
              f" (simulation.duration = {sim.duration:g} s): no message is sent after t = 0")
    for key in ("link_delays", "loss"):
        value = getattr(comm, key)
        if value is not None and len(value) == scenario.n_robots:
            _warn_unlinked(scenario, key, np.asarray(value, float))
    if not is_multiple(sim.duration, sim.log_period):
        last = math.floor(sim.duration / sim.log_period + 1e-9) * sim.log_period
        _warn(scenario, "simulation.duration", f"{sim.duration:g} s is not a whole number of"
              f" log periods ({sim.log_period:g} s): the last sample is at {last:g} s")
