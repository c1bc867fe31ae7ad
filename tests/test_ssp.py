"""The network composed robot by robot in SSP 1.0 (`drakesync export-ssp`,
drakesync/fmu/ssp): the composed run in FMPy's SSP runner, libcosim and
ecos equals `simulate --engine native` (docs/specification.md's run), the
archive's structure, and the refusals at export.

SSPs are exported once per module; the 30 s grid is slow."""

from __future__ import annotations

import importlib
import importlib.resources
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fmpy")

LOSSY = {"communication.loss": 0.3, "communication.jitter": 2, "communication.seed": 5}
SCENARIOS = {"paper": ("paper.yaml", {}), "ring5": ("ring5.yaml", {}), "lossy": ("paper.yaml", LOSSY),
             "paper3": ("paper.yaml", {}),                 # paper3: FMI 3 parts
             "local": ("paper_local.yaml", {}),
             "model error": ("paper.yaml", {"controller_model.mass_scale": 1.3}),
             "directed": ("paper.yaml", {"network.weights": [[0, 0, 0], [0.5, 0, 0], [0, 0.5, 0]],
                                         "communication.jitter": 1})}      # a leader chain 1 -> 2 -> 3
MASTERS = ("fmpy", "libcosim", "ecos", "container")      # container: fmucontainer's FMU in fmpy
BOUND = 1e-9          # rad: the "exactly the same network"


@pytest.fixture(scope="module")
def examples(repo_root):
    """fmu/'s SSP scripts (run_ssp_*, ssp_common), imported from there."""
    folder = str(repo_root / "fmu")
    sys.path.insert(0, folder)
    try:
        yield {name: importlib.import_module(name)
               for name in ("ssp_common", "run_ecos", *(f"run_ssp_{m}" for m in MASTERS))}
    finally:
        sys.path.remove(folder)


@pytest.fixture(scope="module")
def ssps(tmp_path_factory, diagrams_dir):
    """name -> (SSP path, scenario file, overrides), exported on first use."""
    from drakesync.fmu.ssp import export_ssp

    folder = tmp_path_factory.mktemp("ssp")
    made = {}

    def get(name: str):
        if name not in made:
            file, overrides = SCENARIOS[name]
            made[name] = (export_ssp(diagrams_dir / file, folder / f"{name}.ssp", overrides=overrides,
                                     fmi=3 if name.endswith("3") else 2),
                          diagrams_dir / file, overrides)
        return made[name]
    return get


def master_or_skip(examples, master: str):
    """The master's run function; skip (with the reason) where it is missing."""
    needs = {"fmpy": "fmpy", "libcosim": "libcosimpy", "ecos": "ecospy",
             "container": "fmu_manipulation_toolbox"}[master]
    pytest.importorskip(needs, reason=f"{needs} is not installed")
    try:
        if master == "ecos":
            importlib.import_module("run_ecos").ecos_program()
        if master == "container":
            examples["run_ssp_container"].fmucontainer()
    except RuntimeError as why:
        pytest.skip(str(why))
    return examples[f"run_ssp_{master}"].run


def worst(examples, master, ssps, name, stop_time):
    """max |q_composed − q_native| over every robot, joint and t_k ≤ stop_time."""
    run = master_or_skip(examples, master)
    path, scenario_file, overrides = ssps(name)
    t, q = run(path, stop_time=stop_time)
    steps = len(t)
    assert steps == round(stop_time / 0.01)
    np.testing.assert_allclose(t, 0.01 * np.arange(1, steps + 1), rtol=0, atol=1e-9)   # fmpy adds its steps
    native = examples["ssp_common"].native_q(scenario_file, overrides=overrides, steps=steps)
    return float(np.abs(q - native).max())


@pytest.mark.parametrize("master", MASTERS)
def test_paper_composed_in_each_master_is_the_native_run(examples, ssps, master):
    """5 s of the paper scenario (τ = 0.5 s, 50 periods per link)."""
    error = worst(examples, master, ssps, "paper", 5.0)
    print(f"{master} paper 5 s: max |dq| = {error:.2e}")
    assert error <= BOUND


@pytest.mark.parametrize("master", ["ecos", "container"])
def test_fmi3_parts_in_the_masters_that_read_them(examples, ssps, master):
    """`export-ssp --fmi 3`: ecos and fmucontainer read FMI 3 parts (FMPy's
    SSP runner and libcosim do not)."""
    assert worst(examples, master, ssps, "paper3", 5.0) <= BOUND


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper", "ring5", "lossy"])
@pytest.mark.parametrize("master", MASTERS)
def test_composed_30s_is_the_native_run(examples, ssps, master, name):
    error = worst(examples, master, ssps, name, 30.0)
    print(f"{master} {name} 30 s: max |dq| = {error:.2e}")
    assert error <= BOUND


@pytest.mark.parametrize("name", ["local", "model error", "directed"])
def test_local_model_model_error_and_a_directed_graph_composed(examples, ssps, name):
    """The `local` delay model (the robot sums Σ β q_j itself), a controller
    model with masses × 1.3, and a jittery leader chain (robot 1 listens to
    nobody: no incoming link), 2 s in fmpy."""
    assert worst(examples, "fmpy", ssps, name, 2.0) <= BOUND


def test_lossy_network_draws_the_engines_schedule(examples, ssps):
    """A lossy, jittery link in fmpy: the same as native over 3 s, and not
    the lossless run (so the network's schedule is in force)."""
    error = worst(examples, "fmpy", ssps, "lossy", 3.0)
    assert error <= BOUND
    path, scenario_file, _ = ssps("lossy")
    lossless = examples["ssp_common"].native_q(scenario_file, steps=300)
    _, q = examples["run_ssp_fmpy"].run(path, stop_time=3.0)
    assert np.abs(q - lossless).max() > 1e-3


def test_archive_holds_one_fmu_per_robot_and_the_network(ssps):
    path, _, _ = ssps("paper")
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
    parts = ("robot1", "robot2", "robot3", "network", "torques")
    assert names == {"SystemStructure.ssd", *(f"resources/{p}.fmu" for p in parts),
                     *(f"resources/{p}.ssv" for p in parts)}


def test_ssd_and_ssv_follow_the_ssp_schema(ssps):
    """SystemStructure.ssd and every .ssv against SSP 1.0's XML schema
    (fmpy ships it)."""
    import fmpy.ssp
    from lxml import etree

    schema_dir = importlib.resources.files(fmpy.ssp) / "schema"
    ssd_schema = etree.XMLSchema(file=str(schema_dir / "SystemStructureDescription.xsd"))
    ssv_schema = etree.XMLSchema(file=str(schema_dir / "SystemStructureParameterValues.xsd"))
    for name in ("paper", "ring5"):
        path, _, _ = ssps(name)
        with zipfile.ZipFile(path) as z:
            ssd = etree.fromstring(z.read("SystemStructure.ssd"))
            assert ssd_schema.validate(ssd), ssd_schema.error_log
            for member in z.namelist():
                if member.endswith(".ssv"):
                    ssv = etree.fromstring(z.read(member))
                    assert ssv_schema.validate(ssv), (member, ssv_schema.error_log)


def test_pyssp_standard_reads_the_archive(ssps, tmp_path):
    """A second reader, pyssp-standard: its schema check of the .ssd and
    each .ssv, and its connection semantics (no output to output, no input
    fed twice)."""
    pytest.importorskip("pyssp_standard", reason="pyssp-standard is not installed")
    from pyssp_standard.ssd import SSD
    from pyssp_standard.ssv import SSV

    path, _, _ = ssps("ring5")
    with zipfile.ZipFile(path) as z:
        z.extractall(tmp_path)
    with SSD(tmp_path / "SystemStructure.ssd") as ssd:
        ssd.__check_compliance__()
        assert ssd.system.check_connections() == []
        assert [e.name for e in ssd.system.elements] == [f"robot{k}" for k in range(1, 6)] + ["network",
                                                                                             "torques"]
        assert len(ssd.connections()) == 5 * 2 * 2 + 5 + 5 + 5 + 10 * 4 * 2 + 5 * 2 + 5 * 2
    for ssv in sorted((tmp_path / "resources").glob("*.ssv")):
        with SSV(ssv) as parameters:
            parameters.__check_compliance__()


# --- what a one-step exchange delays: links of 0 and 1 period -----------

ZERO_AND_ONE = [[0, 0.0, 0.02], [0.01, 0, 0.5], [0.5, 0.5, 0]]     # 1 -> 2: 0 periods, 2 -> 1: 1
ZERO_AS_ONE = [[0, 0.01, 0.02], [0.01, 0, 0.5], [0.5, 0.5, 0]]


@pytest.fixture(scope="module")
def zero_and_one(tmp_path_factory, paper_yaml):
    from drakesync.fmu.ssp import export_ssp

    with pytest.warns(UserWarning, match=r"link 1->2 has no delay \(0 periods\).*one period late"):
        return export_ssp(paper_yaml, tmp_path_factory.mktemp("zero") / "zero.ssp",
                          overrides={"communication.link_delays": ZERO_AND_ONE})


@pytest.mark.filterwarnings("ignore:.*communication.delay.*is not read")
@pytest.mark.parametrize("master", MASTERS)
def test_one_period_is_exact_zero_periods_one_late(examples, zero_and_one, paper_yaml, master):
    """Every master here steps all parts, then exchanges: a link of 1
    period is the definition's, one of 0 periods delivers one period late
    (the run of that link at 1 period, to rounding), as fmu/README.md says."""
    run = master_or_skip(examples, master)
    _, q = run(zero_and_one, stop_time=2.0)
    native = examples["ssp_common"].native_q
    as_one = native(paper_yaml, overrides={"communication.link_delays": ZERO_AS_ONE}, steps=200)
    exact = native(paper_yaml, overrides={"communication.link_delays": ZERO_AND_ONE}, steps=200)
    assert np.abs(q - as_one).max() <= BOUND
    assert np.abs(q - exact).max() > 1e-3


# --- the archive's FMUs and the export's refusals ------------------------

@pytest.mark.parametrize("name", ["paper", "paper3"])
def test_every_fmu_passes_fmpy_validate_and_fmutool_check(ssps, tmp_path, name):
    from fmpy.validation import validate_fmu

    path, _, _ = ssps(name)
    fmutool = Path(sys.executable).parent / "fmutool"
    with zipfile.ZipFile(path) as z:
        z.extractall(tmp_path)
    for fmu in sorted((tmp_path / "resources").glob("*.fmu")):
        assert validate_fmu(str(fmu)) == [], fmu.name
        if fmutool.is_file():
            check = subprocess.run([str(fmutool), "-input", str(fmu), "-check"], capture_output=True,
                                   text=True)
            report = check.stdout + check.stderr
            version = 3 if name.endswith("3") else 2
            assert check.returncode == 0, (fmu.name, report[-800:])
            assert f"No semantic error against the FMI-{version}" in report, (fmu.name, report[-800:])
            assert "ERROR" not in report, (fmu.name, report[-800:])


@pytest.mark.parametrize("setting, words", [
    ({"communication.delay": 0}, "communication.delay: every link has zero delay"),
    ({"communication.loss_model": "gilbert_elliott", "communication.gilbert_elliott.good_to_bad": 0.1,
      "communication.gilbert_elliott.bad_to_good": 0.5}, "communication.loss_model: gilbert_elliott"),
    ({"communication.jitter": [0.5, 0.25, 0.25]}, "communication.jitter: the FMU has one J parameter"),
])
def test_export_refuses_what_an_ssp_cannot_carry_in_one_line(paper_yaml, tmp_path, setting, words):
    sets = [f"--set={key}={value}" for key, value in setting.items()]
    done = subprocess.run([str(Path(sys.executable).parent / "drakesync"), "export-ssp", str(paper_yaml),
                           "-o", str(tmp_path / "x.ssp"), *sets], capture_output=True, text=True)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and "paper.yaml" in lines[0], done.stderr
    assert not (tmp_path / "x.ssp").exists()


def test_composed_run_is_the_monolithic_native_fmu(examples, ssps, native_fmus):
    """The composed paper network against the one sealed native FMU, both
    in fmpy for 5 s at h."""
    import fmpy

    path, _, _ = ssps("paper")
    names = examples["ssp_common"].q_names(path)
    rows = fmpy.simulate_fmu(str(native_fmus[2]), stop_time=5.0, step_size=0.01, output_interval=0.01,
                             output=names)
    monolithic = np.column_stack([rows[name] for name in names])[1:]
    _, q = examples["run_ssp_fmpy"].run(path, stop_time=5.0)
    assert q.shape == monolithic.shape == (500, 6)
    assert np.abs(q - monolithic).max() <= BOUND


# --- a robot alone: export-fmu --robot K --native -------------------------

def _variables(fmu: Path) -> list[tuple]:
    from fmpy import read_model_description

    return [(v.name, v.causality, v.type, v.valueReference)
            for v in read_model_description(str(fmu)).modelVariables]


def test_robot_alone_is_the_archives_robot_and_swaps_in(examples, ssps, paper_yaml, tmp_path):
    """`export-fmu --robot 2 --native` has robot2's variables in the SSP;
    put in the archive in its place, the run is the same."""
    path, _, _ = ssps("paper")
    alone = tmp_path / "robot2.fmu"
    done = subprocess.run([str(Path(sys.executable).parent / "drakesync"), "export-fmu", str(paper_yaml),
                           "--robot", "2", "--native", "-o", str(alone)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    with zipfile.ZipFile(path) as z:
        (tmp_path / "inside.fmu").write_bytes(z.read("resources/robot2.fmu"))
        members = {name: z.read(name) for name in z.namelist() if name != "resources/robot2.fmu"}
    assert _variables(alone) == _variables(tmp_path / "inside.fmu")
    swapped = tmp_path / "swapped.ssp"
    with zipfile.ZipFile(swapped, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
        z.write(alone, "resources/robot2.fmu")
    _, q = examples["run_ssp_fmpy"].run(swapped, stop_time=2.0)
    _, q_archive = examples["run_ssp_fmpy"].run(path, stop_time=2.0)
    assert np.abs(q - q_archive).max() <= BOUND


def test_robot_alone_refuses_without_its_network(paper_yaml, tmp_path, capsys):
    """Stepped with no network FMU, the robot runs its first period on the
    initial messages, then says what it lacks (Error)."""
    import fmpy
    from fmpy.fmi1 import FMICallException

    fmu = tmp_path / "r1.fmu"
    subprocess.run([str(Path(sys.executable).parent / "drakesync"), "export-fmu", str(paper_yaml),
                    "--robot", "1", "--native", "-o", str(fmu)], check=True, capture_output=True)
    with pytest.raises(FMICallException):
        fmpy.simulate_fmu(str(fmu), stop_time=0.05, step_size=0.01, output_interval=0.01)
    assert "no delivered messages for period 1 (input held_until is 0, needs 2)" in capsys.readouterr().out


# --- reference results: export-fmu --reference DIR ------------------------

@pytest.mark.parametrize("kind", ["--native", "diagram"])
def test_reference_files_rerun_in_fmpy(paper_yaml, tmp_path, kind):
    """NAME_ref.csv (≤ 10 quoted names), NAME_ref.opt and ReadMe.txt; the
    FMU (native, or the Diagram at accuracy 1e-4) under the .opt settings in
    fmpy gives the CSV."""
    import fmpy

    from drakesync.fmu.ssp.reference import read_reference

    if kind == "diagram":
        pytest.importorskip("pythonfmu")
    options = [kind] if kind == "--native" else ["--set", "simulation.integrator.accuracy=0.0001"]
    done = subprocess.run([str(Path(sys.executable).parent / "drakesync"), "export-fmu", str(paper_yaml),
                           *options, "-o", str(tmp_path / "paper.fmu"), "--reference",
                           str(tmp_path / "ref"), "--set", "simulation.duration=3"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    folder = tmp_path / "ref"
    assert sorted(p.name for p in folder.iterdir()) == ["ReadMe.txt", "paper_ref.csv", "paper_ref.opt"]
    header = (folder / "paper_ref.csv").read_text().splitlines()[0].split(",")
    assert header[0] == '"time"' and all(h.startswith('"') and h.endswith('"') for h in header)
    assert 1 < len(header) - 1 <= 10
    options = dict(line.split(", ") for line in (folder / "paper_ref.opt").read_text().splitlines())
    assert set(options) == {"StartTime", "StopTime", "StepSize", "RelTol"}
    names, data = read_reference(folder / "paper_ref.csv")
    assert np.all(np.diff(data[:, 0]) > 0) and float(options["StopTime"]) == data[-1, 0] == 3.0
    rows = fmpy.simulate_fmu(str(tmp_path / "paper.fmu"), start_time=float(options["StartTime"]),
                             stop_time=float(options["StopTime"]), step_size=float(options["StepSize"]),
                             output_interval=float(options["StepSize"]),
                             relative_tolerance=float(options["RelTol"]), output=names)
    rerun = np.column_stack([rows["time"], *(rows[name] for name in names)])
    assert rerun.shape == data.shape
    assert np.abs(rerun - data).max() <= BOUND


# --- the example scripts of fmu/ -------------------------------------------

@pytest.mark.parametrize("master", MASTERS)
def test_each_ssp_script_prints_the_native_run(examples, ssps, repo_root, tmp_path, master):
    """fmu/run_ssp_<master>.py from another folder: CSV of time and every
    robotK.q[j] at t_k, the native run's."""
    master_or_skip(examples, master)
    path, scenario_file, _ = ssps("paper")
    done = subprocess.run([sys.executable, str(repo_root / "fmu" / f"run_ssp_{master}.py"), str(path),
                           "--stop-time", "0.5"], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    lines = [line for line in done.stdout.splitlines() if line.startswith(("time", "0", "1"))]
    assert lines[0].split(",") == ["time"] + [f"robot{i}.q[{j}]" for i in (1, 2, 3) for j in (1, 2)]
    data = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
    assert data.shape == (50, 7)
    native = examples["ssp_common"].native_q(scenario_file, steps=50)
    assert np.abs(data[:, 1:] - native).max() <= BOUND


@pytest.mark.slow
def test_results_table_script(repo_root, tmp_path):
    """fmu/ssp_results_table.py: the README's table, every cell a number ≤ 1e-9 (1e-7 in the row of the
    Diagram robot) or n/a."""
    script = repo_root / "fmu" / "ssp_results_table.py"
    done = subprocess.run([sys.executable, str(script), "--stop-time", "1"], capture_output=True, text=True,
                          cwd=tmp_path, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = [line.split("|")[2:-1] for line in done.stdout.splitlines() if line.startswith("| paper")
            or line.startswith("| ring5")]
    assert len(rows) == 4
    for row, bound in zip(rows, (BOUND, BOUND, BOUND, 1e-7)):
        for value in row:
            assert value.strip().startswith("n/a") or float(value) <= bound, row


# --- a Drake Diagram robot in the SSP: export-fmu --robot K ---------------

def _swapped(examples, archive: Path, robot_fmu: Path, out: Path) -> Path:
    """archive with resources/robot2.fmu replaced by robot_fmu (as the
    results table script does)."""
    return examples["ssp_common"].replace_robot(archive, robot_fmu, out)


@pytest.fixture(scope="module")
def diagram_robot2(tmp_path_factory, paper_yaml):
    """Robot 2 of the paper scenario as a Diagram FMU at accuracy 1e-8."""
    pytest.importorskip("pythonfmu")
    fmu = tmp_path_factory.mktemp("diagram_robot") / "robot2.fmu"
    done = subprocess.run([str(Path(sys.executable).parent / "drakesync"), "export-fmu", str(paper_yaml),
                           "--robot", "2", "-o", str(fmu), "--set",
                           "simulation.integrator.accuracy=0.00000001"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "Drake Diagram" in done.stdout
    return fmu


@pytest.mark.parametrize("master, stop_time", [
    ("fmpy", 3.0), ("libcosim", 3.0), ("ecos", 3.0), pytest.param("fmpy", 30.0, marks=pytest.mark.slow)])
def test_diagram_robot_swapped_in_agrees(examples, ssps, diagram_robot2, tmp_path, master, stop_time):
    """robot2 as its Drake Diagram (accuracy 1e-8), robots 1 and 3 and the
    network native: the native run to 1e-7 rad (2.0e-9 over 30 s here),
    and the same variables as the native robot.  libcosim steps it on a
    worker thread and ecos through its C++ library: the FMU's wrapper and
    thread pinning are the network's Diagram FMU's."""
    run = master_or_skip(examples, master)
    path, scenario_file, _ = ssps("paper")
    with zipfile.ZipFile(path) as z:
        (tmp_path / "inside.fmu").write_bytes(z.read("resources/robot2.fmu"))
    assert _variables(diagram_robot2) == _variables(tmp_path / "inside.fmu")
    t, q = run(_swapped(examples, path, diagram_robot2, tmp_path / "mixed.ssp"), stop_time=stop_time)
    native = examples["ssp_common"].native_q(scenario_file, steps=len(t))
    error = np.abs(q - native).max()
    print(f"Diagram robot2 in {master}, {stop_time} s: max |dq| = {error:.2e}")
    assert 0 < error <= 1e-7


@pytest.mark.slow
def test_diagram_robot_with_its_model_file(examples, diagrams_dir, tmp_path):
    """arms6 (three UR5e arms from a URDF the scenario names): robot 2's
    Diagram FMU bundles the scenario and its model file, and swapped into
    the archive it is the native run in libcosim (accuracy 1e-8, 1 s)."""
    pytest.importorskip("pythonfmu")
    from drakesync.fmu.ssp import export_robot_fmu, export_ssp

    run = master_or_skip(examples, "libcosim")
    scenario = diagrams_dir / "arms6.yaml"
    robot = export_robot_fmu(scenario, tmp_path / "robot2.fmu", robot=2, native=False,
                             overrides={"simulation.integrator.accuracy": 1e-8})
    with zipfile.ZipFile(robot) as z:
        assert "resources/models/2_ur5e.urdf" in z.namelist()
    mixed = _swapped(examples, export_ssp(scenario, tmp_path / "arms6.ssp"), robot, tmp_path / "mixed.ssp")
    _, q = run(mixed, stop_time=1.0)
    assert np.abs(q - examples["ssp_common"].native_q(scenario, steps=100)).max() <= 1e-7


def test_diagram_robot_in_the_ecos_command_line(examples, ssps, diagram_robot2, tmp_path):
    """`ecos simulate` is a process without Python: the Diagram robot's
    wrapper loads libpython from $DRAKESYNC_FMU_PYTHON (run_ssp_ecos.py
    --command-line); the CSV's 6 decimals are the native run's."""
    master_or_skip(examples, "ecos")
    path, scenario_file, _ = ssps("paper")
    mixed = _swapped(examples, path, diagram_robot2, tmp_path / "mixed.ssp")
    t, q = examples["run_ssp_ecos"].run_command_line(mixed, stop_time=1.0)
    np.testing.assert_allclose(t, 0.01 * np.arange(1, 101), rtol=0, atol=1e-9)
    native = examples["ssp_common"].native_q(scenario_file, steps=100)
    assert np.abs(q - native).max() <= 1e-6


# --- the parameter sets are what the masters apply -------------------------

def _with_parameters(archive: Path, out: Path, component: str | None, values: dict) -> Path:
    """archive with resources/<component>.ssv's values replaced (component
    None: in every .ssv that has them); each name must be in one at least."""
    from xml.etree import ElementTree

    ssv = "{http://ssp-standard.org/SSP1/SystemStructureParameterValues}"
    found = set()
    with zipfile.ZipFile(archive) as z, zipfile.ZipFile(out, "w") as w:
        for name in z.namelist():
            data = z.read(name)
            if name == f"resources/{component}.ssv" or (component is None and name.endswith(".ssv")):
                root = ElementTree.fromstring(data)
                for parameter in root.iter(f"{ssv}Parameter"):
                    if parameter.get("name") in values:
                        parameter[0].set("value", str(values[parameter.get("name")]))
                        found.add(parameter.get("name"))
                data = ElementTree.tostring(root)
            w.writestr(name, data)
    assert found == set(values), set(values) - found
    return out


@pytest.mark.parametrize("master", ["fmpy", "libcosim", "ecos"])
def test_masters_apply_the_bound_parameter_sets(examples, ssps, tmp_path, master):
    """The paper archive with loss 0.3, J = 2, seed 5 written into its
    network.ssv only: each master runs the lossy network (fmucontainer's
    container keeps the FMUs' start values instead: fmu/README.md)."""
    run = master_or_skip(examples, master)
    path, scenario_file, _ = ssps("paper")
    edited = _with_parameters(path, tmp_path / "edited.ssp", "network", LOSSY)
    _, q = run(edited, stop_time=2.0)
    lossy = examples["ssp_common"].native_q(scenario_file, overrides=LOSSY, steps=200)
    assert np.abs(q - lossy).max() <= BOUND


# --- a Gauss-Seidel master: the parts do not depend on the exchange order --

def gauss_seidel(ssp: Path, folder: Path, *, names: list[str], network_first: bool,
                 stop_time: float) -> np.ndarray:
    """A minimal sequential master (fmpy's FMU2Slave): each component in
    turn takes the latest values of its inputs' sources, steps and
    publishes its outputs at once; no exchange before the first step.
    Returns the outputs `names` (K, len(names)) at t_k, k = 1 .. K."""
    from xml.etree import ElementTree

    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    ssd_ns = "{http://ssp-standard.org/SSP1/SystemStructureDescription}"
    with zipfile.ZipFile(ssp) as z:
        z.extractall(folder)
    root = ElementTree.parse(folder / "SystemStructure.ssd").getroot()
    wires = [(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
             for c in root.iter(f"{ssd_ns}Connection")]
    parts, refs, value = {}, {}, {}
    for component in root.iter(f"{ssd_ns}Component"):
        name, source = component.get("name"), folder / component.get("source")
        description = read_model_description(str(source))
        refs[name] = {v.name: (v.valueReference, v.type) for v in description.modelVariables}
        fmu = FMU2Slave(guid=description.guid, unzipDirectory=extract(str(source)),
                        modelIdentifier=description.coSimulation.modelIdentifier, instanceName=name)
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        parts[name] = fmu
    order = sorted(parts, key=lambda name: (name != "network") == network_first)
    q_names = [name.split(".", 1) for name in names]
    h, steps = 0.01, round(stop_time / 0.01)
    q = np.zeros((steps, len(q_names)))

    def get(name, variable):
        vr, kind = refs[name][variable]
        return (parts[name].getReal if kind == "Real" else parts[name].getInteger)([vr])[0]

    for k in range(steps):
        for name in order:
            for start, start_connector, end, end_connector in wires:
                if end == name and (start, start_connector) in value:
                    vr, kind = refs[name][end_connector]
                    (parts[name].setReal if kind == "Real" else parts[name].setInteger)(
                        [vr], [value[(start, start_connector)]])
            parts[name].doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
            for start, start_connector, _, _ in wires:
                if start == name:
                    value[(start, start_connector)] = get(name, start_connector)
        q[k] = [get(robot, variable) for robot, variable in q_names]
    for fmu in parts.values():
        fmu.terminate()
        fmu.freeInstance()
    return q


@pytest.mark.filterwarnings("ignore:.*communication.delay.*is not read")
@pytest.mark.parametrize("network_first", [False, True])
def test_a_sequential_master_in_either_order(examples, zero_and_one, paper_yaml, tmp_path, network_first):
    """Under a Gauss-Seidel master the parts keep the definition for links
    of ≥ 1 period in either order (the robot keeps deliveries by
    held_until); robots first, a link of 0 periods is exact too (the
    network stores the message of t_k before it delivers period k)."""
    q = gauss_seidel(zero_and_one, tmp_path, names=examples["ssp_common"].q_names(zero_and_one),
                     network_first=network_first, stop_time=2.0)
    native = examples["ssp_common"].native_q
    exact = native(paper_yaml, overrides={"communication.link_delays": ZERO_AND_ONE}, steps=200)
    as_one = native(paper_yaml, overrides={"communication.link_delays": ZERO_AS_ONE}, steps=200)
    assert np.abs(q - (as_one if network_first else exact)).max() <= BOUND


GAINS = {"kp[1]": 12.0, "kp[2]": 12.0, "kd[1]": 17.0, "kd[2]": 17.0, "lambda[1]": 3.0, "lambda[2]": 3.0}
PAPER_K = [[0.0, 0.8, 0.5], [0.8, 0.0, 0.2], [0.5, 0.2, 0.0]]


@pytest.mark.parametrize("kind", ["native", "diagram"])
def test_robot_gains_from_its_parameter_set(examples, ssps, diagram_robot2, tmp_path, kind):
    """robot2.ssv with kp = 12, kd = 17, Λ = 3 (the scenario: 10, 15, 2):
    either kind of robot 2 runs the scenario with those gains (the Diagram
    robot at 1e-7)."""
    path, scenario_file, _ = ssps("paper")
    if kind == "diagram":
        path = _swapped(examples, path, diagram_robot2, tmp_path / "mixed.ssp")
    edited = _with_parameters(path, tmp_path / "edited.ssp", "robot2", GAINS)
    _, q = examples["run_ssp_fmpy"].run(edited, stop_time=2.0)
    native = examples["ssp_common"].native_q
    changed = native(scenario_file, overrides={"gains.kp": [18, 12, 15], "gains.kd": [20, 17, 25],
                                               "gains.lambda": [2, 3, 2]}, steps=200)
    assert np.abs(q - changed).max() <= (BOUND if kind == "native" else 1e-7)
    assert np.abs(q - native(scenario_file, steps=200)).max() > 1e-4


def _weights(edits: dict) -> tuple[list, dict]:
    """The paper's K (β = K) with edits {(I, J): K_IJ} (1-based), and the
    parameters that say so: K_IJ in robot I's .ssv, β_IJ in every .ssv."""
    K = [row[:] for row in PAPER_K]
    values = {}
    for (a, b), x in edits.items():
        K[a - 1][b - 1] = x
        values[f"network.weights_{a}_{b}"] = values[f"network.beta_{a}_{b}"] = x
    return K, values


@pytest.mark.parametrize("master, edits, robot2", [
    ("fmpy", {(2, 3): 0.6}, "native"), ("libcosim", {(2, 3): 0.6}, "native"),
    ("fmpy", {(1, 2): 0.0}, "native"),       # robot 1 ignores robot 2: a zero weight on a link of the export
    ("libcosim", {(2, 3): 0.6, (1, 2): 0.0}, "diagram"),
])
def test_weights_from_the_parameter_sets_are_a_fresh_export(examples, ssps, request, tmp_path, master, edits,
                                                            robot2):
    """The paper archive with K_IJ = β_IJ edited in the parameter sets
    (K in the receiver's .ssv, β in every part's): the run is
    `simulate --engine native` of the scenario with that weight (the
    initial messages are computed from the β parameters at initialization),
    not the exported one; with robot 2 its Diagram FMU too (1e-7)."""
    run = master_or_skip(examples, master)
    path, scenario_file, _ = ssps("paper")
    if robot2 == "diagram":
        path = _swapped(examples, path, request.getfixturevalue("diagram_robot2"), tmp_path / "mixed.ssp")
    K, values = _weights(edits)
    edited = _with_parameters(path, tmp_path / "weights.ssp", None, values)
    _, q = run(edited, stop_time=2.0)
    native = examples["ssp_common"].native_q
    bound = BOUND if robot2 == "native" else 1e-7
    assert np.abs(q - native(scenario_file, overrides={"network.weights": K}, steps=200)).max() <= bound
    assert np.abs(q - native(scenario_file, steps=200)).max() > 1e-4


@pytest.mark.parametrize("component, name", [
    ("robot1", "network.weights_1_2"), ("network", "network.beta_1_2"), ("robot3", "network.beta_1_2")])
def test_a_weight_without_its_link_is_refused_at_initialization(examples, ssps, tmp_path, capfd, component,
                                                                name):
    """The leader chain 1 -> 2 -> 3 has no link 2 -> 1: K_12 or β_12 > 0 in a
    part's .ssv is refused at exit-initialization (Error status, one line
    in the logger naming the part, the parameter and the fix)."""
    from fmpy.fmi1 import FMICallException

    path, _, _ = ssps("directed")
    edited = _with_parameters(path, tmp_path / "structure.ssp", component, {name: 0.3})
    with pytest.raises(FMICallException, match=r"ExitInitializationMode failed with status 3 \(error\)"):
        examples["run_ssp_fmpy"].run(edited, stop_time=0.1)
    assert (f"parameters refused: {component}: {name} = 0.3 needs the link robot2 -> robot1, which the"
            " exported network does not have (the graph is the archive's structure): export the scenario"
            " again with this weight") in capfd.readouterr().out


def test_a_beta_that_the_parts_do_not_share_is_refused(examples, ssps, tmp_path, capfd):
    """β_23 edited in network.ssv alone: the robots' beta_digest is not the
    network's, so the network refuses the first message it stores (Error,
    one line), instead of a run that is no scenario's."""
    from fmpy.fmi1 import FMICallException

    path, _, _ = ssps("paper")
    edited = _with_parameters(path, tmp_path / "beta.ssp", "network", {"network.beta_2_3": 0.6})
    with pytest.raises(FMICallException, match=r"DoStep failed with status 3 \(error\)"):
        examples["run_ssp_fmpy"].run(edited, stop_time=0.1)
    out = capfd.readouterr().out
    assert "doStep from t = 0.01 s: robot1's network.beta_I_J differ from the network's (beta_digest" in out
    assert "give every part's .ssv the same network.beta_I_J" in out


def test_the_diagram_robot_reads_the_weights_as_the_native_one(diagrams_dir):
    """parts.graph_weights (the Diagram robot's reading of its parameters):
    robot 2 of the leader chain with K_21 = 0.7, β_21 = 0.4 gives those
    (and the export's β_32), and refuses K_23 > 0 (no link 3 -> 2) and a
    negative β with the C parts' lines."""
    from drakesync.errors import ScenarioError
    from drakesync.fmu.ssp import parts
    from drakesync.plan import prepare
    from drakesync.scenario import load_scenario

    file, overrides = SCENARIOS["directed"]
    plan = prepare(load_scenario(diagrams_dir / file, overrides=overrides))
    variables = parts.robot_part_variables(plan, 1)

    def values(**edits):
        return [edits.get(v.name.replace("network.", "").replace(".", "_"), v.start) for v in variables]
    K, beta = parts.graph_weights(plan, 1, values(weights_2_1=0.7, beta_2_1=0.4))
    assert K[1].tolist() == [0.7, 0.0, 0.0] and beta[1, 0] == 0.4 and beta[2, 1] == 0.5
    with pytest.raises(ScenarioError, match=r"^parameters refused: robot2: network.weights_2_3 = 0.3 needs"
                                            r" the link robot3 -> robot2, which the exported network does"):
        parts.graph_weights(plan, 1, values(weights_2_3=0.3))
    with pytest.raises(ScenarioError, match=r"network.beta_3_2 must be a non-negative number, got -1"):
        parts.graph_weights(plan, 1, values(beta_3_2=-1.0))


@pytest.mark.filterwarnings("ignore:.*communication.delay.*is not read")
def test_link_delays_from_the_network_parameter_set(examples, ssps, tmp_path):
    """network.ssv with link 1 -> 2 at 0.3 s and 3 -> 1 at 0.8 s (the export:
    0.5 s, no delay line in the robots to outgrow): the native run of the
    scenario with those link delays."""
    path, scenario_file, _ = ssps("paper")
    edited = _with_parameters(path, tmp_path / "delays.ssp", "network",
                              {"communication.link_delays_1_2": 0.3, "communication.link_delays_3_1": 0.8})
    _, q = examples["run_ssp_fmpy"].run(edited, stop_time=2.0)
    delays = [[0.0, 0.3, 0.5], [0.5, 0.0, 0.5], [0.8, 0.5, 0.0]]
    native = examples["ssp_common"].native_q(scenario_file, overrides={"communication.link_delays": delays},
                                             steps=200)
    assert np.abs(q - native).max() <= BOUND


def test_network_draws_its_schedule_further_on_demand(examples, paper_yaml, tmp_path):
    """Bundled duration 1 s and fmpy's runner gives no stop time: the network
    draws its arrival schedule further as the run goes on; 3 s equal the
    native lossy run of 3 s (a longer draw starts with a shorter one's)."""
    from drakesync.fmu.ssp import export_ssp

    path = export_ssp(paper_yaml, tmp_path / "short.ssp", overrides={**LOSSY, "simulation.duration": 1})
    _, q = examples["run_ssp_fmpy"].run(path, stop_time=3.0)
    native = examples["ssp_common"].native_q(paper_yaml, overrides={**LOSSY, "simulation.duration": 3},
                                             steps=300)
    assert np.abs(q - native).max() <= BOUND


# --- external torques: the torques component, wired to every tau_ext --------

TORQUE = {"robot2.torque[1]": 0.5, "robot2.torque[2]": -0.3}


@pytest.mark.parametrize("master", ["fmpy", "libcosim", "ecos"])
def test_external_torque_through_the_ssp(examples, ssps, tmp_path, master):
    """torques.ssv with robot 2's torque (0.5, -0.3) N.m: robot 2's tau_ext,
    wired from the torques component, is `simulate --engine native` with
    that torque held, from t = 0 where the master exchanges at
    initialization (libcosim, ecos), from t_1 in FMPy's runner, whose
    connections start at 0 (fmu/README.md)."""
    run = master_or_skip(examples, master)
    path, scenario_file, _ = ssps("paper")
    edited = _with_parameters(path, tmp_path / "torque.ssp", "torques", TORQUE)
    _, q = run(edited, stop_time=2.0)
    torque = np.zeros((200, 3, 2))
    torque[:, 1] = [0.5, -0.3]
    if master == "fmpy":
        torque[0] = 0.0
    native = examples["ssp_common"].native_q(scenario_file, steps=200, tau_ext=torque)
    assert np.abs(q - native).max() <= BOUND
    assert np.abs(q - examples["ssp_common"].native_q(scenario_file, steps=200)).max() > 1e-4


@pytest.mark.parametrize("master", MASTERS)
def test_example_script_prints_only_csv(examples, ssps, repo_root, master):
    """`python fmu/run_ssp_MASTER.py paper.ssp`: stdout is the CSV alone (a
    header and a row of numbers per step; libcosim logged its debug lines
    there, between the rows; fmucontainer's runtime prints its notes there)."""
    master_or_skip(examples, master)
    path, _, _ = ssps("paper")
    done = subprocess.run([sys.executable, str(repo_root / "fmu" / f"run_ssp_{master}.py"), str(path),
                           "--stop-time", "0.05"], capture_output=True, text=True, check=True)
    header, *rows = done.stdout.splitlines()
    assert header.startswith("time,robot1.q[1]")
    assert len(rows) == 5 and all(len([float(x) for x in row.split(",")]) == 7 for row in rows)
