"""The FMU's variable table and its spec: one definition for every FMU of a
scenario (the Diagram FMU here; the native FMU shares it).

The *spec* (`spec_for`, written at export as `drakesync_fmu.json` in the
FMU's resources, read back with `load_spec`) holds what the table needs:
robot names, n, which gains are per joint, the start values.  The table
(`variable_table(spec)`) lists every FMI variable in value-reference order
with its kind (parameter, input, output), type, start value, unit and
description; the FMI-version details (causality enums, variable classes)
stay in the slaves.

Units (SI, `UNITS` gives each one's base-unit exponents for the
`UnitDefinitions`): angles rad, velocities rad/s, accelerations rad/s2,
torques N.m, the delays s; Λ, Kd, the coupling weights K_ij and β_ij 1/s;
Kp 1/s2 (eqs. (4)-(7): v̇_des = q̈_d − Kp e − Kd ė − ..., with e in rad);
e2 of eq. (5) is rad/s (β_ij (q_i − q_j), integrated into z2 beside rad).
The loss probability is dimensionless (unit "1"); the Integer parameters
(the jitter J in whole periods, the seed) have no unit.

The scenario's shape decides some names: a scenario with
`communication.link_delays` has one delay per directed link
(`communication.link_delays_I_J`, robot I's message to robot J) instead of
`communication.delay`; a directed graph (an asymmetric `network.weights` or
`network.beta`) one weight per ordered pair (`network.weights_I_J` = K_IJ,
robot I listens to robot J) instead of one per unordered pair.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from drakesync.diagram import SignalLayout
from drakesync.errors import ScenarioError
from drakesync.network import (
    DESIRED_SIGNALS,
    joint_signal_name,
    leader_signal_names,
    robot_name,
    robot_signal_names,
)
from drakesync.plan import Plan, as_plan
from drakesync.scenario import (
    MAX_JITTER_PERIODS,
    LossModel,
    Scenario,
    gain_matrix,
    is_directed,
    jitter_probabilities,
    loss_matrix,
)

SPEC_FILE = "drakesync_fmu.json"
# Bumped whenever the spec or the variable names change: an FMU runs only
# with the drakesync that has its format (it carries its own copy).
SPEC_FORMAT = 5

PARAMETER, INPUT, OUTPUT = "parameter", "input", "output"
REAL, STRING, BOOLEAN, INTEGER = "real", "string", "boolean", "integer"
# The FMI 3 Diagram FMU's hidden variable that drakesync's binary sets to the
# master's stop time (pythonfmu3 drops it); not in the model description.
STOP_TIME_CHANNEL = "drakesync.stop_time"
# The FMI 2 Diagram FMU's hidden variable from which drakesync's binary reads
# the time of the state the outputs show (fmi2LastSuccessfulTime); FMI 3
# reads its independent variable `time`.  Not in the model description.
TIME_CHANNEL = "drakesync.time"
INT32_MAX = 2**31 - 1      # the integer parameters are FMI 2 Integer / FMI 3 Int32
# How far (s) a lossy or jittery link's arrival schedule is drawn where the
# master gives no stop time (libcosim, ecospy): the FMU's own parameter,
# no scenario key; its start value is the bundled duration.
HORIZON = "communication.horizon"

# unit -> SI base-unit exponents {kg, m, s, rad} (FMI's BaseUnit attributes).
UNITS: dict[str, dict[str, int]] = {
    "1": {},                      # dimensionless: the loss probability
    "s": {"s": 1},
    "1/s": {"s": -1},
    "1/s2": {"s": -2},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
}
# The unit of each element of the `signals` vector (SignalLayout.PER_ROBOT, then q_d).
SIGNAL_UNITS = {"q": "rad", "v": "rad/s", "e2": "rad/s", "tau": "N.m", "q_d": "rad"}
DESIRED_UNITS = dict(zip(DESIRED_SIGNALS, ("rad", "rad/s", "rad/s2")))
ERROR_OUTPUTS = ("tracking_error", "sync_error")


@dataclasses.dataclass(frozen=True)
class Variable:
    """One FMI variable: same name, kind, start and unit in FMI 2 and FMI 3."""

    name: str
    kind: str            # PARAMETER, INPUT or OUTPUT
    type: str            # REAL, STRING, BOOLEAN or INTEGER
    start: Any
    description: str
    unit: str | None = None
    min: float | None = None     # the loader's range, where FMI's inclusive bounds can say it
    max: float | None = None


@dataclasses.dataclass(frozen=True)
class FmuSpec:
    """What an FMU of a scenario is made of (`spec_for`), written at export
    as SPEC_FILE in the Diagram FMU's resources (`to_json`, `load_spec`).

    robots: the robots' names; per_joint[gain]: (N,) whether robot i's Kp
    (Kd) differs per joint (`robotK.kp[j]`) or not (`robotK.kp`); directed:
    one weight per ordered pair; links: the [sender, receiver] pairs with
    a delay parameter each (scenarios with `communication.link_delays`, the
    file's (N, N) delays s in link_delays), else None; period, duration,
    tolerance: h (s), the bundled run's length (s), the integrator's
    accuracy; versions: what the host must run; start: every parameter's
    start value by variable name.
    """

    format: int
    robots: list[str]
    n_joints: int
    per_joint: dict[str, list[bool]]
    has_beta: bool
    directed: bool
    links: list[list[int]] | None
    link_delays: list[list[float]] | None
    scenario_name: str
    scenario_file: str
    model_identifier: str
    module_name: str
    period: float
    duration: float
    tolerance: float
    versions: dict[str, str]
    start: dict[str, Any]

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=1) + "\n"


def load_spec(resources: str | Path) -> FmuSpec:
    """The spec that `spec_for` wrote into the FMU's resources."""
    data = json.loads((Path(resources) / SPEC_FILE).read_text())
    if data.get("format") != SPEC_FORMAT:
        raise ScenarioError(
            f"this FMU was exported by another drakesync (spec format {data.get('format')},"
            f" this drakesync reads {SPEC_FORMAT}): export it again with drakesync export-fmu")
    return FmuSpec(**data)


def model_identifier(name: str) -> str:
    """The FMU's modelIdentifier (a C identifier) of a scenario name."""
    ident = re.sub(r"\W", "_", name) or "network"
    return ident if not ident[0].isdigit() else f"n_{ident}"


def pair_name(matrix: str, a: int, b: int) -> str:
    """`network.weights_1_2`: K_12 (= K_21 where the spec is not directed;
    robots a, b 0-based in, 1-based out).  Not `weights[1,2]`: a comma in a
    name breaks the CSV files of masters such as ecos."""
    return f"network.{matrix}_{a + 1}_{b + 1}"


def link_delay_name(sender: int, receiver: int) -> str:
    """`communication.link_delays_1_2`: the delay of robot 1's message to
    robot 2, `link_delays[0][1]` of the scenario (0-based in, 1-based out)."""
    return f"communication.link_delays_{sender + 1}_{receiver + 1}"


def gain_names(spec: FmuSpec, key: str) -> list[tuple[str, int, int | None]]:
    """(variable name, robot, joint or None) for gain `key` of every robot:
    `robotK.kp` where the robot's gain is the same on every joint, else
    `robotK.kp[j]` per joint (j from 1)."""
    names = []
    for i, robot in enumerate(spec.robots):
        if spec.per_joint[key][i]:
            names += [(joint_signal_name(robot, key, j), i, j) for j in range(spec.n_joints)]
        else:
            names.append((f"{robot}.{key}", i, None))
    return names


def pairs(spec: FmuSpec, matrix: str) -> list[tuple[str, int, int]]:
    """(name, a, b) of every parameter of `matrix` ("weights" or "beta"):
    each pair a < b (K_ab = K_ba), or each ordered pair a != b where the
    spec is directed; none for beta without `network.beta`."""
    n_robots = len(spec.robots)
    if matrix == "beta" and not spec.has_beta:
        return []
    return [(pair_name(matrix, a, b), a, b) for a in range(n_robots) for b in range(n_robots)
            if b > a or (spec.directed and b != a)]


def link_delays(spec: FmuSpec) -> list[tuple[str, int, int]]:
    """(name, sender, receiver) of every per-link delay parameter (none
    without `communication.link_delays`), by sender, then receiver."""
    return [(link_delay_name(s, r), s, r) for s, r in spec.links or []]


def variable_paths(spec: FmuSpec, message: str) -> str:
    """The scenario loader's message with the key paths that stand for a
    parameter written as its name: `communication.link_delays[i][j]` as
    that link's variable (where it has one), `communication.loss[0][0]` (the
    loader's path of the one probability) as `communication.loss`."""
    names = {(s, r): name for name, s, r in link_delays(spec)}

    def variable(match: re.Match) -> str:
        return names.get((int(match[1]), int(match[2])), match[0])
    message = message.replace("communication.loss[0][0]", "communication.loss")
    return re.sub(r"communication\.link_delays\[(\d+)\]\[(\d+)\]", variable, message)


def output_names(spec: FmuSpec) -> list[str]:
    """The outputs in the order the runtime serves them: the Diagram's
    `signals` vector (`SignalLayout`), then the two errors."""
    return SignalLayout(len(spec.robots), spec.n_joints).names() + list(ERROR_OUTPUTS)


def _delays(spec: FmuSpec) -> list[Variable]:
    """communication.delay, or one delay per link (`link_delays`)."""
    h, s = spec.period, spec.start
    if spec.links is None:
        return [Variable("communication.delay", PARAMETER, REAL, s["communication.delay"],
                         f"delay tau on every link; a whole multiple of h = {h} s", "s", min=0.0)]
    return [Variable(name, PARAMETER, REAL, s[name],
                     f"delay of robot {a + 1}'s message to robot {b + 1} (link_delays[{a}][{b}]);"
                     f" a whole multiple of h = {h} s", "s", min=0.0) for name, a, b in link_delays(spec)]


def _weights(spec: FmuSpec) -> list[Variable]:
    s, table = spec.start, []
    for matrix, symbol, what in (("weights", "K", "coupling weight"), ("beta", "beta", "weight of eq. (5)")):
        for name, a, b in pairs(spec, matrix):
            shape = (f"(directed: robot {a + 1} listens to robot {b + 1}, >= 0)" if spec.directed
                     else f"= {symbol}_{b + 1}{a + 1} (symmetric, >= 0)")
            table.append(Variable(name, PARAMETER, REAL, s[name],
                                  f"{what} {symbol}_{a + 1}{b + 1} {shape}", "1/s", min=0.0))
    return table


def _parameters(spec: FmuSpec) -> list[Variable]:
    s = spec.start
    robots = spec.robots
    table = [
        *_delays(spec),
        Variable("communication.model", PARAMETER, STRING, s["communication.model"],
                 "delay model: 'paper' (eqs. 28-29 literally) or 'local'"),
        Variable("communication.loss", PARAMETER, REAL, s["communication.loss"],
                 "probability that a message is lost, every link (0 <= p <= 1, independent losses)",
                 "1", min=0.0, max=1.0),
        Variable("communication.jitter", PARAMETER, INTEGER, s["communication.jitter"],
                 "jitter J: each message's extra delay, whole periods h drawn uniformly from 0 ... J",
                 min=0, max=MAX_JITTER_PERIODS),
        Variable("communication.seed", PARAMETER, INTEGER, s["communication.seed"],
                 "the realisation of losses and jitter (draws keyed by seed and link)", min=0, max=INT32_MAX),
        Variable(HORIZON, PARAMETER, REAL, spec.duration,
                 "how far the arrival schedule of lossy/jittery links is drawn when the master gives"
                 " no stop time (the later of the two counts); a doStep past it is refused", "s", min=0.0),
        Variable("gains.lambda", PARAMETER, REAL, s["gains.lambda"],
                 "Lambda of eqs. (4)-(7), every robot and joint (> 0)", "1/s", min=0.0),
    ]
    for key, what, unit in (("kp", "Kp of eq. (7)", "1/s2"), ("kd", "Kd of eq. (7)", "1/s")):
        for name, i, j in gain_names(spec, key):
            joint = "" if j is None else f", joint {j + 1}"
            table.append(Variable(name, PARAMETER, REAL, s[name], f"{what}, {robots[i]}{joint} (> 0)", unit,
                                  min=0.0))
    table += _weights(spec)
    table.append(Variable("external_trajectory", PARAMETER, BOOLEAN, False,
                          "true: the desired trajectory comes from the inputs leader.q_d[j],"
                          " leader.qd_dot[j], leader.qd_ddot[j] instead of the scenario's sine"))
    return table


def variable_table(spec: FmuSpec) -> list[Variable]:
    """Every FMI variable of the FMU, in value-reference order."""
    return _parameters(spec) + _inputs(spec) + _outputs(spec)


def _inputs(spec: FmuSpec) -> list[Variable]:
    """Each robot's torques, then the leader's q_d, q̇_d, q̈_d (network.py's names)."""
    n, robots = spec.n_joints, spec.robots
    table = []
    for robot, names in zip(robots, robot_signal_names(len(robots), "tau_ext", n)):
        table += [Variable(name, INPUT, REAL, 0.0, f"external torque on joint {j + 1} of {robot}, added to"
                           " the actuation, held over each step", "N.m") for j, name in enumerate(names)]
    what = {"q_d": "angle", "qd_dot": "velocity", "qd_ddot": "acceleration"}
    for key, names in zip(DESIRED_SIGNALS, leader_signal_names(n)):
        table += [Variable(name, INPUT, REAL, 0.0, f"external desired {what[key]} of joint {j + 1} (used"
                           " when external_trajectory is true)", DESIRED_UNITS[key])
                  for j, name in enumerate(names)]
    return table


def _outputs(spec: FmuSpec) -> list[Variable]:
    """The Diagram's `signals` in `SignalLayout` order (per robot q, v, e2,
    tau; then q_d), then the two errors."""
    n, robots = spec.n_joints, spec.robots
    what = {"q": "angle", "v": "velocity", "tau": "controller torque tau of eq. (7)",
            "e2": "synchronisation error e2 of eq. (5)/(28)"}
    table = [Variable(joint_signal_name(robot, key, j), OUTPUT, REAL, 0.0,
                      f"{what[key]}, joint {j + 1} of {robot}", SIGNAL_UNITS[key])
             for robot in robots for key in SignalLayout.PER_ROBOT for j in range(n)]
    table += [Variable(joint_signal_name(None, DESIRED_SIGNALS[0], j), OUTPUT, REAL, 0.0,
                       f"desired angle of joint {j + 1} in force", "rad") for j in range(n)]
    table.append(Variable("tracking_error", OUTPUT, REAL, 0.0,
                          "max over robots and joints of |q_i - q_d|", "rad"))
    table.append(Variable("sync_error", OUTPUT, REAL, 0.0,
                          "max over pairs and joints of |q_i - q_j|", "rad"))
    return table


def overrides_from_values(spec: FmuSpec, values: dict[str, Any]) -> dict[str, Any]:
    """The scenario key-path overrides that the parameter values make."""
    n_robots, n = len(spec.robots), spec.n_joints
    overrides: dict[str, Any] = {
        "communication.model": str(values["communication.model"]),
        "communication.loss": float(values["communication.loss"]),
        "communication.jitter": int(values["communication.jitter"]),   # J: J + 1 equal probabilities
        "communication.seed": int(values["communication.seed"]),
        "gains.lambda": float(values["gains.lambda"]),
    }
    if spec.links is None:
        overrides["communication.delay"] = float(values["communication.delay"])
    else:
        matrix = [list(row) for row in spec.link_delays]     # the file's, where no link is
        for name, a, b in link_delays(spec):
            matrix[a][b] = float(values[name])
        overrides["communication.link_delays"] = matrix
    for key in ("kp", "kd"):
        matrix = [[0.0] * n for _ in range(n_robots)]
        for name, i, j in gain_names(spec, key):
            for jj in (range(n) if j is None else [j]):
                matrix[i][jj] = float(values[name])
        overrides[f"gains.{key}"] = matrix
    for key in ("weights", "beta"):
        found = pairs(spec, key)
        if not found:
            continue
        matrix = [[0.0] * n_robots for _ in range(n_robots)]
        for name, a, b in found:
            matrix[a][b] = float(values[name])
            if not spec.directed:
                matrix[b][a] = matrix[a][b]
        overrides[f"network.{key}"] = matrix
    return overrides


def one_loss_and_jitter(run: Plan | Scenario) -> tuple[float, int]:
    """The scenario's loss probability and jitter J as the FMU's single
    parameters; ScenarioError (one line) where they are not one number."""
    plan = as_plan(run)
    scenario, comm = plan.scenario, plan.scenario.communication
    if comm.schedule is not None:
        raise ScenarioError("communication.schedule: the FMU draws its arrival schedule from"
                            " communication.seed (one loss probability and one J parameter), it"
                            " cannot replay a file; export the scenario without communication.schedule")
    if comm.loss_model == LossModel.GILBERT_ELLIOTT:
        raise ScenarioError("communication.loss_model: gilbert_elliott is not in the FMU, which has"
                            " one loss probability parameter (communication.loss, independent losses);"
                            " export it with loss_model: bernoulli and one communication.loss")
    links = plan.network.links
    loss = loss_matrix(comm, scenario.n_robots)[[k.sender for k in links], [k.receiver for k in links]]
    if np.any(loss != loss[:1]):
        raise ScenarioError("communication.loss: the FMU has one loss probability parameter for every"
                            " link (communication.loss); export a scenario whose loss is one number")
    p = jitter_probabilities(comm)
    if np.any(np.abs(p - 1.0 / len(p)) > 1e-12):
        raise ScenarioError("communication.jitter: the FMU has one J parameter (communication.jitter:"
                            " 0 ... J extra periods, equally likely); export a scenario whose jitter"
                            " is a whole number J")
    if comm.seed > INT32_MAX:
        raise ScenarioError(f"communication.seed: the FMU's seed parameter is a 32-bit integer;"
                            f" export a scenario whose seed is at most {INT32_MAX}")
    return float(loss[0]) if loss.size else 0.0, len(p) - 1


def spec_for(run: Plan | Scenario, *, scenario_file: str, model_identifier: str, module_name: str,
             versions: dict[str, str]) -> FmuSpec:
    """The spec of a plan's FMU (a Scenario is prepared; written at export).
    versions: what the host must run (`python`: "3.11", `drake`,
    `drakesync`)."""
    plan = as_plan(run)
    scenario = plan.scenario
    n_robots, n = scenario.n_robots, scenario.n_joints
    lam = gain_matrix(scenario.gains.lam, n_robots, n)
    if not np.all(lam == lam.flat[0]):
        raise ScenarioError("gains.lambda: the FMU has one Lambda parameter (gains.lambda);"
                            " export a scenario whose Lambda is one number")
    comm = scenario.communication
    loss, jitter = one_loss_and_jitter(plan)
    gains = {key: gain_matrix(value, n_robots, n) for key, value in (("kp", scenario.gains.kp),
                                                                     ("kd", scenario.gains.kd))}
    per_link = comm.link_delays is not None
    links = sorted([k.sender, k.receiver] for k in plan.network.links) if per_link else None
    spec = FmuSpec(
        format=SPEC_FORMAT, robots=[robot_name(i) for i in range(n_robots)], n_joints=n,
        per_joint={key: [bool(np.any(row != row[0])) for row in m] for key, m in gains.items()},
        has_beta=scenario.network.beta is not None,
        directed=is_directed(scenario.network.weights, scenario.network.beta), links=links,
        link_delays=np.asarray(comm.link_delays, float).tolist() if per_link else None,
        scenario_name=scenario.name, scenario_file=scenario_file, model_identifier=model_identifier,
        module_name=module_name, period=float(comm.period), duration=float(scenario.simulation.duration),
        tolerance=float(scenario.simulation.integrator.accuracy), versions=versions,
        start={"communication.model": str(comm.model), "communication.loss": loss,
               "communication.jitter": jitter, "communication.seed": int(comm.seed),
               "gains.lambda": float(lam.flat[0])})
    if not per_link:
        spec.start["communication.delay"] = float(comm.delay)
    for name, a, b in link_delays(spec):
        spec.start[name] = spec.link_delays[a][b]
    for key, m in gains.items():
        for name, i, j in gain_names(spec, key):
            spec.start[name] = float(m[i, 0 if j is None else j])
    for key in ("weights", "beta"):
        for name, a, b in pairs(spec, key):
            spec.start[name] = float(np.asarray(getattr(scenario.network, key), float)[a, b])
    return spec
