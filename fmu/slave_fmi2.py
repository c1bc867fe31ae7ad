"""FMI 2.0 co-simulation slave of a drakesync network (pythonfmu 0.7).

A thin adapter: `drakesync_fmu_host.SlaveAdapter` (shared with the FMI 3
slave) registers the variables of `drakesync.fmu_runtime.variable_table` and
sends every call to one `NetworkRuntime`.  `drakesync export-fmu` copies this
file into the FMU under a name unique to the scenario (two FMUs in one
process must not share a module name) next to `drakesync_fmu.json` and the
scenario file.
"""

from pathlib import Path

import drakesync_fmu_host

_HERE = Path(__file__).resolve().parent
_SPEC = drakesync_fmu_host.prepare(_HERE)

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Real, String  # noqa: E402  # noqa: E402
from pythonfmu.default_experiment import DefaultExperiment  # noqa: E402
from pythonfmu.enums import Fmi2Status  # noqa: E402

from drakesync import fmu_runtime as rt  # noqa: E402


class DrakeSyncFmi2(drakesync_fmu_host.SlaveAdapter, Fmi2Slave):
    STATUS = {"ok": Fmi2Status.ok, "warning": Fmi2Status.warning, "error": Fmi2Status.error}
    KINDS = {rt.PARAMETER: (Fmi2Causality.parameter, Fmi2Variability.fixed),
             rt.INPUT: (Fmi2Causality.input, Fmi2Variability.continuous),
             rt.OUTPUT: (Fmi2Causality.output, Fmi2Variability.continuous)}
    TYPES = {rt.REAL: Real, rt.STRING: String, rt.BOOLEAN: Boolean}
    DefaultExperiment = DefaultExperiment

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._start(_HERE)
        self._register_network_variables()

    def setup_experiment(self, start_time, stop_time, tolerance):
        self.runtime.setup(start_time)

    def get_real(self, vrs):
        return self._get_reals(vrs, super().get_real)

    def do_step(self, current_time, step_size):
        return self._guard(self.runtime.step, current_time, step_size)

    def _get_fmu_state(self):
        return self._runtime_state()

    def _set_fmu_state(self, state):
        self._guard(self.runtime.set_state, state)
