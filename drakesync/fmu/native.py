"""`export_native_fmu(scenario_file, output, fmi=2|3)`: the scenario as a
self-contained co-simulation FMU, the native engine's C with FMI glue in C.

No Python on the host: the binary (`binaries/linux64/` for FMI 2,
`binaries/x86_64-linux/` for FMI 3) depends on the C library and libm only,
`needsExecutionTool="false"`.  The same C is in the FMU as its sources (FMI 2
`<SourceFiles>`, FMI 3 `sources/buildDescription.xml`), one translation
unit an importing tool compiles with the FMI headers:

    fmi2_glue.c / fmi3_glue.c     the FMI functions (package data, `c/`):
                                  the one translation unit
    fmi2_api.inc / fmi3_api.inc   the FMI functions the SSP parts share
                                  (package data, `c/`; `shared_sources`)
    glue_*.inc                    parameters, stepping, state (package data;
                                  glue_common.inc says which is what)
    network.inc                   the native engine's source for the
                                  scenario's arm models (`native.engine`)
    schedule.inc                  the arrival schedule's draw
                                  (drakesync/native/schedule.c)
    model_data.h                  this scenario: constants and the variable
                                  table (written here)
    fmi2_unsupported.inc / fmi3_. every other FMI function: logs, Error

Only `fmiN_glue.c` is a translation unit (`cc sources/*.c` builds the FMU);
every name in it but the FMI functions is static, so two of these FMUs
link into one program and load into one process side by side.  It needs
libm (`-lm`): FMI 2 cannot say so (FMI 3's build description names it),
and fmpy's cmake build (`fmpy.build.build_platform_binary`) links none:
pass `cmake_options={"CMAKE_C_STANDARD_LIBRARIES": "-lm"}` there.

The variables are the Diagram FMU's (`variables.variable_table`, same names,
kinds, units, start values, descriptions and value references), so a master
swaps one FMU for the other.  The parameters are read at exit-initialization
by the C glue with the scenario loader's rules and words (per-link delays
from their `communication.link_delays_I_J` parameters, each direction of a
directed graph's weights from its own).  Lossy or jittery links (a nonzero
`communication.loss` or `communication.jitter`) follow the arrival schedule
the glue draws at exit-initialization with `schedule.inc`, bit for bit the
Diagram FMU's (`communication.seed`, up to the longest of the bundled
duration, the master's stop time and `communication.horizon`).  With `external_trajectory = true` the
inputs `leader.q_d[j]`, `leader.qd_dot[j]`, `leader.qd_ddot[j]` replace the
scenario's sine, held over each doStep (`ds_hold_leader`) as the Diagram FMU fixes its ports.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.resources
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np

from drakesync.diagram import SignalLayout
from drakesync.errors import ExportError, UsageError
from drakesync.fmu import binary, description
from drakesync.fmu.variables import (
    BOOLEAN,
    HORIZON,
    INPUT,
    INTEGER,
    OUTPUT,
    PARAMETER,
    REAL,
    STRING,
    FmuSpec,
    gain_names,
    link_delay_name,
    model_identifier,
    pairs,
    spec_for,
    variable_table,
)
from drakesync.native import build, engine
from drakesync.network import leader_signal_names, robot_signal_names
from drakesync.plan import Plan, prepare
from drakesync.results import DIVERGENCE_RAD
from drakesync.scenario import Scenario, load_scenario
from drakesync.trajectory import trajectory_parameters

# The binary's compiler flags (also the source FMU's build description):
# the native engine's, hidden symbols but the FMI functions.
CFLAGS = ("-std=c99", "-O2", "-fno-math-errno", "-fPIC", "-fvisibility=hidden", "-Wall")
GLUE_FILES = ("glue_common.inc", "glue_messages.inc", "glue_network.inc", "glue_instance.inc",
              "glue_state.inc")
# ds_outputs' signals, in its argument order (core.c).
CORE_SIGNALS = ("q", "v", "e2", "tau")
KINDS = {PARAMETER: "DS_PARAMETER", INPUT: "DS_INPUT", OUTPUT: "DS_OUTPUT"}
TYPES = {REAL: "DS_REAL", STRING: "DS_STRING", BOOLEAN: "DS_BOOLEAN", INTEGER: "DS_INTEGER"}


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _c_array(ctype: str, name: str, values) -> str:
    items = ", ".join(repr(float(x)) if ctype == "double" else str(int(x)) for x in values)
    return f"static const {ctype} {name}[] = {{{items}}};\n"


def _indices(spec: FmuSpec, table) -> dict:
    """Table index of every parameter the glue reads: per gain (N, n), per
    weight and β (N, N, row the receiver i of K_ij; -1 where none), per
    delay (N, N, row the receiver i of the link j -> i; -1 where the delay
    is the file's) and the delay parameters in table order."""
    index = {v.name: k for k, v in enumerate(table)}
    n_robots, n = len(spec.robots), spec.n_joints
    gains = {}
    for key in ("kp", "kd"):
        per_joint = np.zeros((n_robots, n), dtype=int)
        for name, i, j in gain_names(spec, key):
            per_joint[i, slice(None) if j is None else j] = index[name]
        gains[key] = per_joint.ravel()
    weights = {}
    for key in ("weights", "beta"):
        m = np.full((n_robots, n_robots), -1)
        for name, a, b in pairs(spec, key):
            m[a, b] = index[name]
            if not spec.directed:
                m[b, a] = m[a, b]
        weights[key] = m.ravel()
    delay = np.full((n_robots, n_robots), -1)
    if spec.links is None:
        delay[:] = index["communication.delay"]
        np.fill_diagonal(delay, -1)
    else:
        for sender, receiver in spec.links:
            delay[receiver, sender] = index[link_delay_name(sender, receiver)]
    return {"index": index, "gains": gains, "pairs": weights, "delay": delay.ravel(),
            "delays": sorted(set(delay.ravel().tolist()) - {-1})}


def _contiguous_starts(table, n_robots: int, n: int) -> tuple[int, int, int]:
    """Table indices of the first torque input, leader input and output;
    ExportError where one of the three groups is not contiguous (the glue
    reads each as one array)."""
    index = {v.name: k for k, v in enumerate(table)}
    taus = [index[name] for names in robot_signal_names(n_robots, "tau_ext", n) for name in names]
    leader = [index[name] for names in leader_signal_names(n) for name in names]
    outputs = [k for k, v in enumerate(table) if v.kind == OUTPUT]
    for group in (taus, leader, outputs):
        if group != list(range(group[0], group[0] + len(group))):
            raise ExportError("the variable table's inputs or outputs are not contiguous")
    return taus[0], leader[0], outputs[0]


def _arrays(scenario: Scenario, found: dict, robot_model: np.ndarray) -> str:
    """model_data.h's constant arrays: the scenario's and the parameters'
    table indices (`_indices`)."""
    n = scenario.n_joints
    p = trajectory_parameters(scenario)
    q0 = np.array([r.q0 for r in scenario.robots], dtype=float)
    v0 = np.array([r.v0 if r.v0 is not None else [0.0] * n for r in scenario.robots], dtype=float)
    return (_c_array("int", "DS_OUTPUT_SIGNALS", [CORE_SIGNALS.index(k) for k in SignalLayout.PER_ROBOT])
            + _c_array("int", "DS_MODEL", robot_model)
            + _c_array("double", "DS_SCALE", [scenario.controller_model.mass_scale] * scenario.n_robots)
            + _c_array("double", "DS_TRAJ", np.concatenate([p["offset"], p["amplitude"],
                                                             p["frequency"], p["phase"]]))
            + _c_array("double", "DS_Q0", q0.ravel()) + _c_array("double", "DS_V0", v0.ravel())
            + _c_array("int", "DS_KP_INDEX", found["gains"]["kp"])
            + _c_array("int", "DS_KD_INDEX", found["gains"]["kd"])
            + _c_array("int", "DS_WEIGHT_INDEX", found["pairs"]["weights"])
            + _c_array("int", "DS_BETA_INDEX", found["pairs"]["beta"])
            + _c_array("int", "DS_DELAY_INDEX", found["delay"])
            + _c_array("int", "DS_DELAY_PARAMETERS", found["delays"])
            + _c_array("double", "DS_DELAY_FILE", _file_delays(scenario).ravel()))


def model_data(plan: Plan, spec: FmuSpec, table, *, token: str, robot_model: np.ndarray) -> str:
    """The text of model_data.h: the scenario's constants and variable table."""
    scenario = plan.scenario
    n_robots = scenario.n_robots
    found = _indices(spec, table)
    index = found["index"]
    rows = [f"    {{{_c_string(v.name)}, {KINDS[v.kind]}, {TYPES[v.type]},"
            f" {0.0 if v.type == STRING else float(v.start)!r}}}," for v in table]
    tau_ext, leader, outputs = _contiguous_starts(table, n_robots, scenario.n_joints)
    sim = scenario.simulation
    lines = [
        f"/* Generated by drakesync.fmu.native for scenario '{scenario.name}': do not edit. */",
        f"#define DS_TOKEN {_c_string(token)}",
        f"#define DS_SCENARIO {_c_string(scenario.name)}",
        f"#define DS_N_ROBOTS {n_robots}",
        f"#define DS_MAX_LINKS {max(1, n_robots * (n_robots - 1))}",
        f"#define DS_N_VARS {len(table)}",
        f"#define DS_PERIOD {float(scenario.communication.period)!r}",
        f"#define DS_DURATION {float(sim.duration)!r}",
        f"#define DS_LOG_PERIOD {float(sim.log_period)!r}",
        f"#define DS_DIVERGENCE {float(DIVERGENCE_RAD)!r}",
        f"#define DS_METHOD {engine.METHODS[engine.DEFAULT_METHOD]}",
        f"#define DS_SUBSTEPS {engine.default_substeps(plan)}",   # as the native engine
        f"#define DS_HAS_BETA {int(spec.has_beta)}",
        f"#define DS_DIRECTED {int(spec.directed)}",
        f"#define DS_N_DELAYS {len(found['delays'])}",
        f"#define DS_START_MODEL {_c_string(str(spec.start['communication.model']))}",
        *(f"#define DS_INDEX_{macro} {index[name]}" for macro, name in (
            ("LOSS", "communication.loss"), ("JITTER", "communication.jitter"),
            ("SEED", "communication.seed"), ("HORIZON", HORIZON), ("LAMBDA", "gains.lambda"),
            ("EXTERNAL", "external_trajectory"))),
        f"#define DS_INDEX_TAU_EXT {tau_ext}",
        f"#define DS_INDEX_LEADER {leader}",
        f"#define DS_INDEX_OUTPUTS {outputs}",
        "",
        "enum { DS_PARAMETER, DS_INPUT, DS_OUTPUT };",
        "enum { DS_REAL, DS_STRING, DS_BOOLEAN, DS_INTEGER };",
        "typedef struct { const char *name; int kind, type; double start; } ds_variable;",
        "static const ds_variable DS_VARIABLES[DS_N_VARS] = {", *rows, "};",
        "",
    ]
    return "\n".join(lines) + _arrays(scenario, found, robot_model)


def _file_delays(scenario: Scenario) -> np.ndarray:
    """(N, N), row the receiver i of the link j -> i: the file's delay (s)
    of every pair, used where the pair has no delay parameter (a link a
    master makes by raising a weight)."""
    comm = scenario.communication
    if comm.link_delays is None:
        return np.full((scenario.n_robots,) * 2, float(comm.delay))
    return np.asarray(comm.link_delays, float).T


def unsupported(*, fmi: int, defined: set[str]) -> str:
    """C definitions of every FMI function of the headers not in `defined`:
    a status function logs and returns Error, an instantiation returns NULL."""
    out = [f"/* Generated by drakesync.fmu.native from fmi{fmi}FunctionTypes.h: do not edit. */"]
    for f in binary.fmi_functions(fmi, defined=defined):
        if f.returns_status:
            first = f.parameters[0][1]
            body = (f"    return ({f.returns})glue_unsupported({first} ? INSTANCE({first}) : NULL,"
                    f" \"{f.name}\");")
        else:
            body = "    return NULL;"
        out.append(f"{f.returns} {f.name}({f.declaration})\n{{\n{body}\n}}\n")
    return "\n".join(out)


def shared_sources(unit_text: str, *, fmi: int) -> dict[str, str]:
    """By file name: the FMI functions every drakesync C FMU shares
    (`c/fmiN_api.inc`, which the translation unit `unit_text` includes) and,
    generated, every FMI function neither defines (`unsupported`)."""
    api = f"fmi{fmi}_api.inc"
    text = _glue_text(api)
    defined = binary.defined_functions(unit_text + text)
    return {api: text, f"fmi{fmi}_unsupported.inc": unsupported(fmi=fmi, defined=defined)}


def _glue_text(name: str) -> str:
    return (importlib.resources.files("drakesync.fmu") / "c" / name).read_text()


def _schedule_text() -> str:
    return (importlib.resources.files("drakesync.native") / "schedule.c").read_text()


def stage_sources(plan: Plan, spec: FmuSpec, folder: Path, *, fmi: int) -> tuple[list[str], str]:
    """Writes the FMU's C sources of the plan into folder; returns their
    names (the translation unit first) and the FMU's token (GUID), a hash of
    them."""
    build.require_compiler()
    source, _, robot_model = engine.generate_source(plan)
    table = variable_table(spec)
    glue = _glue_text(f"fmi{fmi}_glue.c")
    files = {
        f"fmi{fmi}_glue.c": glue,
        **{name: _glue_text(name) for name in GLUE_FILES},
        "network.inc": f"static {engine.ARM_TERMS};   /* internal linkage (C99 6.2.2) */\n" + source,
        "schedule.inc": _schedule_text(),
        "model_data.h": "",
        **shared_sources(glue, fmi=fmi),
    }
    untokened = model_data(plan, spec, table, token="", robot_model=robot_model)
    digest = hashlib.sha256("\0".join([*files.values(), untokened]).encode()).digest()
    token = "{" + str(uuid.UUID(bytes=digest[:16], version=4)) + "}"
    files["model_data.h"] = model_data(plan, spec, table, token=token, robot_model=robot_model)
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (folder / name).write_text(text)
    return list(files), token


def compile_binary(sources: Path, unit: str, output: Path) -> None:
    """Compiles translation unit sources/unit into the shared library output
    (with fmpy's FMI headers); ExportError where cc fails."""
    words = build.require_compiler()
    command = [*words, *CFLAGS, "-shared", "-I", str(sources), "-I", str(binary.headers()),
               "-o", str(output), str(sources / unit), "-lm"]
    run = subprocess.run(command, capture_output=True, text=True)
    if run.returncode != 0:
        first = next((line for line in run.stderr.splitlines() if "error" in line), "no output")
        raise ExportError(f"cc failed to build the native FMU's binary ({run.returncode}): {first[:200]}")


def _variable_fmi2(parent, v, vr: int) -> None:
    node = ElementTree.SubElement(parent, "ScalarVariable", name=v.name, valueReference=str(vr),
                                  description=v.description, causality=v.kind,
                                  variability="fixed" if v.kind == PARAMETER else "continuous")
    typed = ElementTree.SubElement(node, {REAL: "Real", STRING: "String", BOOLEAN: "Boolean",
                                          INTEGER: "Integer"}[v.type])
    if v.kind != OUTPUT:
        typed.set("start", _xml_value(v))


def _variable_fmi3(parent, v, vr: int) -> None:
    tag = {REAL: "Float64", STRING: "String", BOOLEAN: "Boolean", INTEGER: "Int32"}[v.type]
    node = ElementTree.SubElement(parent, tag, name=v.name, valueReference=str(vr),
                                  description=v.description, causality=v.kind,
                                  variability="fixed" if v.kind == PARAMETER else "continuous")
    if v.kind == OUTPUT:
        return
    if v.type == STRING:
        ElementTree.SubElement(node, "Start", value=_xml_value(v))
    else:
        node.set("start", _xml_value(v))


def _xml_value(v) -> str:
    if v.type == BOOLEAN:
        return "true" if v.start else "false"
    if v.type == INTEGER:
        return str(int(v.start))
    return str(v.start) if v.type == STRING else repr(float(v.start))


def model_description(spec: FmuSpec, *, fmi: int, token: str, sources: list[str]) -> bytes:
    """modelDescription.xml of the native FMU."""
    table = variable_table(spec)
    ident = spec.model_identifier
    version = spec.versions["drakesync"]
    root = ElementTree.Element("fmiModelDescription", {
        "fmiVersion": f"{fmi}.0", "modelName": ident, ("guid" if fmi == 2 else "instantiationToken"): token,
        "description": description.model_description_text(spec), "author": "drakesync",
        "license": "BSD-3-Clause", "version": version, "variableNamingConvention": "structured"})
    cs = ElementTree.SubElement(root, "CoSimulation", {
        "modelIdentifier": ident, "needsExecutionTool": "false",
        "canHandleVariableCommunicationStepSize": "true", "canBeInstantiatedOnlyOncePerProcess": "false",
        ("canGetAndSetFMUstate" if fmi == 2 else "canGetAndSetFMUState"): "true",
        ("canSerializeFMUstate" if fmi == 2 else "canSerializeFMUState"): "true"})
    if fmi == 2:
        cs.set("canInterpolateInputs", "false")
        cs.set("canNotUseMemoryManagementFunctions", "true")
        files = ElementTree.SubElement(cs, "SourceFiles")
        ElementTree.SubElement(files, "File", name=sources[0])
    categories = ElementTree.SubElement(root, "LogCategories")
    for name in ("logStatusWarning", "logStatusDiscard", "logStatusError", "logAll"):
        ElementTree.SubElement(categories, "Category", name=name)
    ElementTree.SubElement(root, "DefaultExperiment", startTime="0.0", stopTime=repr(spec.duration),
                           stepSize=repr(spec.period))
    variables = ElementTree.SubElement(root, "ModelVariables")
    if fmi == 3:
        ElementTree.SubElement(variables, "Float64", name="time", valueReference="0",
                               description="simulation time", causality="independent",
                               variability="continuous")
    for k, v in enumerate(table):
        (_variable_fmi2 if fmi == 2 else _variable_fmi3)(variables, v, k + fmi - 2)
    structure = ElementTree.SubElement(root, "ModelStructure")
    if fmi == 3:
        outputs = [str(k + 1) for k, v in enumerate(table) if v.kind == OUTPUT]
        for tag in ("Output", "InitialUnknown"):
            for vr in outputs:
                ElementTree.SubElement(structure, tag, valueReference=vr)
    description.finish_description(root, spec, fmi=fmi, tool="native C core")
    ElementTree.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ElementTree.tostring(root, encoding="utf-8")


def build_description(sources: list[str], ident: str) -> bytes:
    """FMI 3 sources/buildDescription.xml: one translation unit."""
    root = ElementTree.Element("fmiBuildDescription", fmiVersion="3.0")
    config = ElementTree.SubElement(root, "BuildConfiguration", modelIdentifier=ident)
    fileset = ElementTree.SubElement(config, "SourceFileSet", language="C99",
                                     compilerOptions=" ".join(CFLAGS))
    ElementTree.SubElement(fileset, "SourceFile", name=sources[0])
    ElementTree.SubElement(config, "Library", name="m")
    ElementTree.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ElementTree.tostring(root, encoding="utf-8")


def _documentation(spec: FmuSpec, fmi: int) -> str:
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{spec.scenario_name}</title></head><body>
<h1>{description.model_description_text(spec)}</h1>
<p>Exported by drakesync {spec.versions['drakesync']} (native C core). Self-contained: the
binary needs only the C library and libm; no Python, no Drake. The same C is in
<code>sources/</code> ({'modelDescription SourceFiles' if fmi == 2 else 'buildDescription.xml'}):
one translation unit, compiled with the FMI {fmi} headers and <code>-lm</code>.</p>
<p>With the parameter <code>external_trajectory</code> true, the inputs <code>leader.q_d[j]</code>,
<code>leader.qd_dot[j]</code>, <code>leader.qd_ddot[j]</code> replace the scenario's sine, held
over each communication step.</p>
</body></html>
"""


def write_zip(path: Path, members: dict[str, bytes]) -> None:
    """A zip archive of members (name -> bytes) at path, the same bytes for
    the same members (fixed dates, sorted names), written under a temporary
    name and renamed."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in sorted(members.items()):
            info = zipfile.ZipInfo(name, date_time=(2020, 1, 1, 0, 0, 0))
            info.external_attr = (0o755 if name.endswith(".so") else 0o644) << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, data)
    tmp.replace(path)


def export_native_fmu(scenario_file: str | Path, output: str | Path, *, fmi: int = 2,
                      overrides: dict | None = None) -> Path:
    """Builds the native FMU of a scenario file (with key-path overrides) at
    `output`; returns its path.  ScenarioError for a scenario it cannot
    carry, UsageError for a bad `fmi`, ExportError / RunRefused (no C
    compiler) when the build fails."""
    if fmi not in binary.PLATFORMS:
        raise UsageError(f"--fmi {fmi}: use 2 or 3")
    plan = prepare(load_scenario(scenario_file, overrides=overrides))       # derived once, read below
    ident = model_identifier(plan.scenario.name)
    spec = spec_for(plan, scenario_file="", model_identifier=ident, module_name="",
                    versions={"drakesync": importlib.metadata.version("drakesync")})
    output = Path(output)
    with tempfile.TemporaryDirectory(prefix="drakesync_native_fmu_") as tmp:
        folder = Path(tmp) / "sources"
        names, token = stage_sources(plan, spec, folder, fmi=fmi)
        library = Path(tmp) / f"{ident}.so"
        compile_binary(folder, names[0], library)
        members = {f"sources/{name}": (folder / name).read_bytes() for name in names}
        if fmi == 3:
            members["sources/buildDescription.xml"] = build_description(names, ident)
        members[f"binaries/{binary.PLATFORMS[fmi]}/{ident}.so"] = library.read_bytes()
        members["modelDescription.xml"] = model_description(spec, fmi=fmi, token=token, sources=names)
        members["documentation/index.html"] = _documentation(spec, fmi).encode()
        output.parent.mkdir(parents=True, exist_ok=True)
        write_zip(Path(tmp) / "out.fmu", members)
        shutil.move(str(Path(tmp) / "out.fmu"), output)
    return output
