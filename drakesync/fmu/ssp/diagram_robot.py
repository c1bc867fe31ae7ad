"""Robot K of a composed network as a Drake Diagram: its arm, controller
and inverse dynamics (the systems `drakesync.diagram.build_network` adds
for it), with the network's deliveries on the controller's message and
own-history input ports, held over each period as the delay lines hold
them (docs/specification.md).  `export_diagram_robot_fmu` wraps it in a
pythonfmu FMI 2 slave with the variables of the native robot part
(`parts.robot_part`), so either can take robot K's place in the SSP.

The FMU is built as the network's Diagram FMU of `export-fmu` is
(drakesync.fmu.export): drakesync bundled in its resources, the host
checks and thread-state pinning of `drakesync_fmu_host` (pybind11 crashes
on pythonfmu's per-call thread states on a master's worker threads,
pybind/pybind11#2888: libcosim), and drakesync's C wrapper around
pythonfmu's binary (an Error status for an error logged, libpython loaded
in a host without Python), so it runs in the hosts that FMU runs in.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
from pathlib import Path

import numpy as np

from drakesync.diagram import add_desired, add_robot
from drakesync.errors import ScenarioError
from drakesync.fmu.export import (
    HOST_MODULE,
    SCENARIO_FILE,
    build_pythonfmu,
    finish,
    slave_file,
    stage_package,
    stage_scenario,
    versions,
)
from drakesync.fmu.ssp import parts
from drakesync.fmu.ssp.parts import Type
from drakesync.fmu.variables import SPEC_FILE, TIME_CHANNEL, model_identifier
from drakesync.network import OLDEST, laplacian, robot_name, system_name
from drakesync.plan import Plan, prepare
from drakesync.scenario.loading import read_raw, scenario_from_dict


class RobotDiagram:
    """Robot `i` (0-based) of `plan` as a Diagram and its Simulator at t = 0;
    `step(values)` advances one period with the deliveries of `values`
    (the robot part's variable table, `parts.robot_part`)."""

    def __init__(self, *, plan: Plan, i: int):
        from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
        from pydrake.systems.framework import DiagramBuilder

        from drakesync.scenario import simulator_config

        self.plan, self.i, n = plan, i, plan.network.n_joints
        self.variables = parts.robot_part_variables(plan, i)
        self.index = {v.name: k for k, v in enumerate(self.variables)}
        builder = DiagramBuilder()
        robot = add_robot(builder, plan=plan, i=i, desired=add_desired(builder, scenario=plan.scenario,
                                                                          external=False))
        self.robot = robot
        incoming = plan.robot(i).incoming
        for k, link in enumerate(incoming):
            builder.ExportInput(robot.controller.get_neighbor_input_ports(k)[0], f"from {link.sender}")
        self.lines = [line.key for line in plan.robot(i).own_history]
        for key in self.lines:
            builder.ExportInput(robot.controller.get_own_history_input_port(key), f"own {key}")
        builder.ExportOutput(robot.plant.get_state_output_port(), "state")
        builder.ExportOutput(robot.controller.get_e2_output_port(), "e2")
        builder.ExportOutput(robot.inverse_dynamics.get_output_port_generalized_force(), "tau")
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        ApplySimulatorConfig(simulator_config(plan.scenario.simulation.integrator), self.simulator)
        self.context = self.simulator.get_mutable_context()
        part = plan.robot(i)
        plant_context = robot.plant.GetMyMutableContextFromRoot(self.context)
        robot.plant.SetPositions(plant_context, part.q0)
        robot.plant.SetVelocities(plant_context, part.v0)
        self.diagram.GetInputPort(system_name(i, "tau_ext")).FixValue(self.context, np.zeros(n))
        self.k = 0
        self.digest = parts.beta_digest([plan.network.beta[a, b] for a in range(plan.network.n_robots)
                                         for b in parts.others(plan.network, a)])
        self.kept: dict[int, np.ndarray] = {}
        self.hold(parts.initial_deliveries(plan, i))          # before t = 0
        self.simulator.Initialize()

    def hold(self, delivery: np.ndarray) -> None:
        """Fixes the controller's inputs to one period's deliveries
        (`parts.delivery_names` order)."""
        n, incoming = self.plan.network.n_joints, self.plan.robot(self.i).incoming
        blocks = delivery[:-n].reshape(len(incoming), 2, 2 * n) if incoming else np.zeros((0, 2, 2 * n))
        own = {}
        for link, (sender, mine) in zip(incoming, blocks):
            self.diagram.GetInputPort(f"from {link.sender}").FixValue(self.context, sender)
            own[robot_name(link.sender) if link.scheduled else link.steps] = mine
        own[OLDEST] = np.concatenate([np.zeros(n), delivery[-n:]])
        for key in self.lines:
            self.diagram.GetInputPort(f"own {key}").FixValue(self.context, own.get(key, own[OLDEST]))

    def deliveries(self, values: list) -> np.ndarray | None:
        """The deliveries for the step from t_k (ssp_robot.inc's rule)."""
        stamp, need = int(values[self.index["held_until"]]), self.k + 1
        first = self.index["held_until"] + 1
        if 1 <= stamp <= need + 1:
            self.kept = {key: v for key, v in self.kept.items() if key >= need}
            size = len(parts.initial_deliveries(self.plan, self.i))
            self.kept[stamp] = np.array(values[first:first + size])
        if need in self.kept:
            return self.kept[need]
        return parts.initial_deliveries(self.plan, self.i) if self.k == 0 else None

    def step(self, values: list) -> str:
        """One period; '' or why it cannot step."""
        delivery = self.deliveries(values)
        if delivery is None:
            return (f"no delivered messages for period {self.k} (input held_until is"
                    f" {int(values[self.index['held_until']])}, needs {self.k + 1})")
        n = self.plan.network.n_joints
        tau = [values[self.index[f"tau_ext[{j + 1}]"]] for j in range(n)]
        self.diagram.GetInputPort(system_name(self.i, "tau_ext")).FixValue(self.context, np.array(tau))
        self.hold(delivery)
        self.k += 1
        self.simulator.AdvanceTo(self.k * self.plan.network.period)
        self.outputs(values)
        return ""

    def outputs(self, values: list) -> None:
        n = self.plan.network.n_joints
        state = self.diagram.GetOutputPort("state").Eval(self.context)
        signals = {"q": state[:n], "v": state[n:], "e2": self.diagram.GetOutputPort("e2").Eval(self.context),
                   "tau": self.diagram.GetOutputPort("tau").Eval(self.context)}
        for signal, value in signals.items():
            for j in range(n):
                values[self.index[f"{signal}[{j + 1}]"]] = float(value[j])
        values[self.index["period"]] = self.k
        values[self.index["beta_digest"]] = self.digest


def runner(resources: str | Path, robot: int, values: list) -> RobotDiagram:
    """The slave's RobotDiagram of the scenario in its resources folder
    (scenario.yaml and the model files it names, `export.stage_scenario`)
    with robot `robot`'s gains and the graph's weights those of the
    parameters in `values` (as the native robot reads kp[j], kd[j],
    lambda[j], its row of network.weights_I_J and every network.beta_I_J);
    ScenarioError (one line) for a gain that is not positive or a weight
    the native robot refuses (`parts.graph_weights`)."""
    resources = Path(resources)
    plan = prepare(scenario_from_dict(read_raw(resources / SCENARIO_FILE), origin=SCENARIO_FILE,
                                      base_dir=str(resources)))
    index = {v.name: k for k, v in enumerate(parts.robot_part_variables(plan, robot))}
    n = plan.network.n_joints
    for key, field in (("kp", "kp"), ("kd", "kd"), ("lambda", "lam")):
        gains = np.array([float(values[index[f"{key}[{j + 1}]"]]) for j in range(n)])
        if not np.all(np.isfinite(gains) & (gains > 0)):
            raise ScenarioError(f"parameters refused: {robot_name(robot)}: {key} must be positive,"
                                f" got {gains}")
        matrix = np.array(getattr(plan.network, field), dtype=float)
        matrix[robot] = gains
        setattr(plan.network, field, matrix)
    plan.network.K, plan.network.beta = parts.graph_weights(plan, robot, values)
    plan.network.Kc = laplacian(plan.network.K)
    return RobotDiagram(plan=plan, i=robot)


SLAVE = '''"""drakesync: one robot of a composed network as its Drake Diagram (generated by
drakesync.fmu.ssp.diagram_robot): the variables, scenario and robot are in
drakesync_fmu.json beside it, the scenario in scenario.yaml (and models/);
drakesync_fmu_host prepares the host as for
the network's Diagram FMU (sys.path, host checks, thread-state pinning)."""
import json
import sys
import traceback
import weakref
from pathlib import Path

import drakesync_fmu_host

_HERE = Path(__file__).resolve().parent
_PROBLEM = drakesync_fmu_host.prepare(_HERE)

try:
    from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
    from pythonfmu.default_experiment import DefaultExperiment
    from pythonfmu.enums import Fmi2Status
except ImportError as e:   # pythonfmu logs this one line as the reason
    raise ImportError(_PROBLEM or str(e)) from None

SPEC = json.loads((_HERE / drakesync_fmu_host.SPEC_FILE).read_text())


class {cls}(Fmi2Slave):
    author = "drakesync"
    license = "BSD-3-Clause"
    description = SPEC["description"]

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        sys.modules.pop(type(self).__module__, None)     # as drakesync_fmu_host.SlaveAdapter._start
        weakref.finalize(self, drakesync_fmu_host.release, Path(self.resources or _HERE))
        self.values = [start for _, _, _, start in SPEC["variables"]]
        self.robot = None
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=SPEC["duration"],
                                                    step_size=SPEC["period"])
        if _PROBLEM is not None:
            self.log(_PROBLEM, Fmi2Status.error)
        kinds = {{0: Fmi2Causality.parameter, 1: Fmi2Causality.input, 2: Fmi2Causality.output}}
        for k, (name, kind, integer, start) in enumerate(SPEC["variables"]):
            variability = (Fmi2Variability.fixed if kind == 0 else
                           Fmi2Variability.discrete if integer else Fmi2Variability.continuous)
            make = Integer if integer else Real
            self.register_variable(make(name, causality=kinds[kind], variability=variability,
                                        start=None if kind == 2 else start,
                                        getter=lambda k=k: self.values[k],
                                        setter=lambda v, k=k: self.values.__setitem__(k, v)), nested=False)
        # Registered last, taken out of the model description at export: the
        # binary's fmi2LastSuccessfulTime (the outputs' time).
        self.register_variable(Real(SPEC["time_channel"], causality=Fmi2Causality.local,
                                    variability=Fmi2Variability.continuous,
                                    getter=lambda: self.robot.k * SPEC["period"] if self.robot else 0.0))

    def _guard(self, call):
        """Runs call(); an exception is logged as an Error (the binary then
        returns fmi2Error), never raised into pythonfmu's fatal path."""
        drakesync_fmu_host.pin_thread()
        try:
            why = call()
        except Exception:
            why = traceback.format_exc()
        if why:
            self.log(why, Fmi2Status.error)
        return not why

    def exit_initialization_mode(self):
        def start():
            from drakesync.fmu.ssp.diagram_robot import runner
            self.robot = runner(Path(self.resources or _HERE), SPEC["robot"], self.values)
            self.robot.outputs(self.values)
        return self._guard(start)

    def do_step(self, current_time, step_size):
        return self._guard(lambda: self.robot.step(self.values))
'''


def _stage(plan: Plan, robot: int, stage: Path) -> str:
    """The slave's resources in stage (the slave, drakesync_fmu_host, the
    bundled drakesync, drakesync_fmu.json, scenario.yaml and the model
    files it names); returns the slave's class and module name (unique to
    scenario, robot and version)."""
    scenario = plan.scenario
    stage_scenario(scenario, stage)
    spec = {"versions": versions(), "robot": robot - 1,
            "variables": [(v.name, int(v.kind), int(v.type == Type.INTEGER), float(v.start))
                          for v in parts.robot_part_variables(plan, robot - 1)],
            "period": plan.grid.period, "duration": plan.grid.duration, "time_channel": TIME_CHANNEL,
            "description": f"{robot_name(robot - 1)} of {scenario.name}: Drake Diagram of one robot of a"
                           " composed network"}
    text = json.dumps(spec, sort_keys=True)
    digest = hashlib.sha1((text + (stage / SCENARIO_FILE).read_text()).encode()).hexdigest()[:8]
    ident = f"drakesync_{model_identifier(scenario.name)}_robot{robot}_diagram_{digest}"
    (stage / SPEC_FILE).write_text(text)
    shutil.copy2(slave_file(HOST_MODULE), stage / HOST_MODULE)
    stage_package(stage)
    (stage / f"{ident}.py").write_text(SLAVE.format(cls=ident))
    return ident


def export_diagram_robot_fmu(plan: Plan, output: Path, *, robot: int) -> Path:
    """Robot `robot` (1-based) of a prepared plan as an FMI 2 FMU of its
    Drake Diagram with the native robot part's variables, built as the
    network's Diagram FMU is (pythonfmu, drakesync and the robots' model
    files bundled, drakesync's C wrapper: drakesync.fmu.export);
    ExportError where the build fails."""
    output = Path(output)
    with tempfile.TemporaryDirectory(prefix="drakesync_robot_fmu_") as tmp:
        stage = Path(tmp) / "stage"
        stage.mkdir()
        ident = _stage(plan, robot, stage)
        project = sorted(str(p) for p in stage.iterdir() if p.name != f"{ident}.py")
        built = build_pythonfmu(stage / f"{ident}.py", builder="pythonfmu", project=project, work=Path(tmp))
        finish(built, output, fmi=2, work=Path(tmp))
    return output
