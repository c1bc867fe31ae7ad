"""The one Diagram of a scenario: `build_network(plan) -> NetworkDiagram`.

For every robot i (shown for robot 1 with a neighbour 2):

    trajectory ──q_d, qd_dot, qd_ddot──────────────────────┐
                                                            ▼
    robot1.plant ──state──▶ robot1.controller ──vdot_desired──▶ robot1.inverse_dynamics
         ▲                   │   ▲      ▲                              │
         └─── actuation ─────┼───┼──────┼──── generalized_force ───────┘
                             │   │      └── link 2->1 ◀── robot2.controller.message
                   message ──┘   └── robot1.own_history (paper model)

Every directed link is a `DiscreteTimeDelay` named `link j->i` with
round(τ/h) steps, filled with the initial messages, or, where the link is
lossy or jittery, a `NetworkLink` that follows the scenario's arrival
schedule (`drakesync.schedule`); when every delay is zero and no link is
scheduled the controllers are wired directly (q and e2 ports, no sampling).  Each
plant's `applied_generalized_force` is exported as `robotK.tau_ext`
(external torque, N·m); `set_initial_conditions` puts q0, v0 and the initial
delay-line contents into a context.
"""

from __future__ import annotations

import dataclasses
import itertools
import re

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, System
from pydrake.systems.primitives import DiscreteTimeDelay, LogVectorOutput, Multiplexer, VectorLogSink

from drakesync import arm
from drakesync.controller import SyncController
from drakesync.network import (
    DESIRED_SIGNALS,
    SIGNALS_PORT,
    Network,
    joint_signal_name,
    link_name,
    own_history_name,
    robot_name,
    system_name,
)
from drakesync.network_link import NetworkLink
from drakesync.plan import Plan, as_plan
from drakesync.results import SIGNALS
from drakesync.scenario import ControllerKind, DelayModel, Scenario
from drakesync.schedule import Schedule, ring_depth
from drakesync.trajectory import add_trajectory_source


@dataclasses.dataclass
class DelayLine:
    """A `DiscreteTimeDelay` carrying robot `sender`'s message `steps`
    periods late, or a `NetworkLink` carrying it as the schedule says."""

    system: DiscreteTimeDelay | NetworkLink
    sender: int
    steps: int

    def fill(self, root_context: Context, message: np.ndarray) -> None:
        """Every slot of the line holds `message` (sent before t = 0)."""
        context = self.system.GetMyMutableContextFromRoot(root_context)
        if isinstance(self.system, NetworkLink):
            self.system.fill(context, message)
        else:
            context.SetDiscreteState(np.tile(message, self.steps + 1))


@dataclasses.dataclass
class NetworkDiagram:
    """The built Diagram and handles to its parts, by robot (0-based)."""

    plan: Plan
    scenario: Scenario
    network: Network
    diagram: Diagram
    plants: list[MultibodyPlant]
    controllers: list[System]      # SyncController or CompiledSyncController
    inverse_dynamics: list[InverseDynamics]
    delays: dict[str, DelayLine]      # by system name
    schedule: Schedule | None         # the arrival schedule (None: no link scheduled)
    # One sink of the `SignalLayout` vector behind the Multiplexer
    # `signals`; None with logging=False.
    log: VectorLogSink | None

    def set_initial_conditions(self, root_context: Context) -> None:
        """q0, v0 into each plant; every delay line filled with the messages
        sent before t = 0; integral states z1 = z2 = 0."""
        net = self.network
        messages = net.initial_messages()
        for i, plant in enumerate(self.plants):
            plant_context = plant.GetMyMutableContextFromRoot(root_context)
            plant.SetPositions(plant_context, net.q0[i])
            plant.SetVelocities(plant_context, net.v0[i])
            controller_context = self.controllers[i].GetMyMutableContextFromRoot(root_context)
            controller_context.SetContinuousState(np.zeros(2 * net.n_joints))
        for line in self.delays.values():
            line.fill(root_context, messages[line.sender])

    @property
    def layout(self) -> SignalLayout:
        return SignalLayout(self.network.n_robots, self.network.n_joints)

    def fix_unconnected_inputs(self, root_context: Context) -> None:
        """Zero external torques on every `robotK.tau_ext` port."""
        for i in range(self.network.n_robots):
            port = self.diagram.GetInputPort(system_name(i, "tau_ext"))
            if not port.HasValue(root_context):
                port.FixValue(root_context, np.zeros(self.network.n_joints))


@dataclasses.dataclass(frozen=True)
class SignalLayout:
    """The one definition of the logged and exported `signals` vector.

    Per robot, in robot order, [q (n, rad), v (n, rad/s), e2 (n, rad),
    tau (n, N·m)]; then q_d (n, rad): size 4nN + n.  `simulate` reads the log
    sink's samples with `split`, the FMU its outputs with `names`.
    """

    n_robots: int
    n_joints: int
    PER_ROBOT = SIGNALS

    @property
    def size(self) -> int:
        return (len(self.PER_ROBOT) * self.n_robots + 1) * self.n_joints

    def names(self) -> list[str]:
        """Element names, `robot1.q[1]` ... `q_d[n]` (1-based joints)."""
        n = self.n_joints
        names = [joint_signal_name(robot_name(i), signal, j) for i in range(self.n_robots)
                 for signal in self.PER_ROBOT for j in range(n)]
        return names + [joint_signal_name(None, DESIRED_SIGNALS[0], j) for j in range(n)]

    def split(self, data: np.ndarray) -> dict[str, np.ndarray]:
        """Samples (T, size) -> q, v, e2, tau (T, N, n) and q_d (T, n)."""
        N, n = self.n_robots, self.n_joints
        per_robot = data[:, : len(self.PER_ROBOT) * n * N].reshape(len(data), N, len(self.PER_ROBOT), n)
        arrays = {signal: per_robot[:, :, k, :] for k, signal in enumerate(self.PER_ROBOT)}
        arrays[DESIRED_SIGNALS[0]] = data[:, len(self.PER_ROBOT) * n * N:]
        return arrays


# System ids in Drake's Graphviz text: `digraph _61`, `cluster61diagram`,
# `clusters61in`, node `s6` (ids count every System made in the process).
_GRAPHVIZ_ID = re.compile(r"(?<![A-Za-z0-9_])(digraph _|clusters|cluster|s)(\d+)")


def graphviz_text(net: NetworkDiagram, *, max_depth: int) -> str:
    """The Diagram's Graphviz text with its system ids renumbered in order
    of appearance and each run of edges sorted (Drake emits them in memory
    order), so that the same scenario always gives the same file."""
    text = net.diagram.GetGraphvizString(max_depth=max_depth)
    ids: dict[str, str] = {}

    def renumber(match: re.Match) -> str:
        return match.group(1) + ids.setdefault(match.group(2), str(len(ids) + 1))

    lines = _GRAPHVIZ_ID.sub(renumber, text).split("\n")
    out: list[str] = []
    for is_edge, group in itertools.groupby(lines, key=lambda line: " -> " in line):
        run = list(group)
        out += sorted(run) if is_edge else run
    return "\n".join(out)


def build_network(
    run: Plan | Scenario,
    *,
    log_period: float | None = None,
    logging: bool = True,
    external_trajectory: bool = False,
    signals: bool = False,
) -> NetworkDiagram:
    """Builds the Diagram of a plan (a Scenario is prepared first).

    log_period: seconds between logged samples (default
      `simulation.log_period`); `logging=False` adds no log sinks.
    external_trajectory: exports input ports `q_d`, `qd_dot`, `qd_ddot`
      instead of adding the sine source (a leader from outside drives it).
    signals: exports output port `signals` (the `SignalLayout` vector), so
      that a caller reads every signal with one `Eval` (the FMU does, once
      per step).
    """
    plan = as_plan(run)
    scenario, network, schedule = plan.scenario, plan.network, plan.schedule
    builder = DiagramBuilder()
    desired = add_desired(builder, scenario=scenario, external=external_trajectory)
    robots = [add_robot(builder, plan=plan, i=i, desired=desired) for i in range(network.n_robots)]
    delays = _add_links(builder, network=network, schedule=schedule,
                        controllers=[r.controller for r in robots])
    log = None
    if logging or signals:
        mux = _add_signals(builder, robots=robots, desired=desired, n=network.n_joints)
        if signals:
            builder.ExportOutput(mux.get_output_port(), SIGNALS_PORT)
        if logging:
            period = scenario.simulation.log_period if log_period is None else log_period
            log = LogVectorOutput(mux.get_output_port(), builder, period)
            log.set_name("log")
    _export_robot_outputs(builder, robots)
    diagram = builder.Build()
    diagram.set_name(scenario.name or "network")
    return NetworkDiagram(
        plan=plan, scenario=scenario, network=network, diagram=diagram,
        plants=[r.plant for r in robots], controllers=[r.controller for r in robots],
        inverse_dynamics=[r.inverse_dynamics for r in robots], delays=delays,
        schedule=schedule, log=log)


@dataclasses.dataclass
class RobotSystems:
    """One robot's systems in the builder."""

    plant: MultibodyPlant
    controller: System
    inverse_dynamics: InverseDynamics


def add_desired(builder: DiagramBuilder, *, scenario: Scenario, external: bool):
    """The q_d, q̇_d, q̈_d output ports of the sine source, or None where the
    Diagram exports them as inputs (`external`)."""
    if external:
        return None
    source = add_trajectory_source(builder, scenario=scenario)
    return [source.GetOutputPort(name) for name in DESIRED_SIGNALS]


def add_robot(builder: DiagramBuilder, *, plan: Plan, i: int, desired) -> RobotSystems:
    """robotK.plant, robotK.controller and robotK.inverse_dynamics, wired;
    the plant's applied force exported as `robotK.tau_ext`.  The inverse
    dynamics uses the plan's controller model of the arm (shared by the
    robots of one model file; the plan keeps it alive)."""
    plant = arm.add_arm(builder, scenario=plan.scenario, robot_index=i)
    model = plan.arm_of(i)
    controller = builder.AddNamedSystem(
        system_name(i, "controller"), make_controller(plan=plan, robot_index=i))
    inv = builder.AddNamedSystem(
        system_name(i, "inverse_dynamics"), InverseDynamics(model.plant, plant_context=model.context))
    builder.Connect(plant.get_state_output_port(), controller.get_state_input_port())
    builder.Connect(plant.get_state_output_port(), inv.get_input_port_estimated_state())
    builder.Connect(controller.get_vdot_desired_output_port(), inv.get_input_port_desired_acceleration())
    builder.Connect(inv.get_output_port_generalized_force(), plant.get_actuation_input_port())
    builder.ExportInput(plant.get_applied_generalized_force_input_port(), system_name(i, "tau_ext"))
    for name, port, source in zip(DESIRED_SIGNALS, controller.get_desired_input_ports(),
                                  desired or [None] * len(DESIRED_SIGNALS)):
        if source is not None:
            builder.Connect(source, port)
        elif i == 0:
            builder.ExportInput(port, name)
        else:
            builder.ConnectInput(name, port)
    return RobotSystems(plant, controller, inv)


def _add_delay(builder: DiagramBuilder, name: str, *, source, sink, steps: int, n: int,
               period: float, sender: int, held: np.ndarray | None = None) -> DelayLine:
    """A `DiscreteTimeDelay` of `steps` periods, or a `NetworkLink` that
    follows `held` (the held send periods, `drakesync.schedule`)."""
    if held is None:
        system = DiscreteTimeDelay(update_sec=period, delay_time_steps=steps, vector_size=2 * n)
    else:
        system = NetworkLink(held=held, period=period, size=2 * n, depth=ring_depth(held))
    delay = builder.AddNamedSystem(name, system)
    builder.Connect(source, delay.get_input_port())
    builder.Connect(delay.get_output_port(), sink)
    return DelayLine(delay, sender, steps)


def _add_links(builder: DiagramBuilder, *, network: Network, schedule: Schedule | None,
               controllers: list) -> dict[str, DelayLine]:
    """Every directed link: direct wires when τ = 0 everywhere, else a
    `link j->i` line (a `NetworkLink` where the link is scheduled), and
    (paper model) the own-history lines."""
    n, h = network.n_joints, network.period
    delays = {}
    for i, controller in enumerate(controllers):
        for k, link in enumerate(network.incoming(i)):
            sender = controllers[link.sender]
            ports = controller.get_neighbor_input_ports(k)
            if network.direct:
                builder.Connect(sender.get_q_output_port(), ports[0])
                builder.Connect(sender.get_e2_output_port(), ports[1])
                continue
            name = link_name(link.sender, i)
            delays[name] = _add_delay(builder, name, source=sender.get_message_output_port(),
                                      sink=ports[0], steps=link.steps, n=n, period=h,
                                      sender=link.sender,
                                      held=schedule.column((link,)) if link.scheduled else None)
        if not network.direct and network.model == DelayModel.PAPER:
            lines = network.own_history(i)
            for line in lines:                                            # (28), (29)
                name = own_history_name(i, line.key, only=len(lines) == 1)
                delays[name] = _add_delay(builder, name, source=controller.get_message_output_port(),
                                          sink=controller.get_own_history_input_port(line.key),
                                          steps=line.steps, n=n, period=h, sender=i,
                                          held=schedule.column(line.follows) if line.follows else None)
    return delays


def _add_signals(builder: DiagramBuilder, *, robots: list[RobotSystems], desired, n: int) -> Multiplexer:
    """The `signals` Multiplexer, in `SignalLayout` order.  One Multiplexer
    (and one sink): a sink per signal costs a publish event and a context
    per robot and signal."""
    logged = []
    for r in robots:
        logged += [r.plant.get_state_output_port(), r.controller.get_e2_output_port(),
                   r.inverse_dynamics.get_output_port_generalized_force()]
    mux = builder.AddNamedSystem(SIGNALS_PORT, Multiplexer([port.size() for port in logged] + [n]))
    for k, port in enumerate(logged):
        builder.Connect(port, mux.get_input_port(k))
    if desired is None:
        builder.ConnectInput(DESIRED_SIGNALS[0], mux.get_input_port(len(logged)))
    else:
        builder.Connect(desired[0], mux.get_input_port(len(logged)))
    return mux


def _export_robot_outputs(builder: DiagramBuilder, robots: list[RobotSystems]) -> None:
    """robotK.state, robotK.e2 and robotK.tau as Diagram outputs."""
    for i, r in enumerate(robots):
        builder.ExportOutput(r.plant.get_state_output_port(), system_name(i, "state"))
        builder.ExportOutput(r.controller.get_e2_output_port(), system_name(i, "e2"))
        builder.ExportOutput(r.inverse_dynamics.get_output_port_generalized_force(), system_name(i, "tau"))


def make_controller(*, plan: Plan, robot_index: int):
    """The controller system that `simulation.controller` names."""
    if plan.scenario.simulation.controller == ControllerKind.COMPILED:
        from drakesync.controller_compiled import CompiledSyncController
        return CompiledSyncController(network=plan.network, robot_index=robot_index)
    return SyncController(network=plan.network, robot_index=robot_index)
