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
