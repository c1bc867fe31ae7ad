"""The scenario schema: the dataclasses of a scenario file, the `StrEnum`s
of its choices, and the arrays derived from a loaded `Scenario`.

Key paths are fixed because other tools address them
(`--set communication.delay=0.5`).  Gains (`gains.kp`, `gains.kd`,
`gains.lambda`) accept one number (all robots and joints), a list of N numbers
(per robot) or N lists of n numbers (per robot and joint); the loaded
`Scenario` holds them as given, `gain_matrix()` turns them into (N, n) arrays.

The choices (`communication.model`, `communication.loss_model`,
`simulation.controller`, `simulation.engine`) are the `StrEnum`s
`DelayModel`, `LossModel`, `ControllerKind` and `Engine`; a `Scenario` holds
the plain strings of the file (a member compares equal to its string:
`scenario.communication.model == DelayModel.PAPER`).
`simulation.integrator.scheme` is one of Drake's `GetIntegrationSchemes()`
except the ones in `UNUSABLE_SCHEMES` (refused with the reason).
"""

import dataclasses
import enum
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import GetIntegrationSchemes, SimulatorConfig


class DelayModel(enum.StrEnum):
    """`communication.model`: which own state a robot compares with a
    neighbour's delayed message (docs/specification.md)."""

    PAPER = "paper"    # its own message as delayed as the neighbour's (28)-(29)
    LOCAL = "local"    # its current state


class LossModel(enum.StrEnum):
    """`communication.loss_model`: independent losses with the probability
    `communication.loss`, or the two-state burst chain of
    `communication.gilbert_elliott` (docs/specification.md: lost and late messages)."""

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


MAX_JITTER_PERIODS = 10_000


# Hints of the keys a file must give (`required` metadata; `yaml_fields`).
_GAIN_HINT = "a number, N numbers or N lists of n numbers"
CHAIN_HINT = ("loss_model gilbert_elliott needs good_to_bad and bad_to_good"
               " (loss_good 0 and loss_bad 1 unless given)")


def choices(choices) -> str:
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
    """Diagonal gains of (7).  The YAML key of `lam` is `lambda` (Λ, 1/s;
    `lambda` is a Python keyword): the field's `key` metadata, read by
    `yaml_fields`, the one place that maps file keys to fields."""

    kp: list[list[float]] = field(default_factory=list, metadata={"required": _GAIN_HINT})
    kd: list[list[float]] = field(default_factory=list, metadata={"required": _GAIN_HINT})
    lam: list[list[float]] = field(default_factory=lambda: [[2.0]], metadata={"key": "lambda"})


@dataclass
class NetworkConfig:
    """Coupling weights K (N×N, symmetric, zero diagonal, ≥ 0) and β of (5)
    (defaults to K)."""

    weights: list[list[float]] = field(default_factory=list, metadata={
        "required": "the N×N coupling matrix K (K_ij > 0: robot i listens to robot j)"})
    beta: list[list[float]] | None = None


@dataclass
class GilbertElliott:
    """The two-state burst loss chain, per link and message: good -> bad
    with probability `good_to_bad`, bad -> good with `bad_to_good`; a
    message is lost with `loss_good` in the good state, `loss_bad` in the
    bad one (the chain starts in its stationary distribution).  A file gives
    `good_to_bad` and `bad_to_good` (an empty block is refused as an absent
    one is: no default chain ever changes state)."""

    good_to_bad: float = field(default=0.0, metadata={"required": CHAIN_HINT})
    bad_to_good: float = field(default=1.0, metadata={"required": CHAIN_HINT})
    loss_good: float = 0.0
    loss_bad: float = 1.0


@dataclass
class Communication:
    """Delays in seconds.  `link_delays[i][j]` (0-based rows and columns) is
    the delay of link `i+1 -> j+1` (robot i+1's message to robot j+1) and
    overrides `delay` for that link.

    Lost and late messages (docs/specification.md): `loss` the probability that a message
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
    robots: list[RobotConfig] = field(default_factory=list, metadata={
        "required": "a list of robots, each with name and q0"})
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


def yaml_fields(schema) -> dict[str, tuple[str, typing.Any]]:
    """The file's keys of a schema dataclass: YAML key -> (field name, type),
    in field order; a field's `key` metadata renames it (`lam` -> `lambda`),
    `yaml: False` leaves it out (`Scenario.base_dir`, `Scenario.source`)."""
    hints = typing.get_type_hints(schema)
    return {f.metadata.get("key", f.name): (f.name, hints[f.name])
            for f in dataclasses.fields(schema) if f.metadata.get("yaml", True)}


def field_types(schema) -> dict[str, typing.Any]:
    """YAML key -> type of a schema dataclass's file keys."""
    return {key: schema_type for key, (_, schema_type) in yaml_fields(schema).items()}


def yaml_key(schema, name: str) -> str:
    """The YAML key of field `name` of a schema dataclass."""
    return next(key for key, (field_name, _) in yaml_fields(schema).items() if field_name == name)


def optional_of(schema):
    """`X` for a schema type `X | None`, else None."""
    if typing.get_origin(schema) in (typing.Union, types.UnionType):
        return [a for a in typing.get_args(schema) if a is not type(None)][0]
    return None


def is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def as_number(value):
    """YAML 1.1 reads `1e-4` (no dot) as text: accept such text as a number."""
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def is_finite(value) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:           # an int past the float range
        return False


def show(value, limit: int = 60) -> str:
    """`repr(value)`, cut to `limit` characters (one line)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _known_paths(schema, prefix="") -> list[str]:
    paths = []
    for key, sub in field_types(schema).items():
        sub = optional_of(sub) or sub
        path = f"{prefix}{key}"
        if dataclasses.is_dataclass(sub):
            paths += _known_paths(sub, f"{path}.")
        else:
            paths.append(path)
    return paths


def known_paths() -> list[str]:
    """Every settable key path, e.g. `communication.delay`."""
    return _known_paths(Scenario)


def simulator_config(integrator: Integrator) -> SimulatorConfig:
    """Drake's `SimulatorConfig` of `simulation.integrator` (the one mapping
    of its keys onto Drake's names; nothing published per time step)."""
    return SimulatorConfig(
        integration_scheme=integrator.scheme, max_step_size=integrator.max_step,
        accuracy=integrator.accuracy, use_error_control=integrator.error_control,
        publish_every_time_step=False)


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


def schedule_path(scenario: Scenario) -> Path | None:
    """The replayed `communication.schedule` file, resolved against the
    scenario's folder (None: drawn from the seed)."""
    schedule = scenario.communication.schedule
    return None if schedule is None else Path(scenario.base_dir) / schedule
