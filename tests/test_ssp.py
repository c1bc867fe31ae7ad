"""The network composed robot by robot in SSP 1.0 (`drakesync export-ssp`,
drakesync/fmu/ssp): the composed run in FMPy's SSP runner, libcosim and
ecos equals `simulate --engine native` (docs/specification.md's run), the
archive's structure, and the refusals at export.

SSPs are exported once per module; the 30 s grid is slow."""

from __future__ import annotations

import importlib
import importlib.resources
import sys
import zipfile

import numpy as np
import pytest

pytest.importorskip("fmpy")

LOSSY = {"communication.loss": 0.3, "communication.jitter": 2, "communication.seed": 5}
SCENARIOS = {"paper": ("paper.yaml", {}), "ring5": ("ring5.yaml", {}), "lossy": ("paper.yaml", LOSSY)}
MASTERS = ("fmpy", "libcosim", "ecos")
BOUND = 1e-9          # rad: the "exactly the same network"


@pytest.fixture(scope="module")
def examples(repo_root):
    """fmu/'s SSP scripts (run_ssp_*, ssp_common), imported from there."""
    folder = str(repo_root / "fmu")
    sys.path.insert(0, folder)
    try:
        yield {name: importlib.import_module(name)
               for name in ("ssp_common", *(f"run_ssp_{m}" for m in MASTERS))}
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
            made[name] = (export_ssp(diagrams_dir / file, folder / f"{name}.ssp", overrides=overrides),
                          diagrams_dir / file, overrides)
        return made[name]
    return get


def master_or_skip(examples, master: str):
    """The master's run function; skip (with the reason) where it is missing."""
    needs = {"fmpy": "fmpy", "libcosim": "libcosimpy", "ecos": "ecospy"}[master]
    pytest.importorskip(needs, reason=f"{needs} is not installed")
    if master == "ecos":
        sys.path.insert(0, str(examples["ssp_common"].__file__.rsplit("/", 1)[0]))
        try:
            importlib.import_module("run_ecos").ecos_program()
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
    np.testing.assert_allclose(t, 0.01 * np.arange(1, steps + 1), rtol=0, atol=1e-12)
    native = examples["ssp_common"].native_q(scenario_file, overrides=overrides, steps=steps)
    return float(np.abs(q - native).max())


@pytest.mark.parametrize("master", MASTERS)
def test_paper_composed_in_each_master_is_the_native_run(examples, ssps, master):
    """5 s of the paper scenario (τ = 0.5 s, 50 periods per link)."""
    error = worst(examples, master, ssps, "paper", 5.0)
    print(f"{master} paper 5 s: max |dq| = {error:.2e}")
    assert error <= BOUND


@pytest.mark.slow
@pytest.mark.parametrize("name", list(SCENARIOS))
@pytest.mark.parametrize("master", MASTERS)
def test_composed_30s_is_the_native_run(examples, ssps, master, name):
    error = worst(examples, master, ssps, name, 30.0)
    print(f"{master} {name} 30 s: max |dq| = {error:.2e}")
    assert error <= BOUND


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
    parts = ("robot1", "robot2", "robot3", "network")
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
