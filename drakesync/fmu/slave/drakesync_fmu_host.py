"""Host preparation shared by both drakesync slaves (copied into the FMU's
resources next to the slave script and the bundled `drakesync/` package).

`prepare(resources)` runs before the slave imports drakesync or pydrake and
returns None, or one line naming what this host lacks:

- `sys.path`: the FMU's resources first (its own drakesync), then the
  site-packages of the Python environment named by `$DRAKESYNC_FMU_PYTHON`
  (that environment's `python` or its folder) or recorded at export with
  `export-fmu --python` (`resources/python_environment.txt`): an FMU loaded
  by a non-Python host runs an embedded interpreter that knows only the
  standard library.  `release(resources)`, when the instance is freed,
  takes out what `prepare` (and pythonfmu, which puts the resources folder
  first) added; when the last live instance is freed, `sys.path`,
  `sys.meta_path`, `sys.path_hooks` and `sys.path_importer_cache` are put
  back as they were before the first one (the FMU's imports can add
  entries there: a host's editable-install finder adds its placeholder
  path again when the bundled drakesync is re-imported).
- what the host must have: the Python minor version the FMU was exported
  with, drake (the exported version), numpy and scipy.
- a pinned thread state (`pin_thread`): pythonfmu wraps every FMI call in
  `PyGILState_Ensure`/`Release`, which creates and destroys a Python thread
  state per call on a thread that Python did not start (libcosim's workers,
  ecos, a C master).  pybind11 (pydrake) caches the thread state of a thread
  and crashes on the destroyed one (pybind/pybind11#2888).  One extra
  `PyGILState_Ensure`, never released, per calling thread keeps its thread
  state alive.  `DRAKESYNC_FMU_PIN_GIL=0` turns it off.
"""

import ctypes
import importlib.metadata
import importlib.util
import json
import os
import sys
import threading
import weakref
import zlib
from pathlib import Path

SPEC_FILE = "drakesync_fmu.json"
ENVIRONMENT_FILE = "python_environment.txt"
ENVIRONMENT_VARIABLE = "DRAKESYNC_FMU_PYTHON"
STATE_MAGIC = b"dsDiaFMU"        # a serialized FMU state's first bytes (wrapper_common.c: STATE_MAGIC)
_PINNED_THREADS: set[int] = set()
_PIN = os.environ.get("DRAKESYNC_FMU_PIN_GIL", "1") not in ("", "0", "false", "no")
_ADDED: dict[str, int] = {}      # sys.path entry -> instances that need it
_LIVE = [0]                      # instances prepared and not yet released
_BEFORE: dict = {}               # the import system before the first live instance
# What the bundled drakesync imports (module -> package): drake (with its own
# dependency PyYAML), numpy and scipy; nothing else of the exporting machine.
_NEEDED = {"pydrake": "drake", "numpy": "numpy", "scipy": "scipy", "yaml": "PyYAML (drake's dependency)"}


def pin_thread() -> None:
    """Keeps the calling thread's Python thread state alive for good."""
    if not _PIN:
        return
    ident = threading.get_ident()
    if ident not in _PINNED_THREADS:
        ctypes.pythonapi.PyGILState_Ensure()
        _PINNED_THREADS.add(ident)


def _environment(resources: Path) -> str | None:
    """The Python environment named for this FMU (a folder or its python)."""
    named = os.environ.get(ENVIRONMENT_VARIABLE, "")
    recorded = resources / ENVIRONMENT_FILE
    if not named and recorded.is_file():
        named = recorded.read_text().strip()
    return named or None


def _site_packages(environment: str) -> list[str]:
    """The site-packages folders of a Python environment: its folder, or the
    folder above the `bin/` of its python."""
    root = Path(environment)
    if root.is_file() or root.parent.name == "bin":
        root = root.parent.parent if root.parent.name == "bin" else root.parent
    version = f"python{sys.version_info[0]}.{sys.version_info[1]}"
    return [str(p) for p in (root / "lib" / version / "site-packages",) if p.is_dir()]


def _paths(resources: Path) -> list[str]:
    environment = _environment(resources)
    return [str(resources)] + (_site_packages(environment) if environment else [])


def _missing(spec: dict) -> str | None:
    """One line naming what this host lacks to run the FMU, or None."""
    want = spec["versions"]
    have = f"{sys.version_info[0]}.{sys.version_info[1]}"
    if have != want["python"]:
        return f"this FMU needs Python {want['python']} (the host runs Python {have})"
    hint = (f"; name a Python environment with drake=={want['drake']}, numpy and scipy in"
            f" ${ENVIRONMENT_VARIABLE}")
    for module, package in _NEEDED.items():
        if importlib.util.find_spec(module) is None:
            return f"this FMU needs {package}, not found{hint}"
    drake = importlib.metadata.version("drake")
    if drake != want["drake"]:
        return f"this FMU needs drake=={want['drake']}, the host has {drake}{hint}"
    return None


def _forget_stale_drakesync() -> None:
    """Forgets a drakesync imported from a folder that is gone (the bundled
    copy of an FMU whose unzipped folder a master deleted), so that this
    FMU imports its own: modules loaded from there still run, but its model
    files and the modules not yet imported are gone with it."""
    loaded = sys.modules.get("drakesync")
    if loaded is None or Path(loaded.__file__).is_file():
        return
    for name in [name for name in sys.modules if name == "drakesync" or name.startswith("drakesync.")]:
        del sys.modules[name]


def _is_resources(entry, resources: Path) -> bool:
    """Whether a sys.path entry is an FMU's resources folder (pythonfmu3
    adds it with a trailing slash)."""
    return isinstance(entry, str) and os.path.normpath(entry) == os.path.normpath(str(resources))


def _snapshot(resources: Path) -> None:
    """Records the import system as the host had it: pythonfmu has already
    put the resources folder first, which is not the host's."""
    _BEFORE.update(path=[p for p in sys.path if not _is_resources(p, resources)],
                   meta_path=list(sys.meta_path), path_hooks=list(sys.path_hooks),
                   cache=set(sys.path_importer_cache))


def _restore() -> None:
    """Puts the import system back as `_snapshot` recorded it."""
    sys.path[:] = _BEFORE["path"]
    sys.meta_path[:] = _BEFORE["meta_path"]
    sys.path_hooks[:] = _BEFORE["path_hooks"]
    for key in [k for k in sys.path_importer_cache if k not in _BEFORE["cache"]]:
        del sys.path_importer_cache[key]
    _BEFORE.clear()


def prepare(resources) -> str | None:
    """Prepares sys.path and the GIL (see module doc); returns None, or one
    line naming what is missing on this host."""
    resources = Path(resources)
    if _LIVE[0] == 0:
        _snapshot(resources)
    _LIVE[0] += 1
    _forget_stale_drakesync()
    for path in reversed(_paths(resources)):
        if path not in sys.path:
            sys.path.insert(0, path)
            _ADDED[path] = 0
        if path in _ADDED:
            _ADDED[path] += 1
    pin_thread()
    return _missing(json.loads((resources / SPEC_FILE).read_text()))


def release(resources) -> None:
    """Takes out of sys.path what `prepare(resources)` put there, once no
    instance needs it any more (and the resources folder pythonfmu added);
    after the last live instance, the import system as it was before the
    first."""
    resources = Path(resources)
    _LIVE[0] = max(0, _LIVE[0] - 1)
    if _LIVE[0] == 0 and _BEFORE:
        _ADDED.clear()
        _restore()
        return
    for path in _paths(resources):
        if path in _ADDED:
            _ADDED[path] -= 1
            if _ADDED[path] > 0:
                continue
            del _ADDED[path]
        elif path != str(resources):
            continue
        sys.path[:] = [p for p in sys.path if p != path and not _is_resources(p, resources)]


class SlaveAdapter:
    """What the FMI 2 and FMI 3 slaves share, mixed in before pythonfmu's
    `Fmi2Slave` / pythonfmu3's `Fmi3Slave`.  A slave class sets `STATUS`
    ('ok'/'warning'/'error' -> its status enum), `kinds()` (the variable
    kinds -> (causality, variability)), `types()` (the variable types ->
    variable classes) and `DefaultExperiment`."""

    author = "drakesync"
    license = "BSD-3-Clause"

    def _start(self, here: Path, problem: str | None) -> None:
        """Called from the slave's __init__ after pythonfmu's.  With a
        `problem` (what `prepare` found missing) it only logs it as an error:
        the FMU's binary then fails the instantiation with that line."""
        # pythonfmu finds the class of a module it has imported before through
        # that module's file: after a master deleted the folder it unzipped
        # the FMU into (fmpy.simulate_fmu does), the next instantiation in the
        # process fails.  Forgetting the module makes the next one import the
        # slave afresh from its own resources.
        sys.modules.pop(type(self).__module__, None)
        resources = Path(self.resources or here)
        weakref.finalize(self, release, resources)
        self.runtime = None
        if problem is not None:
            self.log(problem, self.STATUS["error"])
            return
        try:
            from drakesync.fmu import description
            from drakesync.fmu.runtime import NetworkRuntime
        except ImportError as e:      # a module `_missing` does not know of
            self.log(f"this FMU's drakesync cannot import {e.name or e}: {e}", self.STATUS["error"])
            return
        log = _logger(self)
        self.runtime = NetworkRuntime(resources, log)
        spec = self.runtime.spec
        self.modelName = spec.model_identifier
        self.author, self.license = SlaveAdapter.author, SlaveAdapter.license
        self.description = description.model_description_text(spec)
        self.version = spec.versions["drakesync"]
        self.default_experiment = self.DefaultExperiment(
            start_time=0.0, stop_time=spec.duration, step_size=spec.period, tolerance=spec.tolerance)

    def _register_network_variables(self) -> None:
        if self.runtime is None:
            return
        from drakesync.fmu.variables import OUTPUT
        runtime = self.runtime
        self._output_vr = {}   # value reference -> index in runtime.output_values()
        kinds, types = self.kinds(), self.types()
        for v in runtime.table:
            causality, variability = kinds[v.kind]
            var = types[v.type](
                v.name, causality=causality, variability=variability, description=v.description,
                getter=lambda name=v.name: runtime.get(name),
                setter=None if v.kind == OUTPUT else (lambda value, name=v.name: runtime.set(name, value)))
            self.register_variable(var, nested=False)
            if v.kind == OUTPUT:
                self._output_vr[var.value_reference] = runtime.output_index[v.name]

    def _get_reals(self, vrs, getters):
        """Real values of value references `vrs`: outputs straight from the
        runtime's output list (fmpy reads every output after every step; one
        getter call per output cost about a tenth of a step), the rest
        through pythonfmu's `getters` (its get_real / get_float64)."""
        index = self._output_vr
        try:
            keys = [index[vr] for vr in vrs]
        except KeyError:
            return getters(vrs)
        outputs = self._guard_value(self.runtime.output_values)
        return [outputs[k] for k in keys] if outputs is not None else [0.0] * len(keys)

    def exit_initialization_mode(self):
        return self._guard(self.runtime.initialize)

    def _runtime_state(self):
        state = self._guard_value(self.runtime.get_state)
        return {"broken": True} if state is None else state

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        """A state as bytes: STATE_MAGIC, the CRC-32 of the JSON (4 bytes,
        little endian), the JSON; the FMU's binary checks both before
        pythonfmu deserializes (wrapper_common.c)."""
        payload = json.dumps(state).encode("utf-8")
        return STATE_MAGIC + zlib.crc32(payload).to_bytes(4, "little") + payload

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        """A serialized state back (pythonfmu calls this on the class); a
        corrupt one becomes a state whose restore is refused with an error
        (an exception here would take pythonfmu's fatal path)."""
        data = bytes(data)
        payload = data[len(STATE_MAGIC) + 4:]
        if data[:len(STATE_MAGIC)] != STATE_MAGIC \
                or data[len(STATE_MAGIC):len(STATE_MAGIC) + 4] != zlib.crc32(payload).to_bytes(4, "little"):
            return {"broken": "not a drakesync Diagram FMU state, or a corrupt one"}
        try:
            state = json.loads(payload.decode("utf-8"))
        except Exception as e:
            return {"broken": f"{type(e).__name__}: {e}"}
        return state if isinstance(state, dict) else {"broken": "not a JSON object"}

    def _guard(self, call, *args) -> bool:
        """Runs a runtime call; an exception is logged and becomes False,
        never an exception into pythonfmu's fatal path."""
        if self.runtime is None:
            return False
        result = self._guard_value(call, *args)
        return bool(result)

    def _guard_value(self, call, *args):
        pin_thread()
        try:
            return call(*args)
        except BaseException:
            import traceback
            self.log(traceback.format_exc(), self.STATUS["error"])
            return None


def _logger(slave):
    """The runtime's log callback: the slave's `log`, held weakly (the slave
    owns the runtime; a strong reference would keep a freed slave alive and
    its paths on sys.path)."""
    ref = weakref.ref(slave)

    def log(message: str, level: str) -> None:
        owner = ref()
        if owner is not None:
            owner.log(message, owner.STATUS[level])
    return log
