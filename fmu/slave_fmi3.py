"""FMI 3.0 co-simulation slave of a drakesync network (pythonfmu3 0.3).

The same adapter as `slave_fmi2.py` for FMI 3: same variables (from
`drakesync.fmu_runtime.variable_table`), same `NetworkRuntime`; FMI 3 adds
the independent variable `time`.
"""

import sys
import traceback
from pathlib import Path

import drakesync_fmu_host

_HERE = Path(__file__).resolve().parent
_SPEC = drakesync_fmu_host.prepare(_HERE)

from pythonfmu3 import Fmi3Causality, Fmi3Slave, Fmi3Status, Fmi3Variability  # noqa: E402
from pythonfmu3 import Boolean, Float64, String  # noqa: E402
from pythonfmu3.default_experiment import DefaultExperiment  # noqa: E402

from drakesync import fmu_runtime as rt  # noqa: E402

_STATUS = {"ok": Fmi3Status.ok, "warning": Fmi3Status.warning, "error": Fmi3Status.error}
_KINDS = {rt.PARAMETER: (Fmi3Causality.parameter, Fmi3Variability.fixed),
          rt.INPUT: (Fmi3Causality.input, Fmi3Variability.continuous),
          rt.OUTPUT: (Fmi3Causality.output, Fmi3Variability.continuous)}
_TYPES = {rt.REAL: Float64, rt.STRING: String, rt.BOOLEAN: Boolean}


class DrakeSyncFmi3(Fmi3Slave):
    author = "drakesync"
    license = "BSD-3-Clause"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # pythonfmu finds the class of a module it has imported before through
        # that module's file: after a master deleted the folder it unzipped
        # the FMU into (fmpy.simulate_fmu does), the next instantiation in the
        # process fails.  Forgetting the module makes the next one import the
        # slave afresh from its own resources.
        sys.modules.pop(__name__, None)
        self.runtime = rt.NetworkRuntime(self.resources or _HERE, self._log)
        spec = self.runtime.spec
        self.modelName = spec["model_identifier"]
        self.author = "drakesync"
        self.license = "BSD-3-Clause"
        self.description = (f"drakesync network '{spec['scenario_name']}': "
                            f"{len(spec['robots'])} robots, {spec['n_joints']} joints each")
        self.default_experiment = DefaultExperiment(
            start_time=0.0, stop_time=spec["duration"], step_size=spec["period"])
        self.time = 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous,
                                       description="simulation time (s)"))
        for v in self.runtime.table:
            causality, variability = _KINDS[v.kind]
            var = _TYPES[v.type](
                v.name, causality=causality, variability=variability, description=v.description,
                getter=lambda name=v.name: self.runtime.get(name),
                setter=None if v.kind == rt.OUTPUT else (
                    lambda value, name=v.name: self.runtime.set(name, value)))
            self.register_variable(var, nested=False)

    def _log(self, message, level):
        self.log(message, _STATUS[level])

    def setup_experiment(self, start_time):
        self.runtime.setup(start_time)

    def exit_initialization_mode(self):
        self._guard(self.runtime.initialize)

    def do_step(self, current_time, step_size):
        ok = self._guard(self.runtime.step, current_time, step_size)
        if ok:
            self.time = current_time + step_size
        return ok

    def _get_fmu_state(self):
        drakesync_fmu_host.pin_thread()
        try:
            return {"time": self.time, "runtime": self.runtime.get_state()}
        except BaseException:
            self.log(traceback.format_exc(), Fmi3Status.error)
            return {"broken": True}

    def _set_fmu_state(self, state):
        self.time = state["time"]
        self._guard(self.runtime.set_state, state["runtime"])

    def _guard(self, call, *args):
        drakesync_fmu_host.pin_thread()
        try:
            return bool(call(*args))
        except BaseException:
            self.runtime.failed = traceback.format_exc()
            self.log(self.runtime.failed, Fmi3Status.error)
            return False
