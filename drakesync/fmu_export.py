"""`export_fmu(scenario_file, output, fmi=2|3)`: the scenario's Diagram as
an FMI co-simulation FMU.

The FMU is built by pythonfmu (FMI 2.0) or pythonfmu3 (FMI 3.0) around the
thin slave scripts in the repository's `fmu/` folder; it carries in its
resources

    <module>.py            the slave (fmu/slave_fmi2.py or slave_fmi3.py),
                           under a name unique to scenario and FMI version
    drakesync_fmu_host.py  sys.path / GIL preparation for non-Python hosts
    drakesync_fmu.json     the spec: N, n, robot names, start values, paths
    scenario.yaml          the scenario as exported (overrides applied)
    models/                the robots' model files, when the scenario names any

The Diagram is not built here: the slave builds it from `scenario.yaml` and
the parameter values at exit-initialization (`drakesync.fmu_runtime`), with
the same `build_network` as a direct run.  The build itself runs the
builder in a subprocess (it imports and instantiates the slave class to write
the model description), then the model description is post-processed:
pythonfmu's FMI 2 description lacks `ModelStructure/InitialUnknowns`.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import site
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree

from drakesync.fmu_runtime import SPEC_FILE, spec_for
from drakesync.scenario import Scenario, ScenarioError, load_scenario, model_path, scenario_to_dict

FMU_DIR = Path(__file__).resolve().parent.parent / "fmu"
SLAVES = {2: ("slave_fmi2.py", "pythonfmu"), 3: ("slave_fmi3.py", "pythonfmu3")}
HOST_MODULE = "drakesync_fmu_host.py"
SCENARIO_FILE = "scenario.yaml"


class ExportError(RuntimeError):
    """The FMU builder failed (its output is in the message)."""


def _identifier(name: str) -> str:
    ident = re.sub(r"\W", "_", name) or "network"
    return ident if not ident[0].isdigit() else f"n_{ident}"


def _python_paths() -> list[str]:
    """Where the FMU's Python finds drakesync, pydrake and pythonfmu: this
    environment's site-packages and the folder above the drakesync package
    (an editable install)."""
    import drakesync
    paths = list(site.getsitepackages())
    paths.append(str(Path(drakesync.__file__).resolve().parent.parent))
    return list(dict.fromkeys(paths))


def _stage_scenario(scenario: Scenario, folder: Path) -> None:
    """Writes scenario.yaml (and the model files it names) into folder."""
    from pydrake.common.yaml import yaml_dump
    data = scenario_to_dict(scenario)
    for k, robot in enumerate(data["robots"]):
        if robot.get("model") is not None:
            source = model_path(scenario, k)
            target = Path("models") / f"{k + 1}_{source.name}"
            (folder / "models").mkdir(exist_ok=True)
            shutil.copy2(source, folder / target)
            robot["model"] = target.as_posix()
    (folder / SCENARIO_FILE).write_text(
        f"# drakesync scenario '{scenario.name}' as exported into this FMU\n" + yaml_dump(data))


def _fix_fmi2_description(root: ElementTree.Element) -> None:
    """Adds ModelStructure/InitialUnknowns (every output, initial =
    calculated) and orders ModelStructure's children as FMI 2.0 wants."""
    variables = root.find("ModelVariables")
    outputs = [str(k + 1) for k, v in enumerate(variables)
               if v.get("causality") == "output" and v.get("initial") in (None, "calculated", "approx")]
    structure = root.find("ModelStructure")
    if structure is None:
        structure = ElementTree.SubElement(root, "ModelStructure")
    for tag in ("Derivatives", "InitialUnknowns"):
        for node in structure.findall(tag):
            structure.remove(node)
    if outputs:
        initial = ElementTree.SubElement(structure, "InitialUnknowns")
        for index in outputs:
            ElementTree.SubElement(initial, "Unknown", index=index)


def _rewrite_description(fmu: Path, fmi: int) -> None:
    with zipfile.ZipFile(fmu) as z:
        members = {info.filename: z.read(info.filename) for info in z.infolist()}
    root = ElementTree.fromstring(members["modelDescription.xml"])
    if fmi == 2:
        _fix_fmi2_description(root)
    ElementTree.indent(root)
    members["modelDescription.xml"] = (
        b'<?xml version="1.0" encoding="UTF-8"?>\n' + ElementTree.tostring(root, encoding="utf-8"))
    tmp = fmu.with_name(fmu.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)
    tmp.replace(fmu)


def export_fmu(
    scenario_file: str | Path,
    output: str | Path,
    *,
    fmi: int = 2,
    overrides: dict | None = None,
) -> Path:
    """Builds the FMU of a scenario file (with key-path overrides) at
    `output`; returns its path.  ScenarioError for a bad scenario,
    ExportError when the builder fails."""
    if fmi not in SLAVES:
        raise ScenarioError(f"--fmi {fmi}: use 2 or 3")
    scenario = load_scenario(scenario_file, overrides=overrides)
    slave, builder = SLAVES[fmi]
    if not (FMU_DIR / slave).is_file():
        raise ExportError(f"the slave script {FMU_DIR / slave} is missing (drakesync's fmu/ folder)")
    output = Path(output)
    ident = _identifier(scenario.name)
    with tempfile.TemporaryDirectory(prefix="drakesync_fmu_") as tmp:
        stage = Path(tmp) / "stage"
        stage.mkdir()
        _stage_scenario(scenario, stage)
        digest = hashlib.sha1((stage / SCENARIO_FILE).read_bytes()).hexdigest()[:8]
        module = f"drakesync_{ident}_fmi{fmi}_{digest}"
        spec = spec_for(scenario, scenario_file=SCENARIO_FILE, model_identifier=ident,
                        module_name=module, python_paths=_python_paths())
        (stage / SPEC_FILE).write_text(json.dumps(spec, indent=1) + "\n")
        shutil.copy2(FMU_DIR / HOST_MODULE, stage / HOST_MODULE)
        project = sorted(str(p) for p in stage.iterdir())
        script = stage / f"{module}.py"   # beside the spec: the builder imports it there
        shutil.copy2(FMU_DIR / slave, script)
        built = Path(tmp) / "out" / f"{ident}.fmu"
        built.parent.mkdir()
        command = [sys.executable, "-m", builder, "build", "-f", str(script), "-d", str(built.parent),
                   "--handle-state", "--serialize-state", *project]
        run = subprocess.run(command, cwd=tmp, capture_output=True, text=True)
        if run.returncode != 0 or not built.is_file():
            raise ExportError(f"{builder} build failed ({run.returncode}):\n{run.stdout}{run.stderr}")
        _rewrite_description(built, fmi)
        output.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(built), output)
    return output
