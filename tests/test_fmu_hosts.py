"""Both FMUs as co-simulation engineers' masters use them (issue 22): the
native FMU's sources built by hand, by a link of two FMUs and by fmpy's
cmake build, two of them in one process; times reported around short and
failed steps; inputs and serialized states a master gets wrong.

The native FMUs come from conftest (`native_fmus`); those of other
scenarios are exported here (a few seconds each)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

fmpy = pytest.importorskip("fmpy")

from fmpy import extract, read_model_description  # noqa: E402
from fmu_masters import Master, build_c_master, status  # noqa: E402

from drakesync.fmu import binary, native  # noqa: E402
from drakesync.native import NATIVE  # noqa: E402
from drakesync.scenario import load_scenario, read_raw  # noqa: E402

H = 0.01


def _cc(*words) -> subprocess.CompletedProcess:
    return subprocess.run(["cc", *map(str, words)], capture_output=True, text=True)


def _unzip(fmu: Path, folder: Path) -> Path:
    return Path(extract(str(fmu), str(folder)))


def _plain_build(unzipped: Path, fmi: int, *defines: str) -> Path:
    """The binary of `cc -shared -fPIC sources/*.c -lm` (no visibility
    flags: what a master's build gives), in place of the shipped one."""
    ident = next((unzipped / "binaries" / binary.PLATFORMS[fmi]).glob("*.so")).stem
    target = unzipped / "binaries" / binary.PLATFORMS[fmi] / f"{ident}.so"
    run = _cc("-shared", "-fPIC", "-O2", "-Wall", *defines, "-I", binary.headers(), "-o", target,
              *sorted((unzipped / "sources").glob("*.c")), "-lm")
    assert run.returncode == 0 and run.stderr == "", run.stderr
    return target


def _global_symbols(library: Path) -> list[str]:
    out = subprocess.run(["nm", "-D", "--defined-only", str(library)], capture_output=True, text=True).stdout
    return [line.split()[-1] for line in out.splitlines() if line.split()[1] in "TDBR"]


@pytest.fixture(scope="module")
def heavy_fmu(tmp_path_factory, paper_yaml, repo_root) -> tuple[Path, Path]:
    """(FMI 2 native FMU, scenario file) of the paper network with robot 2
    the heavier arm of tests/models (other arm terms than the paper's)."""
    folder = tmp_path_factory.mktemp("heavy")
    raw = read_raw(paper_yaml)
    raw["name"] = "heavy"
    raw["robots"][1]["model"] = str(repo_root / "tests" / "models" / "planar_2link_heavy.urdf")
    scenario_file = folder / "heavy.yaml"
    scenario_file.write_text(yaml.safe_dump(raw))
    return native.export_native_fmu(scenario_file, folder / "heavy.fmu", fmi=2), scenario_file


# --- item 1, 3: the sources --------------------------------------------------------

@pytest.mark.parametrize("fmi", [2, 3])
def test_sources_build_with_only_the_fmi_functions_global(native_fmus, fmi, tmp_path):
    """`cc sources/*.c` builds (included files are .inc/.h) and exports
    nothing but fmiN* (the engine's 19 functions were global)."""
    unzipped = _unzip(native_fmus[fmi], tmp_path)
    assert [p.name for p in (unzipped / "sources").glob("*.c")] == [f"fmi{fmi}_glue.c"]
    names = _global_symbols(_plain_build(unzipped, fmi))
    assert names and all(name.startswith(f"fmi{fmi}") for name in names), names


def _standard_fmi2_headers(folder: Path) -> Path:
    """fmpy's FMI headers with FMI 2.0's own rule for FMI2_FUNCTION_PREFIX
    (fmpy's copy of fmi2Functions.h adds no prefix)."""
    import shutil
    shutil.copytree(binary.headers(), folder)
    header = folder / "fmi2Functions.h"
    text = header.read_text()
    assert "#define fmi2FullName(name) name" in text
    header.write_text(text.replace("#define fmi2FullName(name) name", "#define fmi2Paste(a,b) a ## b\n"
                                   "#define fmi2PasteB(a,b) fmi2Paste(a,b)\n"
                                   "#define fmi2FullName(name) fmi2PasteB(FMI2_FUNCTION_PREFIX, name)"))
    return folder


def test_two_source_fmus_link_into_one_library(native_fmus, heavy_fmu, tmp_path):
    """Built with FMI2_FUNCTION_PREFIX, two FMUs' objects link together
    (19 multiple definitions before)."""
    headers = _standard_fmi2_headers(tmp_path / "headers")
    objects = []
    for prefix, fmu in (("paper_", native_fmus[2]), ("heavy_", heavy_fmu[0])):
        unzipped = _unzip(fmu, tmp_path / prefix)
        objects.append(tmp_path / f"{prefix}.o")
        run = _cc("-c", "-fPIC", "-O2", f"-DFMI2_FUNCTION_PREFIX={prefix}", "-I", headers,
                  "-o", objects[-1], unzipped / "sources" / "fmi2_glue.c")
        assert run.returncode == 0, run.stderr
    run = _cc("-shared", "-o", tmp_path / "both.so", *objects, "-lm")
    assert run.returncode == 0, run.stderr
    names = _global_symbols(tmp_path / "both.so")
    assert "paper_fmi2DoStep" in names and "heavy_fmi2DoStep" in names


_TWO_GLOBAL = """
import ctypes, json, sys
from fmu_masters import Q_NAMES, Master
paths = json.loads(sys.argv[1])
for p in paths:
    ctypes.CDLL(p["library"], mode=ctypes.RTLD_GLOBAL)
out = {}
for p in paths:
    m = Master(p["fmu"], 2, unzipped=p["folder"], keep_log=True)
    m.start()
    out[p["fmu"]] = m.run(2.0, 0.01, lambda t: [[0.0, 0.0], [5.0, 0.0], [0.0, 0.0]]).tolist()
    m.close()
print(json.dumps(out))
"""


def _push(t: float) -> np.ndarray:
    """5 N·m on robot 2's joint 1 (3, 2): without it the arm's terms cancel
    (q̈ = v̇_des where the controller's model is the arm) and no run shows
    which arm it integrates."""
    return np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 0.0]])


@pytest.mark.slow
def test_two_source_fmus_loaded_globally_run_their_own_arms(native_fmus, heavy_fmu, paper_yaml, tmp_path):
    """The paper FMU opened RTLD_GLOBAL first, then the heavier arms' FMU
    (both built from their sources without visibility flags): each equals
    its own scenario's native run (the heavy one ran the paper's arms)."""
    paths = []
    for fmu in (native_fmus[2], heavy_fmu[0]):
        unzipped = _unzip(fmu, tmp_path / fmu.stem)
        paths.append({"fmu": str(fmu), "folder": str(unzipped), "library": str(_plain_build(unzipped, 2))})
    run = subprocess.run([sys.executable, "-c", _TWO_GLOBAL, json.dumps(paths)], capture_output=True,
                         text=True, cwd=Path(__file__).parent)
    assert run.returncode == 0, run.stderr
    got = json.loads(run.stdout.splitlines()[-1])
    for fmu, scenario_file in ((native_fmus[2], paper_yaml), heavy_fmu):
        reference = NATIVE.run(load_scenario(scenario_file, overrides={"simulation.duration": 2.0}),
                               tau_ext=_push)
        assert np.max(np.abs(np.array(got[str(fmu)]) - reference.q[-1].ravel())) < 1e-12
    assert np.max(np.abs(np.subtract(*got.values()))) > 1e-4        # the arms differ


_NO_LIBM_HOST = r"""
#include <dlfcn.h>
#include <stdio.h>
int main(int argc, char **argv)
{
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { printf("%s\n", dlerror()); return 1; }
    printf("loaded %d\n", dlsym(lib, "fmi3DoStep") != NULL);
    return 0;
}
"""


@pytest.mark.slow
def test_cmake_build_with_the_documented_libm_flag_loads_without_libm(native_fmus, tmp_path):
    """fmpy's cmake build links no libm (FMI 2 cannot name it, fmpy ignores
    FMI 3's <Library name="m"/>): without the flag the documented way, a
    host without libm cannot load the binary; with it, it can."""
    from fmpy.build import build_platform_binary
    host = tmp_path / "host"
    (tmp_path / "host.c").write_text(_NO_LIBM_HOST)
    assert _cc("-o", host, tmp_path / "host.c").returncode == 0
    assert "libm" not in subprocess.run(["ldd", str(host)], capture_output=True, text=True).stdout
    results = {}
    for flag in (None, "-lm"):
        unzipped = _unzip(native_fmus[3], tmp_path / str(flag))
        library = next((unzipped / "binaries" / binary.PLATFORMS[3]).glob("*.so"))
        library.unlink()
        build_platform_binary(unzipped, build_dir=None,
                              cmake_options=None if flag is None else {"CMAKE_C_STANDARD_LIBRARIES": flag})
        results[flag] = subprocess.run([str(host), str(library)], capture_output=True, text=True)
    assert results[None].returncode == 1 and "undefined symbol" in results[None].stdout
    assert results["-lm"].returncode == 0 and results["-lm"].stdout.strip() == "loaded 1"


# --- item 2, 4: times -----------------------------------------------------------------

@pytest.mark.parametrize("kind", ["native", "diagram"])
@pytest.mark.parametrize("fmi", [2, 3])
def test_tiny_step_from_slightly_early_time_is_ok(fmus, native_fmus, kind, fmi):
    """At t = 0.01, doStep(0.01 − 5e-10, 1e-10) is OK in both FMUs (the
    native core's "target in the past" was reported as a divergence and
    poisoned the instance); the run goes on as one without it."""
    fmu = (native_fmus if kind == "native" else fmus)[fmi]
    reference = Master(fmu, fmi, keep_log=True)
    reference.start()
    q_ref = reference.run(0.2, H)
    reference.close()
    m = Master(fmu, fmi, keep_log=True)
    m.start()
    m.step(H)
    assert status(m.fmu.doStep, H - 5e-10, 1e-10) == 0
    assert not m.log
    m.t = H - 4e-10
    q = m.run(0.2, H)
    m.close()
    assert np.max(np.abs(q - q_ref)) < 1e-8


def _diverged_at(log) -> float:
    (found,) = [float(x) for _, text in log for x in re.findall(r"diverged at t = ([0-9.e+-]+) s", text)]
    return found


def _divergence_times(fmu: Path, fmi: int, torque: float) -> tuple[int, float, float, list]:
    """(status, lastSuccessfulTime, FMI 3's time (FMI 2: the former), log)
    of doStep(0, 0.1) with `torque` (N·m) on robot1.tau_ext[1]."""
    m = Master(fmu, fmi, keep_log=True)
    try:
        m.start()
        m.set("robot1.tau_ext[1]", torque)
        code, last = m.step_reporting(0.0, 0.1)
        time = m.time_variable() if fmi == 3 else last
        return code, last, time, m.log
    finally:
        m.close()


@pytest.mark.parametrize("fmi", [2, 3])
def test_last_successful_time_after_divergence_native(native_fmus, fmi):
    """robot1.tau_ext[1] = 1e7, doStep(0, 0.1): the core stops where it
    diverged (0.02 s); lastSuccessfulTime and FMI 3's time say so (0.1)."""
    code, last, time, log = _divergence_times(native_fmus[fmi], fmi, 1e7)
    assert code == 2
    assert last == time == pytest.approx(_diverged_at(log), abs=1e-12) and last < 0.05


@pytest.mark.parametrize("fmi", [2, 3])
def test_last_successful_time_after_divergence_diagram(fmus, fmi):
    """The Diagram FMU's outputs are at 0.1 s after the diverged step: so
    is its lastSuccessfulTime (it said 0.0).  1e6 N·m (1e7 takes the
    integrator 17 s to 0.1 s)."""
    code, last, time, log = _divergence_times(fmus[fmi], fmi, 1e6)
    assert code == 2
    assert last == time == pytest.approx(0.1, abs=1e-12) == pytest.approx(_diverged_at(log), abs=1e-12)


# --- item 14: serialized states ------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("fmi", [2, 3])
def test_diagram_fmu_refuses_corrupt_bytes_at_deserialize(fmus, fmi):
    """Random, truncated or corrupt bytes are an Error at deserialize (it
    said OK, the Error came at setFMUstate), as the native FMU; a real
    state still round-trips."""
    m = Master(fmus[fmi], fmi, keep_log=True)
    try:
        m.start()
        m.run(0.05, H)
        data = bytes(m.serialize(m.get_state()))
        rng = np.random.default_rng(3)
        for broken in (rng.bytes(len(data)), data[:-7], data[:40] + bytes([data[40] ^ 1]) + data[41:]):
            assert status(m.deserialize, broken) == 3
            assert "bytes refused" in m.log[-1][1], m.log[-1]
        q = m.run(0.1, H)
        replays = []
        for _ in range(2):              # a restore repeats itself; the run that saved, to the accuracy
            m.set_state(m.deserialize(data))
            m.t = 0.05
            replays.append(m.run(0.1, H))
        assert np.array_equal(*replays) and np.max(np.abs(replays[0] - q)) < 1e-6
    finally:
        m.close()


# --- items 9, 10, 12, 13: the Diagram FMU in a C master ----------------------------------

# glibc fills freed blocks with this byte: a read of a freed block (pythonfmu's
# interpreter state released twice at exit) then fails every time, not 2 runs in 4.
PERTURB = {"MALLOC_PERTURB_": "165"}
REPEATS = 20               # runs of the heap-at-exit case (issue 22 item 9) without drake
REPEATS_WITH_DRAKE = 20    # ... and with a whole run (1-1.5 s each; valgrind checks the cause once)


@pytest.fixture(scope="module")
def c_master(fmus, tmp_path_factory):
    """fmi -> run(mode, env, tool=()) of the C master (fmu_masters.C_MASTER)
    on an unzipped copy of the paper's Diagram FMU, under `tool` (valgrind)
    where given: (return code, stdout, stderr)."""
    folder = tmp_path_factory.mktemp("c_master")
    runners = {}
    for fmi, fmu in fmus.items():
        master, md = build_c_master(folder, fmi), read_model_description(str(fmu))
        unzipped = _unzip(fmu, folder / f"fmu{fmi}")
        library = next((unzipped / "binaries" / binary.PLATFORMS[fmi]).glob(
            f"{md.coSimulation.modelIdentifier}.so"))
        vr = {v.name: v.valueReference for v in md.modelVariables}["robot1.q[1]"]
        args = [str(master), str(library), (unzipped / "resources").as_uri(), md.guid, str(vr)]

        def run(mode: str, env: dict, args=args, tool=()) -> tuple[int, str, str]:
            try:
                done = subprocess.run([*tool, *args, mode], capture_output=True, text=True,
                                      env={**PERTURB, **env}, timeout=300)
            except subprocess.TimeoutExpired:
                pytest.fail(f"the C master ({mode}, {env}) does not exit")
            return done.returncode, done.stdout, done.stderr
        runners[fmi] = run
    return runners


def _q_after_10_steps(fmu: Path, fmi: int) -> float:
    m = Master(fmu, fmi, keep_log=True)
    m.start()
    q = m.run(0.1, H, names=["robot1.q[1]"])[0]
    m.close()
    return float(q)


@pytest.mark.slow
@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("path", [None, "/usr/bin:/bin"])
def test_c_master_in_a_bare_environment(fmus, c_master, fmi, path):
    """`env -i` (no LANG: the C locale; no PATH) or PATH=/usr/bin:/bin and
    only DRAKESYNC_FMU_PYTHON: the interpreter starts in UTF-8 mode with
    the environment's own standard library (pydrake's import failed with
    UnicodeDecodeError, the stdlib with "No module named '_struct'"); the
    run equals fmpy's."""
    env = {"DRAKESYNC_FMU_PYTHON": sys.prefix, **({"PATH": path} if path else {})}
    code, out, err = c_master[fmi]("run", env)
    assert code == 0, out[-2000:] + err[-2000:]
    (q,) = [float(line.split()[1]) for line in out.splitlines() if line.startswith("q ")]
    assert q == pytest.approx(_q_after_10_steps(fmus[fmi], fmi), abs=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("named, words", [
    (None, None), ("", None),
    ("/nonexistent/env", "names /nonexistent/env, which is not a Python environment"),
    ("/etc/passwd", "names /etc/passwd, which is not a Python environment"),
    ("base", "this FMU needs drake, not found"),
])
def test_c_master_without_a_usable_python_fails_with_one_line_and_exits(c_master, fmi, named, words):
    """DRAKESYNC_FMU_PYTHON unset, empty, not a Python environment, or one
    without drake: instantiation fails with the reason on stderr (whatever
    the logger) and the master exits (it hung after the line); without
    drake, REPEATS times without a heap error at exit (exit 134 in 2 of 4
    runs)."""
    env = {} if named is None else {"DRAKESYNC_FMU_PYTHON": sys.base_prefix if named == "base" else named}
    for _ in range(REPEATS if named == "base" else 1):
        code, out, err = c_master[fmi]("fail", env)
        assert code == 0 and "instance failed" in out, (code, out[-2000:], err[-2000:])
        if words is None:          # the loader's own libpython, or none on its path
            assert "no shared libpython" in err or "this FMU needs drake" in err, err
        else:
            assert words in err, err


@pytest.mark.slow
@pytest.mark.parametrize("fmi", [2, 3])
def test_c_master_freeing_the_instance_before_its_states_exits_cleanly(c_master, fmi):
    """A state saved, serialized, read back and restored, then the instance
    freed with both states left (legal): the master exits 0,
    REPEATS_WITH_DRAKE times (heap corruption at exit 4 runs in 4 before)."""
    for _ in range(REPEATS_WITH_DRAKE):
        code, out, err = c_master[fmi]("state", {"DRAKESYNC_FMU_PYTHON": sys.prefix, "LANG": "C.UTF-8"})
        assert code == 0 and "q " in out, (code, out[-2000:], err[-2000:])


# --- item 6: NaN and inf inputs -----------------------------------------------------------

@pytest.mark.parametrize("kind", ["native", "diagram"])
@pytest.mark.parametrize("fmi", [2, 3])
def test_nonfinite_input_is_one_discard_and_the_instance_recovers(fmus, native_fmus, kind, fmi):
    """NaN, then inf, on a torque input: each doStep a Discard with one log
    line naming it, nothing stepped; once finite the instance steps on
    (the Diagram FMU gave an Error with a traceback and was dead after)."""
    m = Master((native_fmus if kind == "native" else fmus)[fmi], fmi, keep_log=True)
    try:
        m.start()
        m.step(H)
        before = m.get(["robot1.q[1]", "robot2.q[1]"])
        for bad in (float("nan"), float("inf"), -float("inf")):
            m.set("robot2.tau_ext[1]", bad)
            logged = len(m.log)
            assert status(m.fmu.doStep, m.t, H) == 2
            assert len(m.log) == logged + 1 and f"input robot2.tau_ext[1] is {bad!r}" in m.log[-1][1]
            assert np.array_equal(m.get(["robot1.q[1]", "robot2.q[1]"]), before)
        m.set("robot2.tau_ext[1]", 0.0)
        q = m.run(0.1, H)
        assert np.isfinite(q).all() and not np.array_equal(q[[0, 2]], before)
    finally:
        m.close()


def test_export_refuses_a_python_that_is_no_environment(paper_yaml, tmp_path):
    """`export-fmu --python /nonexistent/env` recorded the path unchecked."""
    from drakesync.errors import UsageError
    from drakesync.fmu.export import export_fmu
    for bad in ("/nonexistent/env", "/etc/passwd"):
        with pytest.raises(UsageError, match=f"--python {bad}: not a Python environment"):
            export_fmu(paper_yaml, tmp_path / "x.fmu", python_environment=bad)
    assert not (tmp_path / "x.fmu").exists()


@pytest.mark.slow
@pytest.mark.parametrize("fmi", [2, 3])
def test_no_invalid_read_at_exit_under_valgrind(c_master, fmi):
    """valgrind's memcheck on a C master whose instantiation fails (no
    drake): no error (pythonfmu's finalizePythonInterpreter read the block
    its static destructor had freed)."""
    import shutil
    if shutil.which("valgrind") is None:
        pytest.skip("valgrind is not installed")
    env = {"DRAKESYNC_FMU_PYTHON": sys.base_prefix, "LANG": "C.UTF-8"}
    code, out, err = c_master[fmi]("fail", env, tool=("valgrind", "-q", "--error-exitcode=99"))
    assert code == 0 and "instance failed" in out, err[-3000:]


# --- item 8: ranges ------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["native", "diagram"])
@pytest.mark.parametrize("fmi", [2, 3])
def test_parameters_with_a_range_carry_min_and_max(fmus, native_fmus, kind, fmi):
    """The loader's ranges in the model description (masters check them
    before exit-initialization); fmpy's validation stays clean."""
    from fmpy.validation import validate_fmu
    fmu = (native_fmus if kind == "native" else fmus)[fmi]
    md = {v.name: v for v in read_model_description(str(fmu)).modelVariables}
    expected = {"communication.loss": ("0.0", "1.0"), "communication.jitter": ("0", "10000"),
                "communication.seed": ("0", str(2**31 - 1)), "communication.delay": ("0.0", None),
                "network.weights_1_2": ("0.0", None), "robot1.kp": ("0.0", None),
                "gains.lambda": ("0.0", None)}
    for name, (low, high) in expected.items():
        assert (md[name].min, md[name].max) == (low, high), name
    assert md["robot1.tau_ext[1]"].min is None and md["external_trajectory"].min is None
    assert validate_fmu(str(fmu)) == []


# --- item 5: initial unknowns ----------------------------------------------------------------

@pytest.mark.parametrize("kind", ["native", "diagram"])
@pytest.mark.parametrize("fmi", [2, 3])
def test_initial_unknowns_claim_no_false_independence(fmus, native_fmus, kind, fmi):
    """In Initialization Mode robot1.tau[1] follows robot1.kp (−160.58 at
    kp = 18, −324.23 at 100): the initial unknowns carry no
    `dependencies=""` (no known) any more; the outputs keep it (doStep only)."""
    fmu = (native_fmus if kind == "native" else fmus)[fmi]
    md = read_model_description(str(fmu))
    assert md.initialUnknowns and all(u.dependencies is None for u in md.initialUnknowns)
    assert md.outputs and all(u.dependencies == [] for u in md.outputs)
    m = Master(fmu, fmi, keep_log=True)
    try:
        m.enter()
        taus = [m.get(["robot1.tau[1]"])[0]]
        m.set("robot1.kp", 100.0)
        taus.append(m.get(["robot1.tau[1]"])[0])
    finally:
        m.close()
    assert taus == pytest.approx([-160.58, -324.23], abs=0.01)


# --- item 7: lossy links past the bundled duration without a stop time ------------------------

@pytest.mark.parametrize("kind", ["native", "diagram"])
@pytest.mark.parametrize("fmi", [2, 3])
def test_horizon_draws_the_schedule_past_the_bundled_duration(fmus, native_fmus, kind, fmi):
    """Loss 0.3 and no stop time (libcosimpy, ecospy): a doStep past the
    bundled 30 s is refused naming communication.horizon; with the horizon
    at 35 s the same run goes on."""
    fmu = (native_fmus if kind == "native" else fmus)[fmi]
    for horizon, expected in ((None, 3), (35.0, 0)):
        m = Master(fmu, fmi, keep_log=True)
        try:
            extra = {} if horizon is None else {"communication.horizon": horizon}
            m.start(29.5, **{"communication.loss": 0.3, **extra})
            m.step(0.5)
            assert status(m.fmu.doStep, 30.0, 0.5) == expected
            m.t = 30.5
            if expected:
                assert "ends at t = 30.01 s" in m.log[-1][1] and "communication.horizon" in m.log[-1][1]
            else:
                assert np.isfinite(m.run(31.0, 0.5)).all()
        finally:
            m.close()


# --- item 11: two instances of one Diagram FMU file in ecospy ----------------------------------

_ECOSPY_TWO = """
import json, sys
from ecospy import EcosSimulation, EcosSimulationStructure
structure = EcosSimulationStructure()
structure.add_model("A", sys.argv[1])
structure.add_model("B", sys.argv[1])
with EcosSimulation(structure=structure, step_size=0.01) as sim:
    sim.set_real("B::communication.delay", 0.2)
    sim.init()
    sim.step(30)
    print(json.dumps([sim.get_real(f"{x}::{name}") for x in "AB"
                      for name in ("robot1.q[1]", "communication.delay")]))
    sim.terminate()
"""


@pytest.mark.slow
@pytest.mark.parametrize("fmi", [2, 3])
def test_two_instances_of_one_file_in_ecospy(fmus, fmi):
    """ecos calls one instance through another copy of the binary: B read
    A's values (`B::communication.delay` gave A's robot1.q[1]) while the
    wrapper looked its instances up in a table of its own.  Each equals a
    lone fmpy instance with its delay."""
    pytest.importorskip("ecospy")
    run = subprocess.run([sys.executable, "-c", _ECOSPY_TWO, str(fmus[fmi])], capture_output=True, text=True,
                         timeout=600)
    if run.returncode != 0 and "libtbb" in run.stderr:
        pytest.skip("ecospy needs libtbb12")
    assert run.returncode == 0, run.stderr[-2000:]
    qa, delay_a, qb, delay_b = json.loads(run.stdout.splitlines()[-1])
    assert (delay_a, delay_b) == (0.5, 0.2)
    for q, delay in ((qa, 0.5), (qb, 0.2)):
        m = Master(fmus[fmi], fmi, keep_log=True)
        m.start(**{"communication.delay": delay})
        assert q == m.run(0.3, H, names=["robot1.q[1]"])[0]
        m.close()


@pytest.mark.parametrize("kind", ["native", "diagram"])
@pytest.mark.parametrize("value", [float("nan"), -1.0])
def test_a_horizon_that_is_no_time_is_refused(fmus, native_fmus, kind, value):
    """communication.horizon NaN or negative: an Error at exit-initialization
    with one line, in both FMUs."""
    m = Master((native_fmus if kind == "native" else fmus)[2], 2, keep_log=True)
    try:
        m.enter(**{"communication.horizon": value})
        assert status(m.fmu.exitInitializationMode) == 3
        assert f"communication.horizon: must be a finite time >= 0 s, got {value!r}" in m.log[-1][1]
    finally:
        m.close()


def test_the_diagram_fmus_runtime_imports_only_what_its_host_needs():
    """The bundled drakesync runs on a host with drake, numpy and scipy
    only: its runtime (and the slave's host module) imports none of
    drakesync's other dependencies (a module-level tqdm import broke every
    clean-venv host)."""
    code = ("import sys, drakesync.fmu.runtime, drakesync.fmu.description; "
            "print(' '.join(sorted({m.split('.')[0] for m in sys.modules})))")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    loaded = set(run.stdout.split())
    assert not loaded & {"tqdm", "matplotlib", "dask", "distributed", "numba", "pyarrow", "fmpy"}, loaded


_TWO_INSTANCE_SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" name="two" version="1.0">
  <ssd:System name="two">
    <ssd:Elements>
      <ssd:Component name="A" source="resources/paper.fmu"/>
      <ssd:Component name="B" source="resources/paper.fmu"/>
    </ssd:Elements>
  </ssd:System>
</ssd:SystemStructureDescription>
"""


@pytest.mark.slow
def test_ecos_command_line_runs_an_ssp_of_two_instances_of_one_file(fmus, tmp_path):
    """ecos's command line on an SSP with two components of one Diagram FMU
    (it segfaulted at initialization): exit 0, A and B the same numbers."""
    import csv
    import os
    import stat
    import zipfile
    ecospy = pytest.importorskip("ecospy")
    ecos = Path(ecospy.__file__).parent / "binaries" / "ecos"
    if not ecos.is_file():
        pytest.skip("ecospy ships no ecos program here")
    ecos.chmod(ecos.stat().st_mode | stat.S_IXUSR)
    ssp = tmp_path / "two.ssp"
    with zipfile.ZipFile(ssp, "w") as z:
        z.writestr("SystemStructure.ssd", _TWO_INSTANCE_SSD)
        z.write(fmus[2], "resources/paper.fmu")
    env = {**os.environ, "DRAKESYNC_FMU_PYTHON": sys.prefix}
    command = [str(ecos), "simulate", "--path", str(ssp), "--stopTime", "0.205", "--stepSize", "0.01"]
    run = subprocess.run(command, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=300)
    if "libtbb" in run.stderr:
        pytest.skip("ecos needs libtbb12")
    assert run.returncode == 0, (run.stdout + run.stderr)[-2000:]
    with (tmp_path / "two.csv").open() as f:
        rows = [[cell.strip() for cell in row] for row in csv.reader(f)]
    columns = {name: k for k, name in enumerate(rows[0])}
    a, b = columns["A::robot1.q[1][REAL]"], columns["B::robot1.q[1][REAL]"]
    assert len(rows) > 20 and all(row[a] == row[b] for row in rows[1:])


@pytest.mark.slow
def test_a_step_off_the_period_grid_in_fmpys_command_line_exits_cleanly(fmus, tmp_path):
    """Issue 22 item 9: `fmpy simulate x.fmu --step-size 0.015` (a step that
    is not a multiple of h) aborted at exit with "corrupted double-linked
    list" (exit 134); REPEATS runs, each exits 0 with its results."""
    fmpy_cli = Path(sys.executable).with_name("fmpy")
    for k in range(REPEATS):
        out = tmp_path / f"out{k}.csv"
        run = subprocess.run([str(fmpy_cli), "simulate", str(fmus[2]), "--stop-time", "0.06",
                              "--step-size", "0.015", "--output-file", str(out)],
                             capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, (k, run.returncode, run.stderr[-2000:])
        assert len(out.read_text().splitlines()) > 2
