"""FMI 2.0 co-simulation slave of a drakesync network (pythonfmu 0.7).

A thin adapter: `drakesync_fmu_host.SlaveAdapter` (shared with the FMI 3
slave) registers the variables of `drakesync.fmu.variables.variable_table`
and sends every call to one `drakesync.fmu.runtime.NetworkRuntime`.
`drakesync export-fmu` copies this file into the FMU's resources under a
name unique to the scenario (two FMUs in one process must not share a
module name), beside the spec, the scenario and the bundled drakesync.
"""

from pathlib import Path

import drakesync_fmu_host

_HERE = Path(__file__).resolve().parent
_PROBLEM = drakesync_fmu_host.prepare(_HERE)

try:
    from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
    from pythonfmu.default_experiment import DefaultExperiment
    from pythonfmu.enums import Fmi2Status
except ImportError as e:   # pythonfmu logs this one line as the reason
    raise ImportError(_PROBLEM or str(e)) from None


class DrakeSyncFmi2(drakesync_fmu_host.SlaveAdapter, Fmi2Slave):
    STATUS = {"ok": Fmi2Status.ok, "warning": Fmi2Status.warning, "error": Fmi2Status.error}
    DefaultExperiment = DefaultExperiment

    @staticmethod
    def kinds():
        from drakesync.fmu import variables as v
        return {v.PARAMETER: (Fmi2Causality.parameter, Fmi2Variability.fixed),
                v.INPUT: (Fmi2Causality.input, Fmi2Variability.continuous),
                v.OUTPUT: (Fmi2Causality.output, Fmi2Variability.continuous)}

    @staticmethod
    def types():
        from drakesync.fmu import variables as v
        return {v.REAL: Real, v.STRING: String, v.BOOLEAN: Boolean, v.INTEGER: Integer}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._start(_HERE, _PROBLEM)
        self._register_network_variables()
        runtime = self.runtime
        if runtime is not None:
            # Registered last, taken out of the model description at export:
            # the binary's fmi2LastSuccessfulTime (the outputs' time).
            from drakesync.fmu.variables import TIME_CHANNEL
            self.register_variable(Real(TIME_CHANNEL, causality=Fmi2Causality.local,
                                        variability=Fmi2Variability.continuous,
                                        description="the time of the state the outputs show",
                                        getter=lambda: runtime.time))

    def setup_experiment(self, start_time, stop_time, tolerance):
        if self.runtime is not None:
            self.runtime.setup(start_time)
            self.runtime.set_stop_time(stop_time)

    def get_real(self, vrs):
        return self._get_reals(vrs, super().get_real)

    def do_step(self, current_time, step_size):
        return self._guard(self.runtime.step, current_time, step_size)

    def _get_fmu_state(self):
        return self._runtime_state()

    def _set_fmu_state(self, state):
        self._guard(self.runtime.set_state, state)
