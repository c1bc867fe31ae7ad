"""The fmpy driver the FMU tests share (tests/test_fmu.py,
tests/test_fmu_diagram.py, tests/test_fmu_native.py): one FMU instance
(FMI 2 or 3, Diagram or native) driven call by call as a co-simulation
master drives it.

    m = Master(path, fmi)                 # extract, instantiate
    m.start(**{"communication.delay": 0.3})   # enter, set parameters, exit
    q = m.run(2.0, 0.01, torque)          # doStep to 2 s, torque(t) on the inputs
    state = m.get_state(); m.set_state(state)
    m.close()                             # terminate, free, remove the unzipped copy

The FMI 2 / FMI 3 differences (setReal / setFloat64, getFMUstate /
getFMUState, setupExperiment, deSerializeFMUstate / deserializeFMUState)
live here only.  `status(call, *args)` gives a failing call's FMI status.

A plain helper module (not collected: no `test_` prefix); pyproject.toml's
`pythonpath = ["tests"]` makes `from fmu_masters import ...` work from any
working directory.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException

Q_NAMES = [f"robot{i}.q[{j}]" for i in (1, 2, 3) for j in (1, 2)]
TAU_NAMES = [f"robot{i}.tau_ext[{j}]" for i in (1, 2, 3) for j in (1, 2)]
LEADER_NAMES = [f"leader.{key}[{j}]" for key in ("q_d", "qd_dot", "qd_ddot") for j in (1, 2)]


def status(call, *args) -> int:
    """The FMI status of a call (0 OK ... 3 Error), from fmpy's exception."""
    try:
        call(*args)
    except FMICallException as e:
        return e.status
    return 0


class Master:
    """One fmpy instance driven call by call (FMI 2 or 3).

    keep_log=False: logging on, fmpy's default logger prints the FMU's
    messages; keep_log=True: logging off and every message the FMU sends
    kept in `log` as (status, text).  `unzipped`: an extracted folder to
    load instead of extracting `path` (left in place at close)."""

    def __init__(self, path, fmi: int, *, unzipped=None, name: str = "net", keep_log: bool = False):
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
        from fmpy.fmi3 import FMU3Slave
        self.fmi, self.md = fmi, read_model_description(str(path))
        self._own_folder = unzipped is None
        self.folder = unzipped or extract(str(path))
        self.log: list[tuple[int, str]] = []
        cls = FMU2Slave if fmi == 2 else FMU3Slave
        self.fmu = cls(guid=self.md.guid, unzipDirectory=self.folder,
                       modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        if not keep_log:
            self.fmu.instantiate(loggingOn=True)
        elif fmi == 2:
            def logger(env, instance, status, category, message):
                self.log.append((status, message.decode()))
            self._callbacks = fmi2CallbackFunctions()
            self._callbacks.logger = fmi2CallbackLoggerTYPE(logger)
            self.fmu.instantiate(callbacks=self._callbacks, loggingOn=False)
        else:
            self.fmu.instantiate(loggingOn=False, logMessage=lambda env, status, category, message:
                                 self.log.append((status, message.decode())))
        self.t = 0.0

    # --- initialization --------------------------------------------------
    def enter(self, start: float = 0.0, **parameters):
        """(setupExperiment and) enterInitializationMode at `start`, then the
        parameters set by name."""
        if self.fmi == 2:
            self.fmu.setupExperiment(startTime=start)
            self.fmu.enterInitializationMode()
        else:
            self.fmu.enterInitializationMode(startTime=start)
        for name, value in parameters.items():
            self.set(name, value)
        self.t = start

    def start(self, start: float = 0.0, **parameters):
        """enter(start, **parameters), then exitInitializationMode."""
        self.enter(start, **parameters)
        self.fmu.exitInitializationMode()

    # --- values ----------------------------------------------------------
    def get(self, names) -> np.ndarray:
        refs = [self.vr[n] for n in names]
        return np.array(self.fmu.getReal(refs) if self.fmi == 2 else self.fmu.getFloat64(refs))

    def set_reals(self, names, values):
        """One setReal / setFloat64 call for all `names`."""
        refs = [self.vr[n] for n in names]
        (self.fmu.setReal if self.fmi == 2 else self.fmu.setFloat64)(refs, [float(v) for v in values])

    def set(self, name: str, value):
        if isinstance(value, str):
            self.fmu.setString([self.vr[name]], [value])
        elif isinstance(value, bool):
            self.fmu.setBoolean([self.vr[name]], [value])
        else:
            (self.fmu.setReal if self.fmi == 2 else self.fmu.setFloat64)([self.vr[name]], [value])

    # --- stepping --------------------------------------------------------
    def step(self, dt: float, tau=None):
        """One doStep from the master's time `t` by dt, the torque inputs
        set first where `tau` (3, 2) is given."""
        if tau is not None:
            self.set_reals(TAU_NAMES, np.ravel(tau))
        self.fmu.doStep(self.t, dt)
        self.t += dt

    def run(self, stop: float, dt: float, torque: Callable | None = None, *, on_grid: bool = False,
            names=Q_NAMES) -> np.ndarray:
        """`names`' values (default q (6,)) after stepping to `stop` by dt,
        torque(t) (3, 2) held over each step.  The communication points are
        sums of step sizes (t += dt, as most masters), or with on_grid
        t0 + k·dt from the time at the call."""
        if on_grid:
            t0 = self.t
            for k in range(int(round((stop - t0) / dt))):
                self.t = t0 + k * dt
                self.step(dt, None if torque is None else torque(self.t))
            self.t = t0 + int(round((stop - t0) / dt)) * dt
        else:
            while self.t < stop - 1e-9:
                self.step(dt, None if torque is None else torque(self.t))
        return self.get(names)

    def trace(self, stop: float, dt: float, torque: Callable | None = None, names=Q_NAMES) -> np.ndarray:
        """`names`' values at the start and after every step to `stop`
        (sums of step sizes), (steps + 1, len(names))."""
        rows = [self.get(names)]
        while self.t < stop - 1e-9:
            self.step(dt, None if torque is None else torque(self.t))
            rows.append(self.get(names))
        return np.array(rows)

    def follow(self, stop: float, dt: float, leader: Callable, torque: Callable | None = None) -> np.ndarray:
        """q (6,) after stepping to `stop` by dt with the leader inputs set
        to leader(t) (3, 2) at each communication point t (held over the
        step), and torque(t) on the torque inputs where given."""
        while self.t < stop - 1e-9:
            self.set_reals(LEADER_NAMES, np.ravel(leader(self.t)))
            self.step(dt, None if torque is None else torque(self.t))
        return self.get(Q_NAMES)

    def step_reporting(self, t: float, dt: float) -> tuple[int, float]:
        """(status, lastSuccessfulTime) of one doStep from t by dt, called
        on the FMU's C function (fmpy raises on a Discard and drops the
        time): FMI 2 through fmi2GetRealStatus(fmi2LastSuccessfulTime),
        FMI 3 from fmi3DoStep's own argument."""
        import ctypes
        lib, c = self.fmu.dll, ctypes.c_void_p(self.fmu.component)
        if self.fmi == 2:
            code = lib.fmi2DoStep(c, ctypes.c_double(t), ctypes.c_double(dt), ctypes.c_int(1))
            last = ctypes.c_double(-1.0)
            lib.fmi2GetRealStatus(c, ctypes.c_int(2), ctypes.byref(last))   # fmi2LastSuccessfulTime
            return code, last.value
        flags = [ctypes.c_bool() for _ in range(3)]
        last = ctypes.c_double(-1.0)
        code = lib.fmi3DoStep(c, ctypes.c_double(t), ctypes.c_double(dt), ctypes.c_bool(True),
                              *(ctypes.byref(f) for f in flags), ctypes.byref(last))
        return code, last.value

    def time_variable(self) -> float:
        """FMI 3's independent variable `time` (value reference 0)."""
        return self.fmu.getFloat64([0])[0]

    # --- FMU state -------------------------------------------------------
    def get_state(self):
        return (self.fmu.getFMUstate if self.fmi == 2 else self.fmu.getFMUState)()

    def set_state(self, state):
        (self.fmu.setFMUstate if self.fmi == 2 else self.fmu.setFMUState)(state)

    def serialize(self, state):
        return (self.fmu.serializeFMUstate if self.fmi == 2 else self.fmu.serializeFMUState)(state)

    def deserialize(self, data):
        return (self.fmu.deSerializeFMUstate if self.fmi == 2 else self.fmu.deserializeFMUState)(data)

    # --- the end ---------------------------------------------------------
    def close(self):
        """terminate and freeInstance; the folder it extracted is removed."""
        try:
            self.fmu.terminate()
            self.fmu.freeInstance()
        finally:
            if self._own_folder:
                shutil.rmtree(self.folder, ignore_errors=True)


def master_run(path, fmi: int, stop: float, dt: float, torque: Callable | None = None, **parameters):
    """q (steps + 1, 6) of a fresh instance (its log kept, not printed)
    started with `parameters`, at the start and after every step to `stop`
    (sums of step sizes, torque(t) held over each step); closed after."""
    m = Master(path, fmi, keep_log=True)
    try:
        m.start(**parameters)
        return m.trace(stop, dt, torque)
    finally:
        m.close()



# --- a C master (no Python in its process) ---------------------------------------

C_MASTER = r"""
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi%(v)sFunctions.h"
/* master BINARY RESOURCES_URI TOKEN VR MODE: MODE run (10 steps of 0.01 s,
   prints "q <value of VR>"), state (a state saved, serialized, read back,
   restored; the instance freed with its states left) or fail (an
   instantiation expected to fail).  The FMU's log goes to stdout. */
#if %(v)s == 2
static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...) {
    (void)e; (void)n; printf("log [%%d] %%s: %%s\n", (int)s, c, m);
}
#define CALL(name) ((name##TYPE *)dlsym(lib, #name))
#else
static void logger(fmi3InstanceEnvironment e, fmi3Status s, fmi3String c, fmi3String m) {
    (void)e; printf("log [%%d] %%s: %%s\n", (int)s, c, m);
}
#define CALL(name) ((name##TYPE *)dlsym(lib, #name))
#endif
#define CHECK(x) \
    do { int st_ = (x); if (st_ > 1) { printf("status %%d at %%s\n", st_, #x); return 1; } } while (0)
int main(int argc, char **argv) {
    if (argc != 6) return 2;
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) { printf("dlopen: %%s\n", dlerror()); return 2; }
    const unsigned vr = (unsigned)atoi(argv[4]);
    const char *mode = argv[5];
    double t = 0.0, q = 0.0;
#if %(v)s == 2
    static fmi2CallbackFunctions functions = {logger, calloc, free, NULL, NULL};
    fmi2Component c = CALL(fmi2Instantiate)("net", fmi2CoSimulation, argv[3], argv[2], &functions,
                                            fmi2False, fmi2False);
#else
    fmi3Instance c = CALL(fmi3InstantiateCoSimulation)("net", argv[3], argv[2], fmi3False, fmi3False,
                                                       fmi3False, fmi3False, NULL, 0, NULL, logger, NULL);
#endif
    if (c == NULL) { printf("instance failed\n"); return strcmp(mode, "fail") == 0 ? 0 : 1; }
#if %(v)s == 2
    CHECK(CALL(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(CALL(fmi2EnterInitializationMode)(c));
    CHECK(CALL(fmi2ExitInitializationMode)(c));
    for (int k = 0; k < 10; k++, t += 0.01) CHECK(CALL(fmi2DoStep)(c, t, 0.01, fmi2True));
    if (strcmp(mode, "state") == 0) {
        fmi2FMUstate saved = NULL, back = NULL;
        size_t size = 0;
        CHECK(CALL(fmi2GetFMUstate)(c, &saved));
        CHECK(CALL(fmi2SerializedFMUstateSize)(c, saved, &size));
        fmi2Byte *bytes = malloc(size);
        CHECK(CALL(fmi2SerializeFMUstate)(c, saved, bytes, size));
        CHECK(CALL(fmi2DeSerializeFMUstate)(c, bytes, size, &back));
        CHECK(CALL(fmi2SetFMUstate)(c, back));
        free(bytes);
    }
    const fmi2ValueReference ref = vr;
    CHECK(CALL(fmi2GetReal)(c, &ref, 1, &q));
    CALL(fmi2Terminate)(c);
    CALL(fmi2FreeInstance)(c);
#else
    CHECK(CALL(fmi3EnterInitializationMode)(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
    CHECK(CALL(fmi3ExitInitializationMode)(c));
    for (int k = 0; k < 10; k++, t += 0.01) {
        fmi3Boolean a, b, e;
        double last;
        CHECK(CALL(fmi3DoStep)(c, t, 0.01, fmi3True, &a, &b, &e, &last));
    }
    if (strcmp(mode, "state") == 0) {
        fmi3FMUState saved = NULL, back = NULL;
        size_t size = 0;
        CHECK(CALL(fmi3GetFMUState)(c, &saved));
        CHECK(CALL(fmi3SerializedFMUStateSize)(c, saved, &size));
        fmi3Byte *bytes = malloc(size);
        CHECK(CALL(fmi3SerializeFMUState)(c, saved, bytes, size));
        CHECK(CALL(fmi3DeserializeFMUState)(c, bytes, size, &back));
        CHECK(CALL(fmi3SetFMUState)(c, back));
        free(bytes);
    }
    const fmi3ValueReference ref = vr;
    CHECK(CALL(fmi3GetFloat64)(c, &ref, 1, &q, 1));
    CALL(fmi3Terminate)(c);
    CALL(fmi3FreeInstance)(c);
#endif
    printf("q %%.17g\n", q);
    return 0;
}
"""


def build_c_master(folder, fmi: int):
    """The C master of `C_MASTER` for FMI `fmi`, compiled into folder (no
    libpython, no libm in it)."""
    import subprocess
    from pathlib import Path

    import fmpy
    source, master = Path(folder) / f"master{fmi}.c", Path(folder) / f"master{fmi}"
    source.write_text(C_MASTER % {"v": fmi})
    subprocess.run(["cc", f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-o", str(master), str(source)],
                   check=True)
    return master
