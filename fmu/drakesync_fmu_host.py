"""Host preparation shared by both drakesync slaves (copied into the FMU's
resources next to the slave script).

`prepare(resources)` runs before the slave imports drakesync/pydrake:

- puts the Python paths recorded at export time (the exporting environment's
  site-packages, and the folder holding an editable drakesync) plus
  `$DRAKESYNC_PYTHONPATH` (':'-separated) on `sys.path`: an FMU loaded by a
  non-Python host runs an embedded interpreter that knows only the standard
  library;
- pins a thread state (`pin_thread`): pythonfmu wraps every FMI call in
  `PyGILState_Ensure`/`Release`, which creates and destroys a Python thread
  state per call on a thread that Python did not start (libcosim's workers,
  ecos, a C master).  pybind11 (pydrake) caches the thread state of a thread
  and crashes on the destroyed one (pybind/pybind11#2888).  One extra
  `PyGILState_Ensure`, never released, per calling thread keeps its thread
  state alive; the slaves call `pin_thread()` before anything touches
  pydrake.  `DRAKESYNC_FMU_PIN_GIL=0` turns it off.
"""

import ctypes
import json
import os
import site
import sys
import threading
from pathlib import Path

_PINNED_THREADS: set[int] = set()
_PIN = os.environ.get("DRAKESYNC_FMU_PIN_GIL", "1") not in ("", "0", "false", "no")


def pin_thread() -> None:
    """Keeps the calling thread's Python thread state alive for good."""
    if not _PIN:
        return
    ident = threading.get_ident()
    if ident not in _PINNED_THREADS:
        ctypes.pythonapi.PyGILState_Ensure()
        _PINNED_THREADS.add(ident)


def prepare(resources) -> dict:
    """Returns the FMU's spec (drakesync_fmu.json) after preparing sys.path
    and the GIL (see module doc)."""
    spec = json.loads((Path(resources) / "drakesync_fmu.json").read_text())
    extra = [p for p in os.environ.get("DRAKESYNC_PYTHONPATH", "").split(os.pathsep) if p]
    for path in extra + spec.get("python_paths", []):
        if path not in sys.path and Path(path).is_dir():
            site.addsitedir(path)   # also reads its .pth files (editable installs)
    pin_thread()
    return spec


class SlaveAdapter:
    """What the FMI 2 and FMI 3 slaves share, mixed in before pythonfmu's
    `Fmi2Slave` / pythonfmu3's `Fmi3Slave`.  A slave class sets `STATUS`
    ('ok'/'warning'/'error' -> its status enum), `KINDS` (the runtime's
    variable kinds -> (causality, variability)), `TYPES` (the runtime's
    variable types -> variable classes) and `DefaultExperiment`."""

    author = "drakesync"
    license = "BSD-3-Clause"

    def _start(self, here: Path) -> None:
        """Called from the slave's __init__ after pythonfmu's."""
        from drakesync import fmu_runtime as rt
        # pythonfmu finds the class of a module it has imported before through
        # that module's file: after a master deleted the folder it unzipped
        # the FMU into (fmpy.simulate_fmu does), the next instantiation in the
        # process fails.  Forgetting the module makes the next one import the
        # slave afresh from its own resources.
        sys.modules.pop(type(self).__module__, None)
        self.runtime = rt.NetworkRuntime(self.resources or here, self._log)
        spec = self.runtime.spec
        self.modelName = spec["model_identifier"]
        self.author, self.license = SlaveAdapter.author, SlaveAdapter.license
        self.description = (f"drakesync network '{spec['scenario_name']}': "
                            f"{len(spec['robots'])} robots, {spec['n_joints']} joints each")
        self.default_experiment = self.DefaultExperiment(
            start_time=0.0, stop_time=spec["duration"], step_size=spec["period"])

    def _register_network_variables(self) -> None:
        from drakesync import fmu_runtime as rt
        self._output_vr = {}   # value reference -> index in runtime.outputs
        for v in self.runtime.table:
            causality, variability = self.KINDS[v.kind]
            var = self.TYPES[v.type](
                v.name, causality=causality, variability=variability, description=v.description,
                getter=lambda name=v.name: self.runtime.get(name),
                setter=None if v.kind == rt.OUTPUT else (
                    lambda value, name=v.name: self.runtime.set(name, value)))
            self.register_variable(var, nested=False)
            if v.kind == rt.OUTPUT:
                self._output_vr[var.value_reference] = self.runtime.output_index[v.name]

    def _get_reals(self, vrs, getters):
        """Real values of value references `vrs`: outputs straight from
        `runtime.outputs` (fmpy reads every output after every step; one
        getter call per output cost about a tenth of a step), the rest
        through pythonfmu's `getters` (its get_real / get_float64)."""
        index, outputs = self._output_vr, self.runtime.outputs
        try:
            return [outputs[index[vr]] for vr in vrs]
        except KeyError:
            return getters(vrs)

    def _log(self, message, level):
        self.log(message, self.STATUS[level])

    def exit_initialization_mode(self):
        self._guard(self.runtime.initialize)

    def _runtime_state(self):
        pin_thread()
        try:
            return self.runtime.get_state()
        except BaseException:
            import traceback
            self.log(traceback.format_exc(), self.STATUS["error"])
            return {"broken": True}

    def _guard(self, call, *args) -> bool:
        """Runs a runtime call; an exception is logged and becomes False
        (Discard), never an exception into pythonfmu's fatal path."""
        pin_thread()
        try:
            return bool(call(*args))
        except BaseException:
            import traceback
            self.runtime.failed = traceback.format_exc()
            self.log(self.runtime.failed, self.STATUS["error"])
            return False
