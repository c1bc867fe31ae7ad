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

from fmpy import extract  # noqa: E402
from fmu_masters import Master, status  # noqa: E402

from drakesync.fmu import binary, native  # noqa: E402
from drakesync.scenario import read_raw  # noqa: E402

H = 0.01


def _cc(*words) -> subprocess.CompletedProcess:
    return subprocess.run(["cc", *map(str, words)], capture_output=True, text=True)


def _unzip(fmu: Path, folder: Path) -> Path:
    return Path(extract(str(fmu), str(folder)))


def _plain_build(unzipped: Path, fmi: int, *defines: str) -> Path:
    """The binary of `cc -shared -fPIC sources/*.c -lm` (no visibility
    flags: what a master's build gives), in place of the shipped one."""
    ident = next((unzipped / "binaries" / native.PLATFORMS[fmi]).glob("*.so")).stem
    target = unzipped / "binaries" / native.PLATFORMS[fmi] / f"{ident}.so"
    run = _cc("-shared", "-fPIC", "-O2", "-Wall", *defines, "-I", binary._headers(), "-o", target,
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
    shutil.copytree(binary._headers(), folder)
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
def test_two_source_fmus_loaded_globally_run_their_own_arms(native_fmus, heavy_fmu, tmp_path):
    """The paper FMU opened RTLD_GLOBAL first, then the heavier arms' FMU
    (both built from their sources without visibility flags): each equals
    its shipped binary run alone (the heavy one ran the paper's arms)."""
    paths = []
    for fmu in (native_fmus[2], heavy_fmu[0]):
        unzipped = _unzip(fmu, tmp_path / fmu.stem)
        paths.append({"fmu": str(fmu), "folder": str(unzipped), "library": str(_plain_build(unzipped, 2))})
    run = subprocess.run([sys.executable, "-c", _TWO_GLOBAL, json.dumps(paths)], capture_output=True,
                         text=True, cwd=Path(__file__).parent)
    assert run.returncode == 0, run.stderr
    got = json.loads(run.stdout.splitlines()[-1])
    for fmu in (native_fmus[2], heavy_fmu[0]):
        alone = Master(fmu, 2, keep_log=True)
        alone.start()
        reference = alone.run(2.0, 0.01, _push)
        alone.close()
        assert np.max(np.abs(np.array(got[str(fmu)]) - reference)) < 1e-12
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
        library = next((unzipped / "binaries" / native.PLATFORMS[3]).glob("*.so"))
        library.unlink()
        build_platform_binary(unzipped, build_dir=None,
                              cmake_options=None if flag is None else {"CMAKE_C_STANDARD_LIBRARIES": flag})
        results[flag] = subprocess.run([str(host), str(library)], capture_output=True, text=True)
    assert results[None].returncode == 1 and "undefined symbol" in results[None].stdout
    assert results["-lm"].returncode == 0 and results["-lm"].stdout.strip() == "loaded 1"


# --- item 2, 4: times -----------------------------------------------------------------

@pytest.mark.parametrize("fmi", [2, 3])
def test_tiny_step_from_slightly_early_time_is_ok(native_fmus, fmi):
    """At t = 0.01, doStep(0.01 − 5e-10, 1e-10) is OK (the core's "target
    in the past" was reported as a divergence and poisoned the instance);
    the run goes on as one without it."""
    reference = Master(native_fmus[fmi], fmi, keep_log=True)
    reference.start()
    q_ref = reference.run(0.2, H)
    reference.close()
    m = Master(native_fmus[fmi], fmi, keep_log=True)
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


def _divergence_times(fmu: Path, fmi: int) -> tuple[int, float, float, list]:
    m = Master(fmu, fmi, keep_log=True)
    try:
        m.start()
        m.set("robot1.tau_ext[1]", 1e7)
        code, last = m.step_reporting(0.0, 0.1)
        time = m.time_variable() if fmi == 3 else last
        return code, last, time, m.log
    finally:
        m.close()


@pytest.mark.parametrize("fmi", [2, 3])
def test_last_successful_time_after_divergence_native(native_fmus, fmi):
    """robot1.tau_ext[1] = 1e7, doStep(0, 0.1): the core stops where it
    diverged (0.02 s); lastSuccessfulTime and FMI 3's time say so (0.1)."""
    code, last, time, log = _divergence_times(native_fmus[fmi], fmi)
    assert code == 2
    assert last == time == pytest.approx(_diverged_at(log), abs=1e-12) and last < 0.05


@pytest.mark.slow
@pytest.mark.parametrize("fmi", [2, 3])
def test_last_successful_time_after_divergence_diagram(fmus, fmi):
    """The Diagram FMU's outputs are at 0.1 s after the diverged step: so
    is its lastSuccessfulTime (it said 0.0)."""
    code, last, time, log = _divergence_times(fmus[fmi], fmi)
    assert code == 2
    assert last == time == pytest.approx(0.1, abs=1e-12) == pytest.approx(_diverged_at(log), abs=1e-12)
