"""The one Diagram of a scenario: `build_network(scenario) -> NetworkDiagram`.

For every robot i (shown for robot 1 with a neighbour 2):

    trajectory ──q_d, qd_dot, qd_ddot──────────────────────┐
                                                            ▼
    robot1.plant ──state──▶ robot1.controller ──vdot_desired──▶ robot1.inverse_dynamics
         ▲                   │   ▲      ▲                              │
         └─── actuation ─────┼───┼──────┼──── generalized_force ───────┘
                             │   │      └── link 2->1 ◀── robot2.controller.message
                   message ──┘   └── robot1.own_history (paper model)

Every directed link is a `DiscreteTimeDelay` named `link j->i` with
round(τ/h) steps, filled with the initial messages; when every delay is zero
the controllers are wired directly (q and e2 ports, no sampling).  Each
plant's `applied_generalized_force` is exported as `robotK.tau_ext`
(external torque, N·m); `set_initial_conditions` puts q0, v0 and the initial
delay-line contents into a context.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.geometry import MeshcatVisualizer, SceneGraph
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, System
from pydrake.systems.primitives import DiscreteTimeDelay, LogVectorOutput, Multiplexer, VectorLogSink

from drakesync import arm
from drakesync.controller import SyncController
from drakesync.network import Network, link_name, own_history_name, system_name
from drakesync.scenario import Scenario
from drakesync.trajectory import add_trajectory_source


@dataclasses.dataclass
class DelayLine:
    """A `DiscreteTimeDelay` carrying robot `sender`'s message `steps`
    periods late."""

    system: DiscreteTimeDelay
    sender: int
    steps: int


@dataclasses.dataclass
class NetworkDiagram:
    """The built Diagram and handles to its parts, by robot (0-based)."""

    scenario: Scenario
    network: Network
    diagram: Diagram
    plants: list[MultibodyPlant]
    controllers: list[System]      # SyncController or CompiledSyncController
    inverse_dynamics: list[InverseDynamics]
    delays: dict[str, DelayLine]      # by system name
    # One sink of [q_1, v_1, e2_1, tau_1, ..., q_N, v_N, e2_N, tau_N, q_d]
    # (4n per robot, then n; rad, rad/s, rad, N·m, rad) behind the
    # Multiplexer `signals`; None with logging=False.
    log: VectorLogSink | None
    scene_graph: SceneGraph | None
    # Keeps the controllers' arm models alive as long as the Diagram.
    controller_models: list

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
            line.system.GetMyMutableContextFromRoot(root_context).SetDiscreteState(
                np.tile(messages[line.sender], line.steps + 1))

    def fix_unconnected_inputs(self, root_context: Context) -> None:
        """Zero external torques on every `robotK.tau_ext` port."""
        for i in range(self.network.n_robots):
            port = self.diagram.GetInputPort(system_name(i, "tau_ext"))
            if not port.HasValue(root_context):
                port.FixValue(root_context, np.zeros(self.network.n_joints))


def build_network(
    scenario: Scenario,
    *,
    log_period: float | None = None,
    logging: bool = True,
    scene_graph: bool = False,
    external_trajectory: bool = False,
    signals: bool = False,
    meshcat=None,
) -> NetworkDiagram:
    """Builds the scenario's Diagram.

    log_period: seconds between logged samples (default
      `simulation.log_period`); `logging=False` adds no log sinks.
    scene_graph: registers every plant with one SceneGraph (for Meshcat).
    meshcat: a `Meshcat`; adds a `MeshcatVisualizer` of that SceneGraph
      (implies scene_graph=True).
    external_trajectory: exports input ports `q_d`, `qd_dot`, `qd_ddot`
      instead of adding the sine source (a leader from outside drives it).
    signals: exports output port `signals`, the logged vector (see
      `NetworkDiagram.log`), so that a caller reads every signal with one
      `Eval` (the FMU does, once per step).
    """
    network = Network.from_scenario(scenario)
    n, h = network.n_joints, network.period
    builder = DiagramBuilder()
    sg = builder.AddSystem(SceneGraph()) if scene_graph or meshcat is not None else None

    if external_trajectory:
        desired_ports = None
    else:
        source = add_trajectory_source(builder, scenario=scenario)
        desired_ports = [source.GetOutputPort(name) for name in ("q_d", "qd_dot", "qd_ddot")]

    plants, controllers, inverse_dynamics, models = [], [], [], []
    for i in range(network.n_robots):
        plant = arm.add_arm(builder, scenario=scenario, robot_index=i, scene_graph=sg)
        model_plant, model_context = arm.make_controller_model(scenario=scenario, robot_index=i)
        controller = builder.AddNamedSystem(
            system_name(i, "controller"), make_controller(network=network, robot_index=i,
                                                          scenario=scenario))
        inv = builder.AddNamedSystem(
            system_name(i, "inverse_dynamics"),
            InverseDynamics(model_plant, plant_context=model_context))
        builder.Connect(plant.get_state_output_port(), controller.get_state_input_port())
        builder.Connect(plant.get_state_output_port(), inv.get_input_port_estimated_state())
        builder.Connect(controller.get_vdot_desired_output_port(),
                        inv.get_input_port_desired_acceleration())
        builder.Connect(inv.get_output_port_generalized_force(), plant.get_actuation_input_port())
        builder.ExportInput(plant.get_applied_generalized_force_input_port(),
                            system_name(i, "tau_ext"))
        for k, port in enumerate(controller.get_desired_input_ports()):
            if desired_ports is None:
                if i == 0:
                    builder.ExportInput(port, ("q_d", "qd_dot", "qd_ddot")[k])
                else:
                    builder.ConnectInput(("q_d", "qd_dot", "qd_ddot")[k], port)
            else:
                builder.Connect(desired_ports[k], port)
        plants.append(plant)
        controllers.append(controller)
        inverse_dynamics.append(inv)
        models.append((model_plant, model_context))

    delays = {}
    for i, controller in enumerate(controllers):
        for k, link in enumerate(network.incoming(i)):
            sender = controllers[link.sender]
            ports = controller.get_neighbor_input_ports(k)
            if network.direct:
                builder.Connect(sender.get_q_output_port(), ports[0])
                builder.Connect(sender.get_e2_output_port(), ports[1])
                continue
            delay = builder.AddNamedSystem(link_name(link.sender, i), DiscreteTimeDelay(
                update_sec=h, delay_time_steps=link.steps, vector_size=2 * n))
            builder.Connect(sender.get_message_output_port(), delay.get_input_port())
            builder.Connect(delay.get_output_port(), ports[0])
            delays[delay.get_name()] = DelayLine(delay, link.sender, link.steps)
        if not network.direct and network.model == "paper":
            own_steps = network.own_history_steps(i)
            for steps in own_steps:
                delay = builder.AddNamedSystem(
                    own_history_name(i, steps, only=len(own_steps) == 1),
                    DiscreteTimeDelay(update_sec=h, delay_time_steps=steps, vector_size=2 * n))
                builder.Connect(controller.get_message_output_port(), delay.get_input_port())
                builder.Connect(delay.get_output_port(),
                                controller.get_own_history_input_port(steps))
                delays[delay.get_name()] = DelayLine(delay, i, steps)

    log = None
    if logging or signals:
        # One Multiplexer (and one sink): a sink per signal costs a publish
        # event and a context per robot and signal.
        logged = []
        for i, plant in enumerate(plants):
            logged += [plant.get_state_output_port(), controllers[i].get_e2_output_port(),
                       inverse_dynamics[i].get_output_port_generalized_force()]
        sizes = [port.size() for port in logged] + [n]
        mux = builder.AddNamedSystem("signals", Multiplexer(sizes))
        for k, port in enumerate(logged):
            builder.Connect(port, mux.get_input_port(k))
        if desired_ports is None:
            builder.ConnectInput("q_d", mux.get_input_port(len(logged)))
        else:
            builder.Connect(desired_ports[0], mux.get_input_port(len(logged)))
        if signals:
            builder.ExportOutput(mux.get_output_port(), "signals")
        if logging:
            period = scenario.simulation.log_period if log_period is None else log_period
            log = LogVectorOutput(mux.get_output_port(), builder, period)
            log.set_name("log")

    for i in range(network.n_robots):
        builder.ExportOutput(plants[i].get_state_output_port(), system_name(i, "state"))
        builder.ExportOutput(controllers[i].get_e2_output_port(), system_name(i, "e2"))
        builder.ExportOutput(inverse_dynamics[i].get_output_port_generalized_force(),
                             system_name(i, "tau"))

    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(builder, sg, meshcat)
    diagram = builder.Build()
    diagram.set_name(scenario.name or "network")
    return NetworkDiagram(
        scenario=scenario, network=network, diagram=diagram, plants=plants,
        controllers=controllers, inverse_dynamics=inverse_dynamics, delays=delays,
        log=log, scene_graph=sg, controller_models=models)


def make_controller(*, network: Network, robot_index: int, scenario: Scenario):
    """The controller system that `simulation.controller` names."""
    if scenario.simulation.controller == "compiled":
        from drakesync.controller_compiled import CompiledSyncController
        return CompiledSyncController(network=network, robot_index=robot_index)
    return SyncController(network=network, robot_index=robot_index)
