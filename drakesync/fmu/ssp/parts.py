"""The three FMU kinds of a composed network (`Unit`): their variables and
the C data (`unit_data.h`) that drakesync/fmu/ssp/c/ssp_fmi2.c compiles with.

A robot part is robot K's arm and controller (the native core of one
robot, core.c with DS_HELD_FROM_OUTSIDE); the network part holds every
link's delay line, loss and jitter and draws the arrival schedule in C
(drakesync/native/schedule.c); the torques part holds each robot's
external torque.  Robot K's message [q, e2] (its outputs `q[j]`, `e2[j]`,
stamped with `period`) and its `beta_digest` go to the network's inputs
`robotK.q[j]`, `robotK.e2[j]`, `robotK.period`, `robotK.beta_digest`; the
network's deliveries `robotI.from_robotJ.*`, `robotI.own_robotJ.*`,
`robotI.own_oldest.e2[j]` and `held_until` go to robot I's inputs of the
same names without the `robotI.` prefix, the torques part's
`robotI.tau_ext[j]` to its `tau_ext[j]` (docs/specification.md:
communication and delays).  The graph's weights are parameters
(`network.weights_I_J` of robot I, `network.beta_I_J` of every robot and
the network: ssp_weights.inc); which robots are linked is the export's.
"""

from __future__ import annotations

import dataclasses
import enum
import struct
import warnings

import numpy as np

from drakesync.errors import ScenarioError
from drakesync.fmu.variables import link_delay_name, one_loss_and_jitter, pair_name
from drakesync.network import Link, Network, robot_name
from drakesync.plan import Plan
from drakesync.results import DIVERGENCE_RAD
from drakesync.scenario import DelayModel
from drakesync.trajectory import trajectory_parameters


class Kind(enum.IntEnum):
    """A variable's causality (the C enum of ssp_fmi2.c)."""

    PARAMETER = 0
    INPUT = 1
    OUTPUT = 2


class Unit(enum.IntEnum):
    """A part's kind (SSP_UNIT of ssp_glue.inc): its C text."""

    NETWORK = 0
    ROBOT = 1
    TORQUES = 2


TORQUES = "torques"             # the external torques' component


class Type(enum.IntEnum):
    """A variable's type (the C enum of ssp_fmi2.c)."""

    REAL = 0
    INTEGER = 1


@dataclasses.dataclass(frozen=True)
class Var:
    """One FMU variable: its value reference is its index in the table."""

    name: str
    kind: Kind
    type: Type = Type.REAL
    start: float = 0.0
    unit: str = ""
    description: str = ""


@dataclasses.dataclass(frozen=True)
class Part:
    """One FMU of the composition: its name (the SSD component's), its
    variables and its C data (`unit_data.h` without the token)."""

    name: str
    variables: tuple[Var, ...]
    data: str
    unit: Unit

    def index(self, name: str) -> int:
        return next(k for k, v in enumerate(self.variables) if v.name == name)


def joints(prefix: str, n: int) -> list[str]:
    """`prefix[1]` … `prefix[n]`: joint j counted from 1."""
    return [f"{prefix}[{j + 1}]" for j in range(n)]


def message_names(prefix: str, n: int) -> list[str]:
    """A message [q, e2]: `prefix.q[j]` then `prefix.e2[j]` (prefix may be
    empty)."""
    dot = f"{prefix}." if prefix else ""
    return joints(f"{dot}q", n) + joints(f"{dot}e2", n)


def delivery_names(link_senders: list[int], n: int) -> list[str]:
    """What the network delivers to one robot, in the order its robot part
    reads it: per incoming link the sender's message and the robot's own of
    the same send time, then its own e2 at the oldest held send time."""
    names = []
    for j in link_senders:
        names += message_names(f"from_{robot_name(j)}", n) + message_names(f"own_{robot_name(j)}", n)
    return names + joints("own_oldest.e2", n)


def _c_array(ctype: str, name: str, values) -> str:
    values = list(values) or [0]
    items = ", ".join(repr(float(x)) if ctype == "double" else str(int(x)) for x in values)
    return f"static const {ctype} {name}[] = {{{items}}};\n"


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def variable_rows(variables) -> str:
    """SSP_VARIABLES, the table ssp_fmi2.c reads."""
    rows = [f"    {{{_c_string(v.name)}, {int(v.kind)}, {int(v.type)}, {float(v.start)!r}}},"
            for v in variables]
    return (f"#define SSP_N_VARS {len(variables)}\n"
            "static const ssp_variable SSP_VARIABLES[SSP_N_VARS] = {\n" + "\n".join(rows) + "\n};\n")


def check_composable(plan: Plan) -> tuple[float, int]:
    """The scenario's one loss probability and jitter J; ScenarioError (one
    line) for what a composed network cannot carry, a warning for a link of
    0 periods (a master that exchanges after every step delivers it one
    period late: fmu/README.md)."""
    if plan.network.direct:
        raise ScenarioError(f"{plan.where}: communication.delay: every link has zero delay, which is"
                            " continuous wiring of the controllers; the parts of an SSP exchange messages"
                            " once per period: give the links at least one period (communication.delay"
                            " or link_delays)")
    zero = [f"{link.sender + 1}->{link.receiver + 1}" for link in plan.network.links if link.steps == 0]
    if zero:
        warnings.warn(f"{plan.where}: communication.link_delays: link {', '.join(zero)} has no delay (0"
                      " periods); fmpy.ssp, libcosim, ecos and fmucontainer exchange after every step and"
                      " deliver its messages one period late, so their run is not the monolithic one (a"
                      " robots-first sequential master's is: fmu/README.md, 'What happens at 0 and 1"
                      " period'); give it at least one period to compose the same network", stacklevel=2)
    try:
        return one_loss_and_jitter(plan)
    except ScenarioError as why:
        raise ScenarioError(f"{plan.where}: {why}") from None


def others(net: Network, a: int) -> list[int]:
    """The robots other than a, ascending: the columns of row a's weights."""
    return [b for b in range(net.n_robots) if b != a]


def weight_variables(net: Network, rows) -> list[Var]:
    """`network.weights_I_J` (K_IJ, eq. 7) of rows I, every J != I: the
    scenario's network.weights[I-1][J-1], row the receiver."""
    return [Var(pair_name("weights", a, b), Kind.PARAMETER, start=float(net.K[a, b]), unit="1/s",
                description=f"K_{a + 1}{b + 1}: robot {a + 1}'s weight of robot {b + 1}'s e2 (7); > 0 only"
                            " on a link of the export")
            for a in rows for b in others(net, a)]


def beta_variables(net: Network) -> list[Var]:
    """`network.beta_I_J` (β_IJ, eq. 5) of every ordered pair I != J: every
    part reads all of them (the initial messages, docs/specification.md:
    initial history), so each part's .ssv holds the same values."""
    return [Var(pair_name("beta", a, b), Kind.PARAMETER, start=float(net.beta[a, b]), unit="1/s",
                description=f"beta_{a + 1}{b + 1} of eq. (5), the same in every part; > 0 only on a link"
                            " of the export")
            for a in range(net.n_robots) for b in others(net, a)]


def graph_weights(plan: Plan, i: int, values) -> tuple[np.ndarray, np.ndarray]:
    """(K, β) (N, N) of robot i's parameter `values` (its variable table's
    order): its row of K and every β, the export's K elsewhere.
    ScenarioError (one line, as the C parts' `read_weights`) for a weight
    that is negative or not finite, or > 0 on a pair the export has no link
    for (the graph is the archive's structure)."""
    net = plan.network
    index = {v.name: k for k, v in enumerate(robot_part_variables(plan, i))}
    linked = np.zeros((net.n_robots, net.n_robots), dtype=bool)
    for link in net.links:
        linked[link.receiver, link.sender] = True
    K, beta = net.K.copy(), net.beta.copy()
    for matrix, dense, rows in (("weights", K, [i]), ("beta", beta, range(net.n_robots))):
        for a, b in [(row, b) for row in rows for b in others(net, row)]:
            name, x = pair_name(matrix, a, b), float(values[index[pair_name(matrix, a, b)]])
            if not (np.isfinite(x) and x >= 0.0):
                raise ScenarioError(f"parameters refused: {robot_name(i)}: {name} must be a non-negative"
                                    f" number, got {x:g}")
            if x != 0.0 and not linked[a, b]:
                raise ScenarioError(f"parameters refused: {robot_name(i)}: {name} = {x:g} needs the link"
                                    f" {robot_name(b)} -> {robot_name(a)}, which the exported network does"
                                    " not have (the graph is the archive's structure): export the scenario"
                                    " again with this weight")
            dense[a, b] = x
    return K, beta


def robot_part_variables(plan: Plan, i: int) -> list[Var]:
    """Robot i's variables, by value reference (either kind of robot FMU)."""
    part, net, n = plan.robot(i), plan.network, plan.network.n_joints
    senders = [link.sender for link in part.incoming]
    out = []
    for key, gain, unit in (("kp", part.kp, "1/s2"), ("kd", part.kd, "1/s"), ("lambda", part.lam, "1/s")):
        out += [Var(name, Kind.PARAMETER, start=float(g), unit=unit, description=f"{key} of eq. (7)")
                for name, g in zip(joints(key, n), gain)]
    out += weight_variables(net, [i]) + beta_variables(net)
    out += [Var(name, Kind.INPUT, unit="N.m", description="external torque") for name in joints("tau_ext", n)]
    out.append(Var("held_until", Kind.INPUT, Type.INTEGER,
                   description="the deliveries hold on (t_{K-1}, t_K], K this value"))
    out += [Var(name, Kind.INPUT, description="delivered message") for name in delivery_names(senders, n)]
    for signal, unit in (("q", "rad"), ("v", "rad/s"), ("tau", "N.m"), ("e2", "rad")):
        out += [Var(name, Kind.OUTPUT, unit=unit, description=f"{signal} of {part.name}")
                for name in joints(signal, n)]
    out.append(Var("period", Kind.OUTPUT, Type.INTEGER, description="k of the outputs' time t_k = k h"))
    out.append(Var("beta_digest", Kind.OUTPUT, Type.INTEGER,
                   description="digest of its network.beta_I_J, which the network compares with its own"))
    return out


def beta_digest(beta: list[float]) -> int:
    """ssp_weights.inc's beta_digest of the β parameters' values in their
    order: FNV-1a of their bytes (−0.0 as 0.0), in 1 .. 2^31 − 1."""
    h = 2166136261
    for byte in b"".join(struct.pack("=d", 0.0 if x == 0.0 else float(x)) for x in beta):
        h = ((h ^ byte) * 16777619) & 0xFFFFFFFF
    return (h & 0x7FFFFFFF) or 1


def initial_deliveries(plan: Plan, i: int) -> np.ndarray:
    """Robot i's deliveries before any message arrives: every link the
    initial messages (docs/specification.md: initial history)."""
    m0 = plan.network.initial_messages()
    n = plan.network.n_joints
    rows = [np.concatenate([m0[link.sender], m0[i]]) for link in plan.robot(i).incoming]
    return np.concatenate([*rows, m0[i][n:]])


def graph_data(plan: Plan, index: dict[str, int]) -> list[str]:
    """What both kinds of part read of the graph (ssp_weights.inc): the
    links (by receiver, then sender), every robot's q0 and where the β
    parameters start."""
    net = plan.network
    return [f"#define SSP_PERIOD {net.period!r}",
            f"#define NJ {net.n_joints}",
            f"#define SSP_N {net.n_robots}",
            f"#define SSP_L {len(net.links)}",
            f"#define SSP_INDEX_BETA {index[pair_name('beta', 0, 1)]}",
            _c_array("int", "SSP_SENDER", net.table.sender),
            _c_array("int", "SSP_RECEIVER", net.table.receiver),
            _c_array("double", "SSP_Q0", net.q0.ravel())]


def robot_part(plan: Plan, i: int, *, robot_model: np.ndarray, method: int, substeps: int) -> Part:
    """Robot i's part (0-based)."""
    net, part = plan.network, plan.robot(i)
    variables = robot_part_variables(plan, i)
    index = {v.name: k for k, v in enumerate(variables)}
    p = trajectory_parameters(plan.scenario)
    incoming: list[Link] = list(part.incoming)
    data = "\n".join([
        f"#define SSP_NAME {_c_string(part.name)}",
        f"#define SSP_UNIT {int(Unit.ROBOT)}",
        *graph_data(plan, index),
        f"#define RB_ROBOT {i}",
        f"#define RB_MODEL {int(robot_model[i])}",
        f"#define RB_SCALE {float(plan.scenario.controller_model.mass_scale)!r}",
        f"#define RB_LINKS {len(incoming)}",
        f"#define RB_LOCAL {int(net.model == DelayModel.LOCAL)}",
        f"#define RB_METHOD {method}",
        f"#define RB_SUBSTEPS {substeps}",
        f"#define RB_DIVERGENCE {float(DIVERGENCE_RAD)!r}",
        f"#define RB_INDEX_KP {index['kp[1]']}",
        f"#define RB_INDEX_KD {index['kd[1]']}",
        f"#define RB_INDEX_LAM {index['lambda[1]']}",
        f"#define RB_INDEX_WEIGHT {index[pair_name('weights', i, others(net, i)[0])]}",
        f"#define RB_INDEX_TAU_EXT {index['tau_ext[1]']}",
        f"#define RB_INDEX_HELD_UNTIL {index['held_until']}",
        f"#define RB_INDEX_DELIVERY {index['held_until'] + 1}",
        f"#define RB_DELIVERY_LEN {4 * net.n_joints * len(incoming) + net.n_joints}",
        f"#define RB_INDEX_OUT {index['q[1]']}",
        f"#define RB_INDEX_PERIOD {index['period']}",
        f"#define RB_INDEX_DIGEST {index['beta_digest']}",
        variable_rows(variables),
        _c_array("int", "RB_SENDER", [k.sender for k in incoming]),
        _c_array("double", "RB_TRAJ", np.concatenate([p[key] for key in ("offset", "amplitude", "frequency",
                                                                          "phase")])),
        _c_array("double", "RB_Q0", part.q0), _c_array("double", "RB_V0", part.v0),
    ])
    return Part(name=part.name, variables=tuple(variables), data=data, unit=Unit.ROBOT)


def _network_variables(plan: Plan, loss: float, jitter: int) -> list[Var]:
    net, n = plan.network, plan.network.n_joints
    comm = plan.scenario.communication
    out = [Var(link_delay_name(k.sender, k.receiver), Kind.PARAMETER, start=k.delay, unit="s",
               description=f"delay of {k.name}, a whole number of periods") for k in net.links]
    out += [Var("communication.loss", Kind.PARAMETER, start=loss, description="loss probability, every link"),
            Var("communication.jitter", Kind.PARAMETER, Type.INTEGER, start=jitter,
                description="J: extra delay 0 .. J periods, equally likely"),
            Var("communication.seed", Kind.PARAMETER, Type.INTEGER, start=int(comm.seed),
                description="the realisation of losses and jitter"), *beta_variables(net)]
    for i in range(net.n_robots):
        out += [Var(f"{robot_name(i)}.{name}", Kind.INPUT, description="message sent")
                for name in message_names("", n)]
    out += [Var(f"{robot_name(i)}.period", Kind.INPUT, Type.INTEGER, description="its send period")
            for i in range(net.n_robots)]
    out += [Var(f"{robot_name(i)}.beta_digest", Kind.INPUT, Type.INTEGER,
                description="its beta_digest (0: not checked)") for i in range(net.n_robots)]
    out.append(Var("held_until", Kind.OUTPUT, Type.INTEGER,
                   description="the deliveries hold on (t_{K-1}, t_K], K this value"))
    by_receiver = {i: [k.sender for k in net.incoming(i)] for i in range(net.n_robots)}
    link_rows = [f"{robot_name(i)}.{name}" for i, senders in by_receiver.items()
                 for name in delivery_names(senders, n)[:-n]]
    oldest = [f"{robot_name(i)}.{name}" for i in range(net.n_robots) for name in joints("own_oldest.e2", n)]
    out += [Var(name, Kind.OUTPUT, description="delivered message") for name in link_rows + oldest]
    return out


def network_part(plan: Plan) -> Part:
    """The network's part."""
    loss, jitter = check_composable(plan)
    net, table = plan.network, plan.network.table
    variables = _network_variables(plan, loss, jitter)
    index = {v.name: k for k, v in enumerate(variables)}
    first_link = net.links[0]
    data = "\n".join([
        '#define SSP_NAME "network"',
        f"#define SSP_UNIT {int(Unit.NETWORK)}",
        *graph_data(plan, index),
        f"#define NW_N {net.n_robots}",
        f"#define NW_L {len(net.links)}",
        f"#define NW_DURATION {float(plan.grid.duration)!r}",
        f"#define NW_INDEX_DELAY {index[link_delay_name(first_link.sender, first_link.receiver)]}",
        f"#define NW_INDEX_LOSS {index['communication.loss']}",
        f"#define NW_INDEX_JITTER {index['communication.jitter']}",
        f"#define NW_INDEX_SEED {index['communication.seed']}",
        f"#define NW_INDEX_IN {index['robot1.q[1]']}",
        f"#define NW_INDEX_PERIOD {index['robot1.period']}",
        f"#define NW_INDEX_DIGEST {index['robot1.beta_digest']}",
        f"#define NW_INDEX_HELD_UNTIL {index['held_until']}",
        f"#define NW_INDEX_OUT {index['held_until'] + 1}",
        f"#define NW_SENDER_LIST {', '.join(str(int(s)) for s in table.sender)}",
        f"#define NW_RECEIVER_LIST {', '.join(str(int(r)) for r in table.receiver)}",
        variable_rows(variables),
    ])
    return Part(name="network", variables=tuple(variables), data=data, unit=Unit.NETWORK)


def torques_part(plan: Plan) -> Part:
    """The external torques' part: parameters `robotK.torque[j]` (N.m, 0),
    held on its outputs `robotK.tau_ext[j]`, which go to robot K's
    `tau_ext[j]` (ssp_torques.inc)."""
    net, n = plan.network, plan.network.n_joints
    robots = [robot_name(i) for i in range(net.n_robots)]
    variables = [Var(f"{r}.{name}", Kind.PARAMETER, unit="N.m", description=f"{r}'s external torque, held")
                 for r in robots for name in joints("torque", n)]
    variables += [Var(f"{r}.{name}", Kind.OUTPUT, unit="N.m", description=f"to {r}'s input {name}")
                  for r in robots for name in joints("tau_ext", n)]
    data = "\n".join([
        f"#define SSP_NAME {_c_string(TORQUES)}",
        f"#define SSP_UNIT {int(Unit.TORQUES)}",
        f"#define SSP_PERIOD {net.period!r}",
        f"#define TQ_N {net.n_robots * n}",
        "#define TQ_INDEX_TORQUE 0",
        f"#define TQ_INDEX_OUT {net.n_robots * n}",
        variable_rows(variables),
    ])
    return Part(name=TORQUES, variables=tuple(variables), data=data, unit=Unit.TORQUES)
