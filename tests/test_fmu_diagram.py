"""The Diagram FMU as a co-simulation engineer tries it (issue 13) and its
packaging (issue 11): start time, errors as errors, call sequence, initial
outputs, description, side-effect-free saving, portability, the wheel.

FMUs of diagrams/paper.yaml at accuracy 1e-4, built once per module; runs
are short (≤ 1 s simulated)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from paths import PAPER, REPO_ROOT

fmpy = pytest.importorskip("fmpy")
pytest.importorskip("pythonfmu")
pytest.importorskip("pythonfmu3")

from fmpy import extract, read_model_description  # noqa: E402
from fmu_masters import Q_NAMES, Master, status  # noqa: E402

from drakesync.diagram import build_network  # noqa: E402
from drakesync.engines.diagram import make_simulator  # noqa: E402
from drakesync.scenario import load_scenario  # noqa: E402

EXPORT = {"simulation.integrator.accuracy": 1e-4}   # as the `fmus` fixture (conftest.py)
H = 0.01




def _direct(t0: float, t1: float) -> np.ndarray:
    """q (6,) at t1 of a direct run started at t0 (s), advanced every 10 ms."""
    net = build_network(load_scenario(PAPER, overrides=EXPORT), logging=False)
    simulator = make_simulator(net)
    context = simulator.get_mutable_context()
    context.SetTime(t0)
    simulator.Initialize()
    for k in range(1, int(round((t1 - t0) / H)) + 1):
        simulator.AdvanceTo(t0 + k * H)
    return np.concatenate([p.GetPositions(p.GetMyContextFromRoot(context)) for p in net.plants])


# --- item 1 ----------------------------------------------------------------

def test_start_time_honoured_by_both_versions(fmus):
    """Start 5 s: both versions equal a direct run started at 5 s (1e-9),
    and q_d(5) = sin 5 (paper.yaml's sine)."""
    reference = _direct(5.0, 5.5)
    for fmi, path in fmus.items():
        r = fmpy.simulate_fmu(str(path), start_time=5.0, stop_time=5.5, output_interval=H,
                              output=Q_NAMES + ["q_d[1]"])
        assert r["q_d[1]"][0] == pytest.approx(np.sin(5.0), abs=1e-12), fmi
        q = np.array([r[name][-1] for name in Q_NAMES])
        assert np.max(np.abs(q - reference)) < 1e-9, fmi
    assert abs(reference[0] - _direct(0.0, 0.5)[0]) > 1e-2


# --- item 2 ----------------------------------------------------------------

@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("name, value", [("communication.delay", -0.1), ("communication.delay", 0.005),
                                         ("gains.lambda", float("nan")), ("robot2.kp", -1.0),
                                         ("communication.delay", 1e6)])     # item 5: memory estimate
def test_refused_parameter_is_an_error_at_exit_initialization(fmus, fmi, name, value):
    m = Master(fmus[fmi], fmi)
    try:
        m.enter()
        m.set(name, value)
        assert status(m.fmu.exitInitializationMode) == 3
        assert status(m.fmu.doStep, 0.0, H) == 3
    finally:
        m.close()


def test_fmpy_command_line_exits_nonzero_with_the_reason(fmus):
    fmpy_cli = Path(sys.executable).with_name("fmpy")
    run = subprocess.run([str(fmpy_cli), "simulate", str(fmus[2]), "--stop-time", "0.1",
                          "--start-values", "communication.delay", "-0.1"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode != 0
    assert "communication.delay: must be non-negative" in run.stdout + run.stderr


# --- item 3 ----------------------------------------------------------------

@pytest.mark.parametrize("fmi", [2, 3])
def test_call_sequence_is_checked(fmus, fmi):
    m = Master(fmus[fmi], fmi)
    try:
        m.enter()
        m.fmu.exitInitializationMode()
        assert status(m.fmu.doStep, 0.0, H) == 0
        assert status(m.fmu.doStep, 0.0, H) == 3              # backwards
        assert status(m.fmu.doStep, 0.05, H) == 3             # a gap
        assert status(m.set, "communication.delay", 0.3) == 3  # fixed after initialization
        assert status(m.fmu.doStep, H, H) == 0                # the instance is unharmed
        assert status(m.deserialize, b"{not json") == 3           # refused at once (issue 22)
        assert status(m.fmu.doStep, 2 * H, H) == 0
    finally:
        m.close()


# --- item 4 ----------------------------------------------------------------

@pytest.mark.parametrize("fmi", [2, 3])
def test_outputs_read_initial_values_before_and_after_failed_initialization(fmus, fmi):
    q0 = _direct(0.0, 0.0)
    m = Master(fmus[fmi], fmi)
    try:
        m.enter()
        assert np.array_equal(m.get(Q_NAMES), q0)
        m.set("communication.delay", -0.1)
        assert status(m.fmu.exitInitializationMode) == 3
        assert np.array_equal(m.get(Q_NAMES), q0)
        assert m.get(["robot1.tau[1]"])[0] != 0.0
    finally:
        m.close()


# --- items 8, 9, 10 --------------------------------------------------------

@pytest.mark.parametrize("fmi", [2, 3])
def test_description_units_dependencies_tool(fmus, fmi):
    from importlib.metadata import version
    md = read_model_description(str(fmus[fmi]))
    units = {u.name for u in md.unitDefinitions}
    assert {"rad", "rad/s", "rad/s2", "N.m", "s", "1/s"} <= units
    by_name = {v.name: v for v in md.modelVariables}
    assert by_name["robot1.q[1]"].unit == "rad" and by_name["robot2.tau[2]"].unit == "N.m"
    assert by_name["communication.delay"].unit == "s" and by_name["gains.lambda"].unit == "1/s"
    assert all(v.unit for v in md.modelVariables if v.type in ("Real", "Float64"))
    assert md.outputs and all(u.dependencies == [] for u in md.outputs)
    assert md.generationTool.startswith(f"drakesync {version('drakesync')}")
    assert md.version == version("drakesync")
    assert md.defaultExperiment.tolerance == "0.0001"
    assert by_name["network.weights_1_2"].description.startswith("coupling weight K_12 = K_21")


def test_fmutool_check_passes_on_both_versions(fmus):
    fmutool = Path(sys.executable).with_name("fmutool")
    if not fmutool.is_file():
        pytest.skip("fmu-manipulation-toolbox is not installed")
    for fmi, path in fmus.items():
        run = subprocess.run([str(fmutool), "-input", str(path), "-check"],
                             capture_output=True, text=True, timeout=300)
        out = run.stdout + run.stderr
        assert run.returncode == 0, out[-3000:]
        assert f"seems to be compliant with FMI-{fmi}.0" in out, out[-3000:]
        assert f"No semantic error against the FMI-{fmi} standard" in out, out[-3000:]


# --- item 11 ---------------------------------------------------------------

@pytest.mark.parametrize("fmi", [2, 3])
def test_saving_state_has_no_side_effect(fmus, fmi):
    """A master that saves the state at every step gets the numbers of one
    that never saves, exactly."""
    runs = []
    for save in (False, True):
        m = Master(fmus[fmi], fmi)
        try:
            m.enter()
            m.fmu.exitInitializationMode()
            for k in range(50):
                if save:
                    m.get_state()
                m.fmu.doStep(k * H, H)
            runs.append(m.get(Q_NAMES + ["robot1.e2[1]"]))
        finally:
            m.close()
    assert np.array_equal(runs[0], runs[1])


# --- items 6, 7: portability -----------------------------------------------

def test_fmu_holds_no_exporter_path_and_no_windows_binary(fmus):
    forbidden = [str(REPO_ROOT).encode(), sys.prefix.encode()]
    for fmi, path in fmus.items():
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
            assert "resources/drakesync/fmu/runtime.py" in names
            assert not [n for n in names if n.startswith("binaries/") and "win" in n], names
            for name in names:
                data = z.read(name)
                assert not any(f in data for f in forbidden), (fmi, name)


def test_sys_path_restored_after_free(fmus):
    before = list(sys.path)
    for fmi, path in fmus.items():
        fmpy.simulate_fmu(str(path), stop_time=0.05, output_interval=H)
        import gc
        gc.collect()
        assert sys.path == before, fmi


def _pins() -> list[str]:
    """The packages a host needs, at the exporting environment's versions."""
    from importlib.metadata import version
    return [f"{name}=={version(name)}" for name in ("drake", "fmpy", "numpy", "scipy")]


@pytest.fixture(scope="session")
def clean_venv(pytestconfig) -> Path:
    """A plain venv (no system site-packages) with drake, fmpy, numpy and
    scipy installed by pip from the project's index, and no drakesync: built
    once (about 2 min here) into the pytest cache and reused while the pins
    stay the same.  Skips with pip's last line where it cannot install."""
    folder = pytestconfig.cache.mkdir("fmu_clean_venv")
    marker, python = folder / "venv.ok", folder / "venv" / "bin" / "python"
    pins = " ".join(_pins())
    if marker.is_file() and marker.read_text() == pins and python.is_file():
        return python
    shutil.rmtree(folder / "venv", ignore_errors=True)
    subprocess.run([sys.executable, "-m", "venv", str(folder / "venv")], check=True)
    run = subprocess.run([str(python), "-m", "pip", "install", "-q", *pins.split()],
                         capture_output=True, text=True, timeout=1800)
    if run.returncode != 0:
        lines = [line for line in run.stderr.splitlines() if "WARNING" not in line] or ["no output"]
        pytest.skip(f"cannot install {pins} into a clean venv: {lines[-1]}")
    marker.write_text(pins)
    return python


def _site_packages(python: Path) -> Path:
    return next(python.parent.parent.glob("lib/python*/site-packages"))


def _in_clean_venv(python: Path, code: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    """Runs `code` in the venv of `python` from `cwd`, without PYTHONPATH and
    the exporter's DRAKESYNC_FMU_PYTHON."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "DRAKESYNC_FMU_PYTHON")}
    return subprocess.run([str(python), "-c", code, *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300, env=env)


@pytest.mark.slow
def test_runs_in_a_clean_venv_without_drakesync(fmus, clean_venv, tmp_path):
    """Both versions in fmpy in the clean venv: the direct run's q at 1 s (1e-9)."""
    assert _in_clean_venv(clean_venv, "import drakesync", cwd=tmp_path).returncode != 0
    script = ("import sys, fmpy, json; names = json.loads(sys.argv[2]);"
              " r = fmpy.simulate_fmu(sys.argv[1], stop_time=1.0, output_interval=0.01, output=names);"
              " print(json.dumps([float(r[n][-1]) for n in names]))")
    reference = _direct(0.0, 1.0)
    for fmi, path in fmus.items():
        run = _in_clean_venv(clean_venv, script, str(path), json.dumps(Q_NAMES), cwd=tmp_path)
        assert run.returncode == 0, run.stderr[-2000:]
        q = np.array(json.loads(run.stdout.strip().splitlines()[-1]))
        assert np.max(np.abs(q - reference)) < 1e-9, fmi


def test_missing_drake_is_one_line_not_a_crash(fmus, clean_venv, tmp_path):
    """The clean venv less drake (its other packages linked in): both
    versions fail to instantiate with the one line naming drake, as an
    exception of fmpy, not a signal."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    site = _site_packages(venv / "bin" / "python")
    for entry in _site_packages(clean_venv).iterdir():
        if not entry.name.lower().startswith(("pydrake", "drake")):
            (site / entry.name).symlink_to(entry)
    code = "import sys, fmpy; fmpy.simulate_fmu(sys.argv[1], stop_time=0.1)"
    for fmi, path in fmus.items():
        run = _in_clean_venv(venv / "bin" / "python", code, str(path), cwd=tmp_path)
        assert run.returncode == 1, (fmi, run.returncode, run.stderr[-2000:])
        out = run.stdout + run.stderr
        assert "this FMU needs drake, not found; name a Python environment with drake==1.51.1" in out, out


# --- issue 11: the wheel ---------------------------------------------------

def test_wheel_carries_what_export_fmu_needs(tmp_path):
    run = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", str(tmp_path),
                          str(REPO_ROOT)], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    (wheel,) = tmp_path.glob("drakesync-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for name in ("fmu/export.py", "fmu/runtime.py", "fmu/variables.py", "fmu/binary.py", "fmu/description.py",
                 "fmu/slave/slave_fmi2.py", "fmu/slave/slave_fmi3.py", "fmu/slave/drakesync_fmu_host.py",
                 "fmu/slave/wrapper_common.c", "fmu/slave/wrapper_fmi2.c", "fmu/slave/wrapper_fmi3.c",
                 "models/planar_2link.urdf"):
        assert f"drakesync/{name}" in names, name


# --- a C master exits after a failed instantiation ---------------------------

_C_MASTER = r"""
#include <dlfcn.h>
#include <stdio.h>
#include "fmi%(v)sFunctions.h"
/* master BINARY RESOURCES_URI TOKEN: an instantiation that fails, a free, an exit. */
#if %(v)s == 2
static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...) {
    (void)e; (void)n; fprintf(stderr, "[%%d] %%s: %%s\n", (int)s, c, m);
}
#else
static void logger(fmi3InstanceEnvironment e, fmi3Status s, fmi3String c, fmi3String m) {
    (void)e; fprintf(stderr, "[%%d] %%s: %%s\n", (int)s, c, m);
}
#endif
int main(int argc, char **argv) {
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    void *c;
    if (argc != 4 || lib == NULL) return 2;
#if %(v)s == 2
    static fmi2CallbackFunctions functions = {logger, NULL, NULL, NULL, NULL};
    c = ((fmi2InstantiateTYPE *)dlsym(lib, "fmi2Instantiate"))("net", fmi2CoSimulation, argv[3], argv[2],
                                                              &functions, fmi2False, fmi2False);
    if (c != NULL) ((fmi2FreeInstanceTYPE *)dlsym(lib, "fmi2FreeInstance"))(c);
#else
    c = ((fmi3InstantiateCoSimulationTYPE *)dlsym(lib, "fmi3InstantiateCoSimulation"))(
        "net", argv[3], argv[2], fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, NULL, logger, NULL);
    if (c != NULL) ((fmi3FreeInstanceTYPE *)dlsym(lib, "fmi3FreeInstance"))(c);
#endif
    printf("instance %%s\n", c == NULL ? "failed" : "made");
    return c == NULL ? 0 : 1;
}
"""


@pytest.mark.parametrize("fmi", [2, 3])
def test_c_master_exits_after_a_failed_instantiation(fmus, fmi, tmp_path):
    """A C master whose instantiation fails (its resources folder is
    missing) frees and exits within 20 s: no GIL left held for the
    interpreter's thread to wait on at exit."""
    compiler = shutil.which("cc")
    if compiler is None:
        pytest.skip("no C compiler")
    source, master = tmp_path / "master.c", tmp_path / "master"
    source.write_text(_C_MASTER % {"v": fmi})
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run([compiler, f"-I{headers}", "-o", str(master), str(source), "-ldl"], check=True)
    md = read_model_description(str(fmus[fmi]))
    folder = Path(extract(str(fmus[fmi]), str(tmp_path / "unzipped")))
    identifier = md.coSimulation.modelIdentifier
    (binary,) = [p for p in (folder / "binaries").glob("*/*") if p.name.startswith(identifier)]
    missing = (tmp_path / "missing").as_uri()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["DRAKESYNC_FMU_PYTHON"] = sys.prefix
    try:
        run = subprocess.run([str(master), str(binary), missing, md.guid], capture_output=True, text=True,
                             timeout=20, env=env)
    except subprocess.TimeoutExpired:
        pytest.fail(f"FMI {fmi}: the C master hangs at exit after a failed instantiation")
    assert run.returncode == 0 and "instance failed" in run.stdout, (run.returncode, run.stderr[-2000:])
