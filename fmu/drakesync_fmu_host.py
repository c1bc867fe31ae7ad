"""Host preparation shared by both drakesync slaves (copied into the FMU's
resources next to the slave script).

`prepare(resources)` runs before the slave imports drakesync/pydrake:

- puts the Python paths recorded at export time (the exporting environment's
  site-packages, and the folder holding an editable drakesync) plus
  `$DRAKESYNC_PYTHONPATH` (':'-separated) on `sys.path`: an FMU loaded by a
  non-Python host runs an embedded interpreter that knows only the standard
  library;
- in an embedded interpreter (no Python main program: a C or C++ master such
  as ecos) takes the GIL once with `PyGILState_Ensure` and never releases it,
  so that pybind11 (pydrake) keeps seeing one thread state; pythonfmu's
  per-call GIL states otherwise crash it (pybind/pybind11#2888).  Set
  `DRAKESYNC_FMU_PIN_GIL=0`/`1` to force either way.
"""

import json
import os
import site
import sys
from pathlib import Path

_PINNED = False


def _embedded() -> bool:
    forced = os.environ.get("DRAKESYNC_FMU_PIN_GIL")
    if forced is not None:
        return forced not in ("", "0", "false", "no")
    # A Python program has its script (or -c/-m) in sys.argv[0]; Py_Initialize
    # from C leaves sys.argv == [''] (or no argv at all).
    argv = getattr(sys, "argv", None)
    return not argv or argv == [""]


def prepare(resources) -> dict:
    """Returns the FMU's spec (drakesync_fmu.json) after preparing sys.path
    and the GIL (see module doc)."""
    global _PINNED
    spec = json.loads((Path(resources) / "drakesync_fmu.json").read_text())
    extra = [p for p in os.environ.get("DRAKESYNC_PYTHONPATH", "").split(os.pathsep) if p]
    for path in extra + spec.get("python_paths", []):
        if path not in sys.path and Path(path).is_dir():
            site.addsitedir(path)   # also reads its .pth files (editable installs)
    if not _PINNED and _embedded():
        import ctypes
        ctypes.pythonapi.PyGILState_Ensure()
        _PINNED = True
    return spec
