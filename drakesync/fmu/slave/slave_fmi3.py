"""FMI 3.0 co-simulation slave of a drakesync network (pythonfmu3 0.3).

The same adapter as `slave_fmi2.py` for FMI 3 (`drakesync_fmu_host.
SlaveAdapter`: same variables, same `NetworkRuntime`); FMI 3 adds the
independent variable `time`.  pythonfmu3 drops the start time of
`fmi3EnterInitializationMode`; the FMU's binary (drakesync's wrapper) sets
it through `time` just before, which is why `time` has a setter.  The
stop time (where the master gives one) comes the same way through a
Float64 registered last (`variables.STOP_TIME_CHANNEL`), which the export takes out of
the model description again (no master sees it).
"""

from pathlib import Path

import drakesync_fmu_host

_HERE = Path(__file__).resolve().parent
_PROBLEM = drakesync_fmu_host.prepare(_HERE)

try:
    from pythonfmu3 import (
        Boolean,
        Float64,
        Fmi3Causality,
        Fmi3Slave,
        Fmi3Status,
        Fmi3Variability,
        Int32,
        String,
    )
    from pythonfmu3.default_experiment import DefaultExperiment
except ImportError as e:   # pythonfmu logs this one line as the reason
    raise ImportError(_PROBLEM or str(e)) from None


class DrakeSyncFmi3(drakesync_fmu_host.SlaveAdapter, Fmi3Slave):
    STATUS = {"ok": Fmi3Status.ok, "warning": Fmi3Status.warning, "error": Fmi3Status.error}
    DefaultExperiment = DefaultExperiment

    @staticmethod
    def kinds():
        from drakesync.fmu import variables as v
        return {v.PARAMETER: (Fmi3Causality.parameter, Fmi3Variability.fixed),
                v.INPUT: (Fmi3Causality.input, Fmi3Variability.continuous),
                v.OUTPUT: (Fmi3Causality.output, Fmi3Variability.continuous)}

    @staticmethod
    def types():
        from drakesync.fmu import variables as v
        return {v.REAL: Float64, v.STRING: String, v.BOOLEAN: Boolean, v.INTEGER: Int32}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._start(_HERE, _PROBLEM)
        runtime = self.runtime
        # Value reference 0: the wrapper's start-time channel (see module doc).
        self.register_variable(Float64(
            "time", causality=Fmi3Causality.independent, variability=Fmi3Variability.continuous,
            description="simulation time", getter=lambda: runtime.time if runtime else 0.0,
            setter=lambda t: runtime.setup(t) if runtime else None))
        self._register_network_variables()
        if runtime is not None:
            from drakesync.fmu.variables import STOP_TIME_CHANNEL
            self.register_variable(Float64(
                STOP_TIME_CHANNEL, causality=Fmi3Causality.local,
                variability=Fmi3Variability.continuous, description="the master's stop time",
                getter=lambda: runtime.stop_time or 0.0, setter=runtime.set_stop_time))

    def get_float64(self, vrs):
        return self._get_reals(vrs, super().get_float64)

    def do_step(self, current_time, step_size):
        return self._guard(self.runtime.step, current_time, step_size)

    def _get_fmu_state(self):
        return self._runtime_state()

    def _set_fmu_state(self, state):
        self._guard(self.runtime.set_state, state)
