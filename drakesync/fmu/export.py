"""`export_fmu(scenario_file, output, fmi=2|3)`: the scenario's Diagram as
an FMI co-simulation FMU.

pythonfmu (FMI 2.0) or pythonfmu3 (FMI 3.0) builds the FMU around the thin
slave scripts of this package (`slave/`, package data); its resources hold

    <module>.py            the slave (slave_fmi2.py or slave_fmi3.py), under a
                           name unique to scenario and FMI version
    drakesync_fmu_host.py  sys.path, host checks, GIL pinning
    drakesync/             drakesync itself (pure Python): the FMU runs the
                           code that exported it, whatever the host has
    drakesync_fmu.json     the spec: N, n, robot names, start values, versions
    scenario.yaml          the scenario as exported (overrides applied)
    models/                the robots' model files, when the scenario names any
    python_environment.txt only with `python_environment=`: where a C master
                           finds Python

Nothing in it names a path of the exporting machine.  The Diagram is not
built here: the slave builds it from `scenario.yaml` and the parameter
values at exit-initialization (`drakesync.fmu.runtime`).  After pythonfmu's
build the FMU is finished: the model description (`description`), drakesync's
binary wrapper (`binary`) in place of pythonfmu's, no Windows binaries
(Drake has none), a `documentation/` page.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.resources
import logging
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import drakesync
from drakesync.errors import ExportError, UsageError
from drakesync.fmu import description
from drakesync.fmu.binary import PLATFORMS, build_binary
from drakesync.fmu.native import write_zip
from drakesync.fmu.variables import (
    SPEC_FILE,
    STOP_TIME_CHANNEL,
    TIME_CHANNEL,
    model_identifier,
    spec_for,
)
from drakesync.scenario import Scenario, load_scenario, model_path, scenario_to_dict

_log = logging.getLogger(__name__)
SLAVES = {2: ("slave_fmi2.py", "pythonfmu"), 3: ("slave_fmi3.py", "pythonfmu3")}
HOST_MODULE = "drakesync_fmu_host.py"
SCENARIO_FILE = "scenario.yaml"
ENVIRONMENT_FILE = "python_environment.txt"


def _checked_environment(python_environment: str | Path) -> Path:
    """The absolute folder-or-python of `export-fmu --python`; UsageError
    where it is no Python environment (a C master would fail only when it
    instantiates the FMU)."""
    path = Path(python_environment).absolute()
    folder = path.parent.parent if path.parent.name == "bin" else path
    if not ((folder / "pyvenv.cfg").is_file() or (folder / "bin" / "python3").is_file()):
        raise UsageError(f"--python {python_environment}: not a Python environment (no bin/python3, no"
                         " pyvenv.cfg); name the folder of a Python environment with drake, or its python")
    return path


def slave_file(name: str) -> Path:
    return Path(str(importlib.resources.files("drakesync.fmu") / "slave" / name))


def versions() -> dict[str, str]:
    """What the FMU's host must run (exported into the spec)."""
    return {"python": f"{sys.version_info[0]}.{sys.version_info[1]}",
            "drake": importlib.metadata.version("drake"),
            "drakesync": importlib.metadata.version("drakesync")}


def stage_scenario(scenario: Scenario, folder: Path) -> None:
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


def stage_package(folder: Path) -> None:
    """drakesync's own files (Python, models, the slave sources) into folder/drakesync."""
    source = Path(drakesync.__file__).parent
    shutil.copytree(source, folder / "drakesync",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.so", "*.o"))


def _dropped(name: str) -> bool:
    """pythonfmu's members the finished FMU leaves out: Windows binaries (Drake
    has no Windows wheels) and pythonfmu3's C++ sources (they build
    pythonfmu's library alone, not the FMU's binary)."""
    return name.startswith("sources/") or "windows" in name or "/win64/" in name


def _take_channel(root: ElementTree.Element, name: str) -> int:
    """Removes a slave's hidden channel (the FMI 3 stop time, the FMI 2
    time: `slave_fmi3.py`, `slave_fmi2.py`) from the model description;
    returns its value reference."""
    variables = root.find("ModelVariables")
    (node,) = [v for v in variables if v.get("name") == name]
    variables.remove(node)
    vr = node.get("valueReference")
    structure = root.find("ModelStructure")
    for entry in [e for e in structure if e.get("valueReference") == vr]:
        structure.remove(entry)
    return int(vr)


def build_pythonfmu(script: Path, *, builder: str, project: list[str], work: Path,
                    flags: tuple[str, ...] = ()) -> Path:
    """Runs `builder` (pythonfmu or pythonfmu3) on the slave `script` with
    the resources `project` (paths) into work/out; returns the FMU it
    built (ExportError, with its last line, where it fails)."""
    out = work / "out"
    out.mkdir()
    run = subprocess.run([sys.executable, "-m", builder, "build", "-f", str(script), "-d", str(out),
                          *flags, *project], cwd=work, capture_output=True, text=True)
    built = sorted(out.glob("*.fmu"))
    if run.returncode != 0 or len(built) != 1:
        last = (run.stderr.strip() or run.stdout.strip() or "no output").splitlines()[-1]
        _log.error("%s build output:\n%s%s", builder, run.stdout, run.stderr)
        raise ExportError(f"{builder} build failed ({run.returncode}): {last}")
    return built[0]


def finish(built: Path, output: Path, *, fmi: int, work: Path, describe=None,
           documentation: str | None = None) -> None:
    """pythonfmu's FMU `built` finished at `output` (module doc): no Windows
    binaries or C++ sources, the slave's hidden channels out of the model
    description, `describe(root)` (where given) edits the rest of it,
    drakesync's binary wrapper in place of pythonfmu's and, where given,
    the `documentation` page; `work` a scratch folder."""
    with zipfile.ZipFile(built) as z:
        members = {info.filename: z.read(info.filename) for info in z.infolist()
                   if not info.is_dir() and not _dropped(info.filename)}
    root = ElementTree.fromstring(members["modelDescription.xml"])
    stop_vr = _take_channel(root, STOP_TIME_CHANNEL) if fmi == 3 else 0
    time_vr = _take_channel(root, TIME_CHANNEL) if fmi == 2 else 0
    if describe is not None:
        describe(root)
    ElementTree.indent(root)
    members["modelDescription.xml"] = (
        b'<?xml version="1.0" encoding="UTF-8"?>\n' + ElementTree.tostring(root, encoding="utf-8"))
    platform = f"binaries/{PLATFORMS[fmi]}/"
    (inner_name,) = [name for name in members if name.startswith(platform) and name.endswith(".so")]
    inner = work / "inner.so"
    inner.write_bytes(members.pop(inner_name))
    binaries = work / "binaries"
    build_binary(fmi=fmi, inner=inner, folder=binaries, model_identifier=Path(inner_name).stem,
                 time_vr=time_vr, stop_vr=stop_vr)
    for path in binaries.iterdir():
        members[platform + path.name] = path.read_bytes()
    if documentation is not None:
        members["documentation/index.html"] = documentation.encode()
    write_zip(output, members)


def export_fmu(
    scenario_file: str | Path,
    output: str | Path,
    *,
    fmi: int = 2,
    overrides: dict | None = None,
    python_environment: str | Path | None = None,
    native: bool = False,
) -> Path:
    """Builds the FMU of a scenario file (with key-path overrides) at
    `output`; returns its path.  python_environment: a Python environment
    (folder or its python) recorded for C masters (default: none, the host
    names one in $DRAKESYNC_FMU_PYTHON).  native: the self-contained FMU of
    the native C core instead (`drakesync.fmu.native`; no Python on the
    host).  ScenarioError for a bad scenario, UsageError for a bad `fmi`,
    ExportError when the build fails."""
    if native:
        from drakesync.fmu.native import export_native_fmu
        return export_native_fmu(scenario_file, output, fmi=fmi, overrides=overrides)
    if fmi not in SLAVES:
        raise UsageError(f"--fmi {fmi}: use 2 or 3")
    environment = None if python_environment is None else _checked_environment(python_environment)
    scenario = load_scenario(scenario_file, overrides=overrides)
    slave, builder = SLAVES[fmi]
    output = Path(output)
    ident = model_identifier(scenario.name)
    with tempfile.TemporaryDirectory(prefix="drakesync_fmu_") as tmp:
        stage = Path(tmp) / "stage"
        stage.mkdir()
        stage_scenario(scenario, stage)
        digest = hashlib.sha1((stage / SCENARIO_FILE).read_bytes()).hexdigest()[:8]
        module = f"drakesync_{ident}_fmi{fmi}_{digest}"
        spec = spec_for(scenario, scenario_file=SCENARIO_FILE, model_identifier=ident,
                        module_name=module, versions=versions())
        (stage / SPEC_FILE).write_text(spec.to_json())
        if environment is not None:
            (stage / ENVIRONMENT_FILE).write_text(f"{environment}\n")
        shutil.copy2(slave_file(HOST_MODULE), stage / HOST_MODULE)
        stage_package(stage)
        project = sorted(str(p) for p in stage.iterdir())
        script = stage / f"{module}.py"   # beside the spec: the builder imports it there
        shutil.copy2(slave_file(slave), script)
        built = build_pythonfmu(script, builder=builder, project=project, work=Path(tmp),
                                flags=("--handle-state", "--serialize-state"))
        tool = f"{builder} {importlib.metadata.version(builder)}"
        finish(built, output, fmi=fmi, work=Path(tmp), documentation=description.documentation(spec),
               describe=lambda root: description.finish_description(root, spec, fmi=fmi, tool=tool))
    return output
