"""What runs inside the FMU: one `NetworkRuntime` per FMU instance.

Both thin slaves in `fmu/` (FMI 2.0 with pythonfmu, FMI 3.0 with
pythonfmu3) register the variables of `variable_table(spec)` and forward
every FMI call to a `NetworkRuntime`; the FMI-version details (variable
classes, status values) stay in the slaves, the logic lives here once.

The FMU's resources hold the scenario file it was exported with and
`drakesync_fmu.json` (the *spec*: N, n, robot names, which gains are per
joint, the scenario file's name).  The runtime:

- keeps every FMI variable's value by name (`get`, `set`);
- at exit-initialization (`initialize`) turns the parameters into key-path
  overrides, builds the Scenario with `with_overrides` (which validates:
  a negative delay, a delay that is not a multiple of h or a non-positive
  gain is refused there) and the Diagram with `build_network` (the one place
  the network is wired), and a `Simulator` with `make_simulator`;
- in `step` holds the inputs over the step (`FixValue` on `robotK.tau_ext`,
  and on `q_d`, `qd_dot`, `qd_ddot` when `external_trajectory` is set) and
  calls `Simulator.AdvanceTo` to the master's communication point;
- saves and restores the whole Context (time, continuous state, every
  discrete group, i.e. every delay line) plus the integrator's next step
  size, so a restored run repeats the original bit for bit.

Nothing here raises into the FMI wrapper: every failure becomes `False`
plus a message through the `log` callback (pythonfmu's fatal path on an
escaping exception double-frees the instance in C++ masters).
"""

from __future__ import annotations

import dataclasses
import json
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

SPEC_FILE = "drakesync_fmu.json"
# Bumped whenever the spec or the variable names change: an FMU runs only
# with the drakesync that has its format (re-export it after an upgrade).
SPEC_FORMAT = 2

# How the slaves map a variable kind onto FMI causality/variability.
PARAMETER, INPUT, OUTPUT = "parameter", "input", "output"
REAL, STRING, BOOLEAN = "real", "string", "boolean"


@dataclasses.dataclass
class Variable:
    """One FMI variable: same name, kind and start in FMI 2 and FMI 3."""

    name: str
    kind: str            # PARAMETER, INPUT or OUTPUT
    type: str            # REAL, STRING or BOOLEAN
    start: Any
    description: str
    unit: str | None = None


def load_spec(resources: str | Path) -> dict:
    """The spec written by `fmu_export` next to the slave script."""
    spec = json.loads((Path(resources) / SPEC_FILE).read_text())
    if spec.get("format") != SPEC_FORMAT:
        raise RuntimeError(
            f"this FMU was exported by another drakesync (spec format {spec.get('format')},"
            f" this drakesync reads {SPEC_FORMAT}): export it again with drakesync export-fmu")
    return spec


def pair_name(matrix: str, a: int, b: int) -> str:
    """`network.weights_1_2`: K_12 = K_21 (robots a < b, 0-based in, 1-based
    out).  Not `weights[1,2]`: a comma in a name breaks the CSV files of
    masters such as ecos."""
    return f"network.{matrix}_{a + 1}_{b + 1}"


def _gain_names(spec: dict, key: str) -> list[tuple[str, int, int | None]]:
    """(variable name, robot, joint or None) for gain `key` of every robot:
    `robotK.kp` where the robot's gain is the same on every joint, else
    `robotK.kp[j]` per joint (j from 1)."""
    names = []
    for i, robot in enumerate(spec["robots"]):
        if spec["per_joint"][key][i]:
            names += [(f"{robot}.{key}[{j + 1}]", i, j) for j in range(spec["n_joints"])]
        else:
            names.append((f"{robot}.{key}", i, None))
    return names


def variable_table(spec: dict) -> list[Variable]:
    """Every FMI variable of the FMU, in value-reference order."""
    s = spec["start"]
    n, robots = spec["n_joints"], spec["robots"]
    table = [
        Variable("communication.delay", PARAMETER, REAL, s["communication.delay"],
                 f"delay tau on every link (s); a whole multiple of h = {spec['period']} s", "s"),
        Variable("communication.model", PARAMETER, STRING, s["communication.model"],
                 "delay model: 'paper' (eqs. 28-29 literally) or 'local'"),
        Variable("gains.lambda", PARAMETER, REAL, s["gains.lambda"],
                 "Lambda of eqs. (4)-(7), every robot and joint (1/s)", "1/s"),
    ]
    for key, what in (("kp", "Kp of eq. (7)"), ("kd", "Kd of eq. (7)")):
        for name, i, j in _gain_names(spec, key):
            joint = "" if j is None else f", joint {j + 1}"
            table.append(Variable(name, PARAMETER, REAL, s[name], f"{what}, {robots[i]}{joint}"))
    for matrix in ("weights", "beta"):
        if matrix == "beta" and not spec["has_beta"]:
            continue
        for a in range(len(robots)):
            for b in range(a + 1, len(robots)):
                name = pair_name(matrix, a, b)
                what = "coupling weight K" if matrix == "weights" else "beta of eq. (5)"
                table.append(Variable(name, PARAMETER, REAL, s[name],
                                      f"{what}_{a + 1}{b + 1} = _{b + 1}{a + 1} (symmetric, >= 0)"))
    table.append(Variable("external_trajectory", PARAMETER, BOOLEAN, False,
                          "true: the desired trajectory comes from the inputs leader.q_d[j],"
                          " leader.qd_dot[j], leader.qd_ddot[j] instead of the scenario's sine"))
    for robot in robots:
        for j in range(n):
            table.append(Variable(f"{robot}.tau_ext[{j + 1}]", INPUT, REAL, 0.0,
                                  f"external torque on joint {j + 1} of {robot}, added to the"
                                  " actuation, held over each step (N.m)", "N.m"))
    for key, what, unit in (("q_d", "desired angle", "rad"), ("qd_dot", "desired velocity", "rad/s"),
                            ("qd_ddot", "desired acceleration", "rad/s2")):
        for j in range(n):
            table.append(Variable(f"leader.{key}[{j + 1}]", INPUT, REAL, 0.0,
                                  f"external {what} of joint {j + 1} (used when"
                                  f" external_trajectory is true)", unit))
    for robot in robots:
        for key, what, unit in (("q", "angle", "rad"), ("v", "velocity", "rad/s"),
                                ("tau", "controller torque tau of eq. (7)", "N.m"),
                                ("e2", "synchronisation error e2 of eq. (5)/(28)", "rad")):
            for j in range(n):
                table.append(Variable(f"{robot}.{key}[{j + 1}]", OUTPUT, REAL, 0.0,
                                      f"{what}, joint {j + 1} of {robot}", unit))
    for j in range(n):
        table.append(Variable(f"q_d[{j + 1}]", OUTPUT, REAL, 0.0,
                              f"desired angle of joint {j + 1} in force", "rad"))
    table.append(Variable("tracking_error", OUTPUT, REAL, 0.0,
                          "max over robots and joints of |q_i - q_d|", "rad"))
    table.append(Variable("sync_error", OUTPUT, REAL, 0.0,
                          "max over pairs and joints of |q_i - q_j|", "rad"))
    return table


def overrides_from_values(spec: dict, values: dict[str, Any]) -> dict[str, Any]:
    """The scenario key-path overrides that the parameter values make."""
    n_robots, n = len(spec["robots"]), spec["n_joints"]
    overrides: dict[str, Any] = {
        "communication.delay": float(values["communication.delay"]),
        "communication.model": str(values["communication.model"]),
        "gains.lambda": float(values["gains.lambda"]),
    }
    for key in ("kp", "kd"):
        matrix = [[0.0] * n for _ in range(n_robots)]
        for name, i, j in _gain_names(spec, key):
            for jj in (range(n) if j is None else [j]):
                matrix[i][jj] = float(values[name])
        overrides[f"gains.{key}"] = matrix
    for key in ("weights", "beta"):
        if key == "beta" and not spec["has_beta"]:
            continue
        matrix = [[0.0] * n_robots for _ in range(n_robots)]
        for a in range(n_robots):
            for b in range(a + 1, n_robots):
                matrix[a][b] = matrix[b][a] = float(values[pair_name(key, a, b)])
        overrides[f"network.{key}"] = matrix
    return overrides


def spec_for(scenario, *, scenario_file: str, model_identifier: str, module_name: str,
             python_paths: list[str]) -> dict:
    """The spec of a scenario's FMU (written at export time)."""
    from drakesync.scenario import gain_matrix
    n_robots, n = scenario.n_robots, scenario.n_joints
    robots = [f"robot{i + 1}" for i in range(n_robots)]
    start: dict[str, Any] = {
        "communication.delay": float(scenario.communication.delay),
        "communication.model": scenario.communication.model,
    }
    lam = gain_matrix(scenario.gains.lam, n_robots, n)
    if not np.all(lam == lam.flat[0]):
        from drakesync.scenario import ScenarioError
        raise ScenarioError("gains.lambda: the FMU has one Lambda parameter (gains.lambda);"
                            " export a scenario whose Lambda is one number")
    start["gains.lambda"] = float(lam.flat[0])
    per_joint = {}
    spec = {"robots": robots, "n_joints": n, "per_joint": per_joint}
    for key, value in (("kp", scenario.gains.kp), ("kd", scenario.gains.kd)):
        m = gain_matrix(value, n_robots, n)
        per_joint[key] = [bool(np.any(row != row[0])) for row in m]
        for name, i, j in _gain_names(spec, key):
            start[name] = float(m[i, 0 if j is None else j])
    has_beta = scenario.network.beta is not None
    for key in ("weights", "beta"):
        if key == "beta" and not has_beta:
            continue
        m = np.asarray(getattr(scenario.network, key), float)
        for a in range(n_robots):
            for b in range(a + 1, n_robots):
                start[pair_name(key, a, b)] = float(m[a, b])
    spec.update({
        "format": SPEC_FORMAT,
        "scenario_name": scenario.name,
        "scenario_file": scenario_file,
        "model_identifier": model_identifier,
        "module_name": module_name,
        "python_paths": python_paths,
        "period": float(scenario.communication.period),
        "duration": float(scenario.simulation.duration),
        "has_beta": has_beta,
        "start": start,
    })
    return spec


LogFn = Callable[[str, str], None]   # (message, level: "ok" | "warning" | "error")


class NetworkRuntime:
    """The state of one FMU instance; see the module doc."""

    def __init__(self, resources: str | Path, log: LogFn):
        self.resources = Path(resources)
        self.spec = load_spec(self.resources)
        self.table = variable_table(self.spec)
        # Parameters and inputs by name; outputs in `outputs`, in output order.
        self.values: dict[str, Any] = {v.name: v.start for v in self.table if v.kind != OUTPUT}
        self._log = log
        self.start_time = 0.0
        self.net = None
        self.simulator = None
        self.failed: str | None = None
        n_robots, n = len(self.spec["robots"]), self.spec["n_joints"]
        self._tau_names = [[f"{r}.tau_ext[{j + 1}]" for j in range(n)] for r in self.spec["robots"]]
        self._leader_names = [[f"leader.{k}[{j + 1}]" for j in range(n)]
                              for k in ("q_d", "qd_dot", "qd_ddot")]
        self._shape = (n_robots, n)
        # The output order: the Diagram's `signals` vector (per robot q, v,
        # e2, tau; then q_d), then the two errors.
        output_order = [f"{r}.{k}[{j + 1}]" for r in self.spec["robots"]
                        for k in ("q", "v", "e2", "tau") for j in range(n)]
        output_order += [f"q_d[{j + 1}]" for j in range(n)]
        output_order += ["tracking_error", "sync_error"]
        assert sorted(output_order) == sorted(v.name for v in self.table if v.kind == OUTPUT)
        self.output_index = {name: k for k, name in enumerate(output_order)}
        self.outputs: list[float] = [0.0] * len(output_order)
        self._q: list[list[float]] = []          # q of each robot after the last step
        self._input_names = {name for names in self._tau_names + self._leader_names
                             for name in names}
        self._inputs_changed = True

    # --- variables -------------------------------------------------------
    def get(self, name: str):
        k = self.output_index.get(name)
        return self.values[name] if k is None else self.outputs[k]

    def set(self, name: str, value) -> None:
        self.values[name] = value
        if name in self._input_names:
            self._inputs_changed = True

    # --- life cycle ------------------------------------------------------
    def setup(self, start_time: float | None) -> None:
        self.start_time = float(start_time or 0.0)

    def scenario(self):
        """The bundled scenario with the parameter values applied
        (ScenarioError for a refused value)."""
        from drakesync.scenario import apply_overrides, read_raw, scenario_from_dict
        # Built straight from the file's data: it passed `load_scenario` at
        # export, and the `yaml_load_typed` round trip was 15 ms of each
        # instantiation.
        raw = apply_overrides(read_raw(self.resources / self.spec["scenario_file"]),
                              overrides_from_values(self.spec, self.values))
        return scenario_from_dict(raw, origin=self.spec["scenario_name"],
                                  base_dir=str(self.resources))

    def initialize(self) -> bool:
        """Builds Diagram and Simulator from the parameters; False (and an
        error message in the log) where a parameter is refused."""
        from drakesync.scenario import ScenarioError
        try:
            scenario = self.scenario()
        except ScenarioError as e:
            self.failed = f"parameters refused: {e}"
            self._log(self.failed, "error")
            return False
        except Exception:
            self.failed = "cannot load the scenario:\n" + traceback.format_exc()
            self._log(self.failed, "error")
            return False
        try:
            self._build(scenario)
        except Exception:
            self.failed = "cannot build the Diagram:\n" + traceback.format_exc()
            self._log(self.failed, "error")
            return False
        self.failed = None
        self._log(f"{self.spec['scenario_name']}: Diagram built, delay"
                  f" {scenario.communication.delay:g} s, h = {scenario.communication.period:g} s", "ok")
        return True

    def _build(self, scenario) -> None:
        from drakesync.diagram import build_network
        from drakesync.network import system_name
        from drakesync.simulate import make_simulator
        external = bool(self.values["external_trajectory"])
        net = build_network(scenario, logging=False, signals=True, external_trajectory=external)
        simulator = make_simulator(net)
        context = simulator.get_mutable_context()
        context.SetTime(self.start_time)
        diagram = net.diagram
        n_robots = self._shape[0]
        self._tau_ports = [diagram.GetInputPort(system_name(i, "tau_ext")) for i in range(n_robots)]
        self._signals_port = diagram.GetOutputPort("signals")
        self._leader_ports = ([diagram.GetInputPort(k) for k in ("q_d", "qd_dot", "qd_ddot")]
                              if external else None)
        self._inputs = list(zip(self._tau_ports, self._tau_names))
        if external:
            self._inputs += list(zip(self._leader_ports, self._leader_names))
        self.net, self.simulator = net, simulator
        self._fixed = [None] * len(self._inputs)
        self._fix_inputs(force=True)
        simulator.Initialize()
        self._update_outputs()

    def _fix_inputs(self, *, force: bool = False) -> None:
        """Holds the inputs over the next step.  A port is fixed again only
        when its value changed: re-fixing invalidates every cache entry
        downstream of it, which costs a large share of a step."""
        if not (force or self._inputs_changed):
            return
        context = self.simulator.get_mutable_context()
        v = self.values
        for k, (port, names) in enumerate(self._inputs):
            value = tuple(float(v[name]) for name in names)
            if force or value != self._fixed[k]:
                port.FixValue(context, np.array(value))
                self._fixed[k] = value
        self._inputs_changed = False

    def _update_outputs(self) -> None:
        """Reads the Diagram's `signals` vector (one `Eval`) into `outputs`:
        with AdvanceTo, the whole per-step cost of the FMU."""
        y = self._signals_port.Eval(self.simulator.get_context())
        n_robots, n = self._shape
        # simulate.tracking_error and sync_error of this one sample, on
        # lists: NumPy's per-call cost on a few numbers was half this method.
        values = y.tolist()
        q = self._q = [values[4 * n * k:4 * n * k + n] for k in range(n_robots)]
        q_d = values[4 * n * n_robots:]
        tracking = max(abs(x - x_d) for q_i in q for x, x_d in zip(q_i, q_d))
        sync = max(max(joint) - min(joint) for joint in zip(*q))
        self.outputs = values + [tracking, sync]

    def step(self, current_time: float, step_size: float) -> bool:
        """Advances to current_time + step_size; False (with the reason in
        the log) where the step fails or the network diverges."""
        if self.failed is not None:
            self._log(f"cannot step: {self.failed.splitlines()[0]}", "error")
            return False
        if self.simulator is None:
            self._log("doStep before exitInitializationMode", "error")
            return False
        from drakesync.results import DIVERGENCE_RAD
        from drakesync.simulate import on_period_grid
        # The master's communication points are sums of step sizes: on the
        # period grid only up to rounding, which costs an extra integrator
        # step per doStep (20 % of a run) unless snapped back onto it.
        target = on_period_grid(current_time + step_size, self.spec["period"])
        try:
            self._fix_inputs()
            if target > self.simulator.get_context().get_time():
                self.simulator.AdvanceTo(target)
            self._update_outputs()
        except Exception:
            self.failed = (f"step from t = {current_time:.6g} s failed:\n"
                           + traceback.format_exc())
            self._log(self.failed, "error")
            return False
        if not all(abs(x) <= DIVERGENCE_RAD for q_i in self._q for x in q_i):   # also NaN
            largest = float(np.max(np.abs(self._q)))
            self.failed = (f"diverged at t = {target:.6g} s: a joint angle passed"
                           f" {DIVERGENCE_RAD:g} rad (max |q| = {largest:.3g})")
            self._log(self.failed, "error")
            return False
        return True

    # --- FMU state -------------------------------------------------------
    def get_state(self) -> dict:
        """The whole instance as JSON-ready data (floats survive JSON's
        repr round trip exactly).

        The integrator's step-size history is not part of a Context and
        cannot be read, so after saving this instance continues on a fresh
        Simulator started from the saved Context, exactly as a restore
        does: a replay from a restored state repeats the original bit for
        bit (saving perturbs the continuation at the integrator-accuracy
        level, not beyond)."""
        state: dict[str, Any] = {"values": dict(self.values), "outputs": list(self.outputs),
                                 "failed": self.failed, "start_time": self.start_time}
        if self.simulator is not None:
            context = self.simulator.get_context()
            state["t"] = context.get_time()
            state["xc"] = context.get_continuous_state_vector().CopyToVector().tolist()
            state["xd"] = [context.get_discrete_state(k).get_value().tolist()
                           for k in range(context.num_discrete_state_groups())]
            self._restart(state)
        return state

    def set_state(self, state: dict) -> None:
        parameters = [v.name for v in self.table if v.kind == PARAMETER]
        rebuild = self.simulator is None or any(
            state["values"][p] != self.values[p] for p in parameters)
        self.values = dict(state["values"])
        self.outputs = list(state["outputs"])
        self.failed = state["failed"]
        self.start_time = state["start_time"]
        if "t" not in state:
            return
        if rebuild:
            self._build(self.scenario())
        self._restart(state)

    def _restart(self, state: dict) -> None:
        """A fresh Simulator of the same Diagram at the saved Context."""
        from drakesync.simulate import make_simulator
        simulator = make_simulator(self.net)
        context = simulator.get_mutable_context()
        context.SetTime(state["t"])
        context.SetContinuousState(np.asarray(state["xc"]))
        for k, xd in enumerate(state["xd"]):
            context.SetDiscreteState(k, np.asarray(xd))
        self.simulator = simulator
        self._fix_inputs(force=True)
        simulator.Initialize()
        self._update_outputs()
