"""What runs inside the Diagram FMU: one `NetworkRuntime` per FMU instance.

Both slaves (`slave/slave_fmi2.py` with pythonfmu, `slave/slave_fmi3.py`
with pythonfmu3) register the variables of `variable_table(spec)` and
forward every FMI call here; the FMI-version details stay in the slaves.
The runtime:

- keeps every parameter and input value by name (`get`, `set`); a fixed
  parameter set after initialization is refused (an error, the value kept);
- at exit-initialization (`initialize`) turns the parameters into key-path
  overrides of the bundled scenario, builds the Scenario (which validates:
  a negative delay, a delay that is not a multiple of h, a non-positive
  gain, an unknown model are refused there; so is a run past the CLI's
  memory estimate, `limits.check_memory`), the Diagram with
  `build_network` and a `Simulator` with `make_simulator`, starting at the
  master's start time.  Where links are lossy or jittery the arrival
  schedule is drawn up to the master's stop time (FMI 2 setupExperiment,
  FMI 3 enterInitializationMode) or to `communication.horizon` (for masters
  that give none), where that is past the bundled duration:
  `simulation.duration` is the longest of them (a longer draw starts with
  a shorter one's);
- in `step` checks that the master's communication point is the FMU's time
  and that the schedule reaches the step's end, holds the inputs over the
  step (`FixValue`) and calls `AdvanceTo`;
- saves the whole Context (time, continuous state, every discrete group,
  i.e. every delay line) without touching the running Simulator, and on a
  restore continues on a fresh Simulator from the saved Context.

Errors reach the slave as `False` plus a message through the `log`
callback at level "error" (the FMU's binary turns a call that logged an
error into fmi2Error / fmi3Error); a diverged run logs at "warning" and its
step returns Discard.  Nothing raises into the FMI wrapper.
"""

from __future__ import annotations

import dataclasses
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from drakesync.diagram import SignalLayout, build_network
from drakesync.engines.diagram import make_simulator
from drakesync.errors import ScenarioError
from drakesync.fmu.variables import (
    HORIZON,
    OUTPUT,
    PARAMETER,
    load_spec,
    output_names,
    overrides_from_values,
    variable_paths,
    variable_table,
)
from drakesync.limits import check_memory
from drakesync.network import (
    DESIRED_SIGNALS,
    SIGNALS_PORT,
    leader_signal_names,
    robot_signal_names,
    system_name,
)
from drakesync.plan import Plan, prepare
from drakesync.results import DIVERGENCE_RAD
from drakesync.scenario import apply_overrides, read_raw, scenario_from_dict, varying_links
from drakesync.timegrid import snap as on_period_grid

LogFn = Callable[[str, str], None]   # (message, level: "ok" | "warning" | "error")
# A communication point within this of the FMU's time is the FMU's time (s):
# masters add up their step sizes, which drifts by rounding only.
TIME_TOLERANCE_S = 1e-9


class NetworkRuntime:
    """The state of one FMU instance; see the module doc.

    resources: the FMU's resources folder (spec, scenario, models).
    log: called with (message, level) for every message to the master.
    """

    def __init__(self, resources: str | Path, log: LogFn):
        self.resources = Path(resources)
        self.spec = load_spec(self.resources)
        self.table = variable_table(self.spec)
        self.values: dict[str, Any] = {v.name: v.start for v in self.table if v.kind != OUTPUT}
        self._parameters = frozenset(v.name for v in self.table if v.kind == PARAMETER)
        self._log = log
        self.start_time = 0.0
        self.stop_time: float | None = None   # the master's, where it gave one (s)
        self.time = 0.0                 # the FMU's time: the last communication point (s)
        self.net = None
        self.simulator = None
        self.failed: str | None = None
        n_robots, n = len(self.spec.robots), self.spec.n_joints
        self._layout = SignalLayout(n_robots, n)
        self._tau_names = robot_signal_names(n_robots, "tau_ext", n)
        self._leader_names = leader_signal_names(n)
        self._input_names = {name for names in self._tau_names + self._leader_names for name in names}
        self.output_index = {name: k for k, name in enumerate(output_names(self.spec))}
        self._initial: tuple | None = None     # (parameter values, outputs) before a build
        self.outputs: list[float] = []
        self._q: list[list[float]] = []        # q of each robot after the last step
        self._inputs_changed = True

    # --- variables -------------------------------------------------------
    def get(self, name: str):
        k = self.output_index.get(name)
        return self.values[name] if k is None else self.output_values()[k]

    def set(self, name: str, value) -> None:
        if name in self._parameters and self.simulator is not None:
            self._log(f"{name}: a fixed parameter cannot change after initialization"
                      f" (kept {self.values[name]!r})", "error")
            return
        self.values[name] = value
        if name in self._input_names:
            self._inputs_changed = True

    def output_values(self) -> list[float]:
        """Every output in `output_index` order: the last step's, or before
        a successful initialization the initial values (q0, v0, the
        controller's first torque, q_d at the start time) of the current
        parameters, or of the exported ones where those are refused."""
        if self.simulator is not None:
            return self.outputs
        key = tuple(sorted((name, self.values[name]) for name in self._parameters))
        if self._initial is None or self._initial[0] != key:
            try:
                scenario = self.scenario()
            except ScenarioError:
                scenario = self.scenario(self.spec.start)
            net = build_network(scenario, logging=False, signals=True)
            simulator = make_simulator(net)
            simulator.get_mutable_context().SetTime(self.start_time)
            self._initial = (key, self._read_outputs(net, simulator.get_context()))
        return self._initial[1]

    # --- life cycle ------------------------------------------------------
    def setup(self, start_time: float | None) -> None:
        """The master's start time (s; FMI 2 setupExperiment, FMI 3
        enterInitializationMode)."""
        self.start_time = self.time = float(start_time or 0.0)
        self._initial = None

    def set_stop_time(self, stop_time: float | None) -> None:
        """The master's stop time (s; None: not given): how far a lossy or
        jittery link's arrival schedule is drawn (module doc)."""
        self.stop_time = None if stop_time is None else float(stop_time)

    def scenario(self, values: dict | None = None):
        """The bundled scenario with the parameter values (default: the
        current ones) applied; ScenarioError for a refused value."""
        values = {**self.values, **(values or {})}
        # Built straight from the file's data: it passed `load_scenario` at
        # export, and the `yaml_load_typed` round trip was 15 ms of each
        # instantiation.
        raw = apply_overrides(read_raw(self.resources / self.spec.scenario_file),
                              overrides_from_values(self.spec, values))
        scenario = scenario_from_dict(raw, origin=self.spec.scenario_name, base_dir=str(self.resources))
        sim, horizon = scenario.simulation, float(values[HORIZON])
        if not (np.isfinite(horizon) and horizon >= 0):
            raise ScenarioError(f"{HORIZON}: must be a finite time >= 0 s, got {horizon!r}")
        wanted = max(horizon, self.stop_time or 0.0)
        if wanted > sim.duration and np.any(varying_links(scenario.communication, scenario.n_robots)):
            scenario = dataclasses.replace(scenario, simulation=dataclasses.replace(sim, duration=wanted))
        return scenario

    def initialize(self) -> bool:
        """Builds Diagram and Simulator from the parameters; False (and an
        error message in the log) where a parameter is refused."""
        try:
            scenario = self.scenario()
            plan = prepare(scenario)
            check_memory(plan)                # the CLI's estimate: RunRefused, a ScenarioError
        except ScenarioError as e:
            return self._fail(f"parameters refused: {variable_paths(self.spec, str(e))}")
        try:
            self._build(plan)
        except Exception:
            return self._fail("cannot build the Diagram:\n" + traceback.format_exc())
        self.failed = None
        self._log(f"{self.spec.scenario_name}: Diagram built, delay"
                  f" {scenario.communication.delay:g} s, h = {scenario.communication.period:g} s,"
                  f" start {self.start_time:g} s", "ok")
        return True

    def _fail(self, message: str, level: str = "error") -> bool:
        self.failed = message
        self._log(message, level)
        return False

    def _build(self, plan: Plan) -> None:
        external = bool(self.values["external_trajectory"])
        net = build_network(plan, logging=False, signals=True, external_trajectory=external)
        diagram = net.diagram
        self._inputs = [(diagram.GetInputPort(system_name(i, "tau_ext")), names)
                        for i, names in enumerate(self._tau_names)]
        if external:
            self._inputs += [(diagram.GetInputPort(key), names)
                             for key, names in zip(DESIRED_SIGNALS, self._leader_names)]
        self.net = net
        self._start_simulator(t=self.start_time)

    def _start_simulator(self, *, t: float, xc=None, xd=None) -> None:
        """A fresh Simulator of the built Diagram at time t (s), from the
        initial conditions or from saved continuous / discrete states.  The
        integrator's step-size history is not in a Context and pydrake cannot
        read it, so a restored run starts with a fresh step size: it repeats
        itself bit for bit, and differs from the run that saved at the
        integrator-accuracy level."""
        simulator = make_simulator(self.net)
        context = simulator.get_mutable_context()
        context.SetTime(t)
        if xc is not None:
            context.SetContinuousState(np.asarray(xc))
            for k, group in enumerate(xd):
                context.SetDiscreteState(k, np.asarray(group))
        self.simulator = simulator
        self._fixed = [None] * len(self._inputs)
        self._fix_inputs(force=True)
        simulator.Initialize()
        self.outputs = self._read_outputs(self.net, context)

    def _fix_inputs(self, *, force: bool = False) -> None:
        """Holds the inputs over the next step.  A port is fixed again only
        when its value changed: re-fixing invalidates every cache entry
        downstream of it, which costs a large share of a step."""
        if not (force or self._inputs_changed):
            return
        context = self.simulator.get_mutable_context()
        for k, (port, names) in enumerate(self._inputs):
            value = tuple(float(self.values[name]) for name in names)
            if force or value != self._fixed[k]:
                port.FixValue(context, np.array(value))
                self._fixed[k] = value
        self._inputs_changed = False

    def _read_outputs(self, net, context) -> list[float]:
        """The Diagram's `signals` vector (one `Eval`) and the two errors,
        in output order; keeps each robot's q for the divergence check."""
        values = net.diagram.GetOutputPort(SIGNALS_PORT).Eval(context).tolist()
        n_robots, n = self._layout.n_robots, self._layout.n_joints
        block = len(SignalLayout.PER_ROBOT) * n
        offset = SignalLayout.PER_ROBOT.index("q") * n
        # results.tracking_error and sync_error of this one sample, on lists:
        # NumPy's per-call cost on a few numbers was half this method.
        q = self._q = [values[block * k + offset:block * k + offset + n] for k in range(n_robots)]
        q_d = values[block * n_robots:]
        tracking = max(abs(x - x_d) for q_i in q for x, x_d in zip(q_i, q_d))
        sync = max(max(joint) - min(joint) for joint in zip(*q))
        return values + [tracking, sync]

    def step(self, current_time: float, step_size: float) -> bool:
        """Advances from current_time (s, the FMU's time) by step_size (s);
        False with the reason in the log where the call is out of sequence
        (error), an input is not finite (warning: a Discard), the step fails
        (error) or the network diverges (warning)."""
        refused = self._refused(current_time, step_size)
        if refused is not None:
            return self._fail_again(refused)
        bad_input = self._nonfinite_input(current_time)
        if bad_input is not None:
            self._log(bad_input, "warning")          # a Discard: the instance steps again once it is finite
            return False
        # The master's communication points are sums of step sizes: on the
        # period grid only up to rounding, which costs an extra integrator
        # step per doStep (20 % of a run) unless snapped back onto it.
        target = on_period_grid(current_time + step_size, self.spec.period)
        past = self._past_the_schedule(target)
        if past is not None:
            return self._fail_again(past)
        try:
            self._fix_inputs()
            if target > self.simulator.get_context().get_time():
                self.simulator.AdvanceTo(target)
            self.outputs = self._read_outputs(self.net, self.simulator.get_context())
        except Exception:
            return self._fail(f"step from t = {current_time:.6g} s failed:\n" + traceback.format_exc())
        self.time = current_time + step_size
        if not all(abs(x) <= DIVERGENCE_RAD for q_i in self._q for x in q_i):   # also NaN
            largest = float(np.max(np.abs(self._q)))
            return self._fail(f"diverged at t = {target:.6g} s: a joint angle passed"
                              f" {DIVERGENCE_RAD:g} rad (max |q| = {largest:.3g})", "warning")
        return True

    def _refused(self, current_time: float, step_size: float) -> str | None:
        """Why a doStep cannot start (an error), or None."""
        if self.failed is not None:
            return f"cannot step: {self.failed.splitlines()[0]}"
        if self.simulator is None:
            return "doStep before exitInitializationMode"
        if abs(current_time - self.time) > TIME_TOLERANCE_S * max(1.0, abs(self.time)):
            return (f"doStep from t = {current_time!r} s, but the FMU is at t = {self.time!r} s"
                    " (restore a saved state to go back)")
        if not step_size > 0.0:
            return f"doStep with communicationStepSize {step_size!r}: must be > 0"
        return None

    def _past_the_schedule(self, target: float) -> str | None:
        """The line for a target (s) past the arrival schedule's end, or
        None.  A NetworkLink's update at t_k needs row k: AdvanceTo(target)
        fires the updates before target."""
        schedule = self.net.schedule
        if schedule is None:
            return None
        end = schedule.n_periods * schedule.period
        if target <= end + TIME_TOLERANCE_S * max(1.0, end):
            return None
        return (f"doStep to t = {target:.6g} s: the arrival schedule of the lossy/jittery links ends at"
                f" t = {end:.6g} s; give the experiment a stop time or set {HORIZON} (it is drawn up to"
                " the later of the two)")

    def _nonfinite_input(self, current_time: float) -> str | None:
        """The native FMU's line for the first input that is NaN or
        infinite (the leader's only where external_trajectory is true), or
        None: the Diagram is not stepped with it (MultibodyPlant refuses a
        NaN force with an exception and aborts on an infinite one)."""
        groups = [(self._tau_names, "torque")]
        if self.values["external_trajectory"]:
            groups.append((self._leader_names, "leader value"))
        for names, what in groups:
            for name in (name for row in names for name in row):
                value = float(self.values[name])
                if not np.isfinite(value):
                    return (f"doStep from t = {current_time!r} s: input {name} is {value!r}; set a"
                            f" finite {what}")
        return None

    def _fail_again(self, message: str) -> bool:
        """An out-of-sequence call: logged as an error, the instance unchanged."""
        self._log(message, "error")
        return False

    # --- FMU state -------------------------------------------------------
    def get_state(self) -> dict:
        """The whole instance as JSON-ready data (floats survive JSON's repr
        round trip exactly); the running Simulator is not touched."""
        state: dict[str, Any] = {"values": dict(self.values), "outputs": list(self.outputs),
                                 "failed": self.failed, "start_time": self.start_time,
                                 "stop_time": self.stop_time, "time": self.time}
        if self.simulator is not None:
            context = self.simulator.get_context()
            state["t"] = context.get_time()
            state["xc"] = context.get_continuous_state_vector().CopyToVector().tolist()
            state["xd"] = [context.get_discrete_state(k).get_value().tolist()
                           for k in range(context.num_discrete_state_groups())]
        return state

    def set_state(self, state: dict) -> bool:
        """Restores a `get_state`; False (logged) for a state that is not one."""
        try:
            if "broken" in state:
                raise ValueError(state["broken"])
            values, outputs = dict(state["values"]), [float(x) for x in state["outputs"]]
            if set(values) != set(self.values):
                raise KeyError("variables differ")
            t, time, start = float(state.get("t", 0.0)), float(state["time"]), float(state["start_time"])
            stop = None if state.get("stop_time") is None else float(state["stop_time"])
        except Exception as e:
            return self._fail_again(f"setFMUState: not a state of this FMU ({type(e).__name__}: {e})")
        rebuild = self.simulator is None or any(values[p] != self.values[p] for p in self._parameters)
        self.values, self.failed = values, state["failed"]
        rebuild = rebuild or stop != self.stop_time
        self.start_time, self.stop_time, self.time = start, stop, time
        if "t" not in state:
            self.simulator, self.outputs = None, outputs
            return True
        try:
            if rebuild:
                self._build(self.scenario())
            self._start_simulator(t=t, xc=state["xc"], xd=state["xd"])
        except Exception:
            return self._fail("setFMUState failed:\n" + traceback.format_exc())
        return True
