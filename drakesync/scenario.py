"""Scenario files: the dataclasses, loading with `yaml_load_typed`, validation.

A scenario is read once, at the door: `load_scenario(path, overrides=...)`
checks every field against the schema below (naming the file and the key path
of anything wrong), then loads it with `pydrake.common.yaml.yaml_load_typed`,
then checks the values (shapes N and n, signs, symmetry, delays that are whole
multiples of the communication period).  Anything wrong raises
`ScenarioError` with a one-line message; nothing past this module has to
doubt a `Scenario`.

Key paths are fixed because other tools address them
(`--set communication.delay=0.5`).  Gains (`gains.kp`, `gains.kd`,
`gains.lambda`) accept one number (all robots and joints), a list of N numbers
(per robot) or N lists of n numbers (per robot and joint); the loaded
`Scenario` holds them as given, `gain_matrix()` turns them into (N, n) arrays.
"""


import copy
import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_dump, yaml_load, yaml_load_typed

from drakesync.errors import ScenarioError

DELAY_MODELS = ("paper", "local")
CONTROLLERS = ("python", "compiled")
ENGINES = ("diagram", "exact", "native")
INTEGRATORS = (
    "runge_kutta2",
    "runge_kutta3",
    "runge_kutta5",
    "radau3",
    "implicit_euler",
    "semi_explicit_euler",
    "bogacki_shampine3",
    "velocity_implicit_euler",
)

# The schema stores every gain as a nested list; `_GAIN_KEYS` are normalised
# on the way in (one number -> [[x]], N numbers -> [[x1], ..., [xN]]).
_GAIN_KEYS = ("kp", "kd", "lambda")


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
class Communication:
    """Delays in seconds.  `link_delays[i][j]` (0-based rows and columns) is
    the delay of link `i+1 -> j+1` (robot i+1's message to robot j+1) and
    overrides `delay` for that link."""

    delay: float = 0.0
    period: float = 0.01
    model: str = "paper"
    link_delays: list[list[float]] | None = None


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
    controller: str = "compiled"
    engine: str = "diagram"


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
    "network.weights": "the N×N symmetric coupling matrix K",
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


def _conform(value, schema, path: str):
    """Checks raw YAML data against a schema type, raising ScenarioError with
    the key path of the first mismatch; returns the data with numbers written
    as text (`1e-4`) turned into numbers."""
    where = path or "the file"
    origin = typing.get_origin(schema)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(schema) if a is not type(None)]
        if value is None:
            return None
        return _conform(value, options[0], path)
    if dataclasses.is_dataclass(schema):
        if not isinstance(value, dict):
            raise ScenarioError(f"{where}: expected a mapping of keys, got {value!r}")
        known = _field_types(schema)
        for key in value:
            if key not in known:
                raise ScenarioError(
                    f"{path + '.' if path else ''}{key}: unknown key"
                    f" (known here: {', '.join(known)})"
                )
        return {key: _conform(item, known[key], f"{path + '.' if path else ''}{key}")
                for key, item in value.items()}
    if origin is list:
        (item_schema,) = typing.get_args(schema)
        if not isinstance(value, list):
            raise ScenarioError(f"{where}: expected a list, got {value!r}")
        return [_conform(item, item_schema, f"{path}[{k}]") for k, item in enumerate(value)]
    if schema is float:
        value = _as_number(value)
        if not _is_number(value):
            raise ScenarioError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ScenarioError(f"{where}: must be finite, got {value!r}")
        return value
    if schema is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{where}: expected true or false, got {value!r}")
        return value
    if schema is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{where}: expected text, got {value!r}")
        return value
    raise AssertionError(f"schema type {schema} at {path} is not handled")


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
        f" numbers, got {value!r}"
    )


def _normalise(raw: dict) -> dict:
    """Brings the raw YAML data to the schema's shapes (see module doc)."""
    raw = copy.deepcopy(raw)
    gains = raw.get("gains")
    if isinstance(gains, dict):
        for key in _GAIN_KEYS:
            if key in gains:
                gains[key] = _normalise_gain(gains[key], f"gains.{key}")
    trajectory = raw.get("trajectory")
    if isinstance(trajectory, dict):
        for key, value in trajectory.items():
            if _is_number(_as_number(value)):
                trajectory[key] = [_as_number(value)]
    return raw


def _get_path(raw: dict, path: str):
    node = raw
    for part in path.split("."):
        if not isinstance(node, dict) or part not in node:
            raise KeyError(path)
        node = node[part]
    return node


def _known_paths(schema, prefix="") -> list[str]:
    paths = []
    for key, sub in _field_types(schema).items():
        origin = typing.get_origin(sub)
        if origin in (typing.Union, types.UnionType):
            sub = [a for a in typing.get_args(sub) if a is not type(None)][0]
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
    data.  Unknown paths raise ScenarioError."""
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
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return raw


def _build(schema, data):
    """An instance of `schema` from data that `_conform` has checked."""
    if dataclasses.is_dataclass(schema):
        types_ = {f.name: t for f, t in zip(dataclasses.fields(schema),
                                            typing.get_type_hints(schema).values())}
        return schema(**{name: _build(types_[name], data[_yaml_key(name)])
                         for name in types_ if _yaml_key(name) in data})
    origin = typing.get_origin(schema)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(schema) if a is not type(None)]
        return None if data is None else _build(options[0], data)
    if origin is list:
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
    `via_yaml` loads it with `yaml_load_typed` (as scenario files are)."""
    try:
        if not isinstance(raw, dict):
            raise ScenarioError("expected a mapping of keys at the top level")
        for path, hint in _REQUIRED.items():
            try:
                _get_path(raw, path)
            except KeyError:
                raise ScenarioError(f"{path}: missing key ({hint})") from None
        scenario = _typed(raw, via_yaml=via_yaml)
        if not scenario.name:
            scenario.name = Path(origin).stem
        scenario.base_dir = str(base_dir)
        validate(scenario)
    except ScenarioError as e:
        raise ScenarioError(f"{origin}: {e}") from None
    return scenario


def read_raw(path: str | Path) -> dict:
    """The raw YAML data of a scenario file (ScenarioError for a missing
    file or a YAML syntax error)."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: no such scenario file")
    try:
        raw = yaml_load(filename=str(path))
    except Exception as e:  # yaml-cpp / PyYAML syntax errors
        message = " ".join(str(e).split())
        raise ScenarioError(f"{path}: YAML syntax error: {message}") from None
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
    data["gains"]["lambda"] = data["gains"].pop("lam")
    return data


def with_overrides(scenario: Scenario, overrides: dict[str, typing.Any]) -> Scenario:
    """A validated copy of `scenario` with key paths overridden."""
    raw = apply_overrides(scenario_to_dict(scenario), overrides)
    return scenario_from_dict(raw, origin=scenario.name, base_dir=scenario.base_dir)


def gain_matrix(value: list[list[float]], n_robots: int, n_joints: int) -> np.ndarray:
    """A gain as an (N, n) array; `value` is a normalised gain (validated)."""
    return np.broadcast_to(np.asarray(value, dtype=float), (n_robots, n_joints)).copy()


def trajectory_vector(value: list[float], n_joints: int) -> np.ndarray:
    """A trajectory parameter as an (n,) array."""
    return np.broadcast_to(np.asarray(value, dtype=float), (n_joints,)).copy()


def model_path(scenario: Scenario, robot_index: int) -> Path | None:
    """The model file of a robot, resolved against the scenario's folder
    (None: the shipped arm)."""
    model = scenario.robots[robot_index].model
    return None if model is None else Path(scenario.base_dir) / model


def _fail(path: str, what: str):
    raise ScenarioError(f"{path}: {what}")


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
    if not np.array_equal(m, m.T):
        i, j = np.argwhere(m != m.T)[0]
        _fail(path, f"must be symmetric: [{i}][{j}] = {m[i, j]} but [{j}][{i}] = {m[j, i]}")
    return m


def is_multiple(value, period: float):
    """True where `value` (a number or an array) is a whole number of
    periods (to 1e-9 relative)."""
    value = np.asarray(value, dtype=float)
    return np.abs(np.round(value / period) * period - value) <= 1e-9 * np.maximum(1.0, np.abs(value))


def validate(scenario: Scenario) -> None:
    """Checks values: sizes, signs, symmetry, delays (ScenarioError)."""
    robots = scenario.robots
    if not robots:
        _fail("robots", "at least one robot is needed")
    n_robots = len(robots)
    n_joints = len(robots[0].q0)
    if n_joints == 0:
        _fail("robots[0].q0", "needs one initial angle per joint")
    names = set()
    for k, robot in enumerate(robots):
        if not robot.name:
            _fail(f"robots[{k}].name", "missing key (a name for the robot)")
        if robot.name in names:
            _fail(f"robots[{k}].name", f"'{robot.name}' is used twice")
        names.add(robot.name)
        if len(robot.q0) != n_joints:
            _fail(f"robots[{k}].q0", f"has {len(robot.q0)} angles, robot 1 has {n_joints}"
                  " (every robot needs the same number of joints)")
        if robot.v0 is not None and len(robot.v0) != n_joints:
            _fail(f"robots[{k}].v0", f"must have {n_joints} numbers")
        if robot.model is not None and not model_path(scenario, k).is_file():
            _fail(f"robots[{k}].model", f"no such model file '{robot.model}'"
                  f" (paths are relative to the scenario file)")
    for key in ("kp", "kd", "lam"):
        path = f"gains.{_yaml_key(key)}"
        value = getattr(scenario.gains, key)
        rows = len(value)
        widths = {len(row) for row in value}
        if rows == 1 and widths == {1}:
            pass
        elif rows != n_robots:
            _fail(path, f"has {rows} entries, expected one number, {n_robots} numbers"
                  f" (one per robot) or {n_robots} lists of {n_joints}")
        elif widths not in ({1}, {n_joints}):
            _fail(path, f"each robot's list must have {n_joints} numbers (one per joint)")
        m = gain_matrix(value, n_robots, n_joints)
        if key == "kp" and np.any(m <= 0):
            _fail(path, "Kp must be positive")
        if key in ("kd", "lam") and np.any(m <= 0):
            _fail(path, f"{'Kd' if key == 'kd' else 'Λ'} must be positive")
    _check_weights("network.weights", scenario.network.weights, n_robots)
    if scenario.network.beta is not None:
        _check_weights("network.beta", scenario.network.beta, n_robots)
    comm = scenario.communication
    if comm.period <= 0:
        _fail("communication.period", f"must be positive, got {comm.period}")
    if comm.model not in DELAY_MODELS:
        _fail("communication.model", f"unknown delay model '{comm.model}'"
              f" (use one of: {', '.join(DELAY_MODELS)})")
    if comm.delay < 0:
        _fail("communication.delay", f"must be non-negative, got {comm.delay}")
    if not is_multiple(comm.delay, comm.period):
        _fail("communication.delay", f"{comm.delay} s is not a whole number of"
              f" communication periods h = {comm.period} s")
    if comm.link_delays is not None:
        d = _check_matrix("communication.link_delays", comm.link_delays, n_robots)
        for i, j in np.argwhere(d < 0)[:1]:
            _fail(f"communication.link_delays[{i}][{j}]", f"must be non-negative, got {d[i, j]}")
        for i, j in np.argwhere(~is_multiple(d, comm.period))[:1]:
            _fail(f"communication.link_delays[{i}][{j}]", f"{d[i, j]} s is not a whole"
                  f" number of communication periods h = {comm.period} s")
    for key in ("amplitude", "frequency", "phase", "offset"):
        value = getattr(scenario.trajectory, key)
        if len(value) not in (1, n_joints):
            _fail(f"trajectory.{key}", f"must be one number or {n_joints} numbers (one per joint)")
    sim = scenario.simulation
    if sim.duration <= 0:
        _fail("simulation.duration", f"must be positive, got {sim.duration}")
    if sim.log_period <= 0:
        _fail("simulation.log_period", f"must be positive, got {sim.log_period}")
    if sim.controller not in CONTROLLERS:
        _fail("simulation.controller", f"unknown controller '{sim.controller}'"
              f" (use one of: {', '.join(CONTROLLERS)})")
    if sim.engine not in ENGINES:
        _fail("simulation.engine", f"unknown engine '{sim.engine}'"
              f" (use one of: {', '.join(ENGINES)})")
    integ = sim.integrator
    if integ.scheme not in INTEGRATORS:
        _fail("simulation.integrator.scheme", f"unknown scheme '{integ.scheme}'"
              f" (use one of: {', '.join(INTEGRATORS)})")
    if integ.accuracy <= 0:
        _fail("simulation.integrator.accuracy", "must be positive")
    if integ.max_step <= 0:
        _fail("simulation.integrator.max_step", "must be positive")
    if scenario.controller_model.mass_scale <= 0:
        _fail("controller_model.mass_scale", "must be positive")
