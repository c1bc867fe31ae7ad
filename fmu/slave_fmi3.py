"""FMI 3.0 co-simulation slave of a drakesync network (pythonfmu3 0.3).

The same adapter as `slave_fmi2.py` for FMI 3 (`drakesync_fmu_host.
SlaveAdapter`: same variables, same `NetworkRuntime`); FMI 3 adds the
independent variable `time`.
"""

from pathlib import Path

import drakesync_fmu_host

_HERE = Path(__file__).resolve().parent
_SPEC = drakesync_fmu_host.prepare(_HERE)

from pythonfmu3 import Boolean, Float64, Fmi3Causality, Fmi3Slave, Fmi3Status, Fmi3Variability, String  # noqa: E402  # noqa: E402
from pythonfmu3.default_experiment import DefaultExperiment  # noqa: E402

from drakesync import fmu_runtime as rt  # noqa: E402


class DrakeSyncFmi3(drakesync_fmu_host.SlaveAdapter, Fmi3Slave):
    STATUS = {"ok": Fmi3Status.ok, "warning": Fmi3Status.warning, "error": Fmi3Status.error}
    KINDS = {rt.PARAMETER: (Fmi3Causality.parameter, Fmi3Variability.fixed),
             rt.INPUT: (Fmi3Causality.input, Fmi3Variability.continuous),
             rt.OUTPUT: (Fmi3Causality.output, Fmi3Variability.continuous)}
    TYPES = {rt.REAL: Float64, rt.STRING: String, rt.BOOLEAN: Boolean}
    DefaultExperiment = DefaultExperiment

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._start(_HERE)
        self.time = 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous,
                                       description="simulation time (s)"))
        self._register_network_variables()

    def setup_experiment(self, start_time):
        self.runtime.setup(start_time)

    def get_float64(self, vrs):
        return self._get_reals(vrs, super().get_float64)

    def do_step(self, current_time, step_size):
        ok = self._guard(self.runtime.step, current_time, step_size)
        if ok:
            self.time = current_time + step_size
        return ok

    def _get_fmu_state(self):
        return {"time": self.time, "runtime": self._runtime_state()}

    def _set_fmu_state(self, state):
        self.time = state["time"]
        self._guard(self.runtime.set_state, state["runtime"])
