"""FMI 2.0 co-simulation slave of a drakesync network (pythonfmu 0.7).

A thin adapter: variables come from `drakesync.fmu_runtime.variable_table`
and every call goes to one `NetworkRuntime` (shared with the FMI 3 slave).
`drakesync export-fmu` copies this file into the FMU under a name unique to
the scenario (two FMUs in one process must not share a module name) next to
`drakesync_fmu.json` and the scenario file.
"""

import sys
import traceback
from pathlib import Path

import drakesync_fmu_host

_HERE = Path(__file__).resolve().parent
_SPEC = drakesync_fmu_host.prepare(_HERE)

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability  # noqa: E402
from pythonfmu.enums import Fmi2Status  # noqa: E402
from pythonfmu import Boolean, Real, String  # noqa: E402
from pythonfmu.default_experiment import DefaultExperiment  # noqa: E402

from drakesync import fmu_runtime as rt  # noqa: E402

_STATUS = {"ok": Fmi2Status.ok, "warning": Fmi2Status.warning, "error": Fmi2Status.error}
_KINDS = {rt.PARAMETER: (Fmi2Causality.parameter, Fmi2Variability.fixed),
          rt.INPUT: (Fmi2Causality.input, Fmi2Variability.continuous),
          rt.OUTPUT: (Fmi2Causality.output, Fmi2Variability.continuous)}
_TYPES = {rt.REAL: Real, rt.STRING: String, rt.BOOLEAN: Boolean}


class DrakeSyncFmi2(Fmi2Slave):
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
        self.description = (f"drakesync network '{spec['scenario_name']}': "
                            f"{len(spec['robots'])} robots, {spec['n_joints']} joints each")
        self.default_experiment = DefaultExperiment(
            start_time=0.0, stop_time=spec["duration"], step_size=spec["period"])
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

    def setup_experiment(self, start_time, stop_time, tolerance):
        self.runtime.setup(start_time)

    def exit_initialization_mode(self):
        self._guard(self.runtime.initialize)

    def do_step(self, current_time, step_size):
        return self._guard(self.runtime.step, current_time, step_size)

    def _get_fmu_state(self):
        drakesync_fmu_host.pin_thread()
        try:
            return self.runtime.get_state()
        except BaseException:
            self.log(traceback.format_exc(), Fmi2Status.error)
            return {"broken": True}

    def _set_fmu_state(self, state):
        self._guard(self.runtime.set_state, state)

    def _guard(self, call, *args):
        drakesync_fmu_host.pin_thread()
        try:
            return bool(call(*args))
        except BaseException:
            self.runtime.failed = traceback.format_exc()
            self.log(self.runtime.failed, Fmi2Status.error)
            return False
