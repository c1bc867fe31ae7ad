"""The FMU's model description, finished after pythonfmu wrote it, and its
documentation: what both FMI versions get the same way.

`finish_description(root, spec, fmi=...)` adds to pythonfmu's XML:
- `UnitDefinitions` and a `unit` on every variable that has one
  (`variables.UNITS`);
- ModelStructure with `dependencies=""` on every output and initial unknown:
  the outputs change only in doStep, never directly with an input, so a
  master sees no algebraic loop when an output is wired back into an input
  through another FMU (FMI 2 also gets the `InitialUnknowns` pythonfmu
  leaves out);
- `generationTool` naming drakesync and its version (and the FMI library).
"""

from __future__ import annotations

from xml.etree import ElementTree

from drakesync.fmu.variables import UNITS, variable_table


def model_description_text(spec: dict) -> str:
    """The model's one-line description."""
    return (f"drakesync network '{spec['scenario_name']}': {len(spec['robots'])} robots,"
            f" {spec['n_joints']} joints each, communication period h = {spec['period']:g} s")


def _unit_definitions(root: ElementTree.Element, used: list[str]) -> None:
    for old in root.findall("UnitDefinitions"):
        root.remove(old)
    definitions = ElementTree.Element("UnitDefinitions")
    for name in used:
        unit = ElementTree.SubElement(definitions, "Unit", name=name)
        ElementTree.SubElement(unit, "BaseUnit", {k: str(v) for k, v in UNITS[name].items()})
    # FMI 2 and 3 both want it right after CoSimulation.
    position = list(root).index(root.find("CoSimulation")) + 1
    root.insert(position, definitions)


def _set_units(root: ElementTree.Element, units: dict[str, str], *, fmi: int) -> None:
    for node in root.find("ModelVariables"):
        unit = units.get(node.get("name"))
        if unit is None:
            continue
        typed = node if fmi == 3 else node.find("Real")
        typed.set("unit", unit)


def _structure_fmi2(root: ElementTree.Element) -> None:
    variables = list(root.find("ModelVariables"))
    outputs = [str(k + 1) for k, v in enumerate(variables) if v.get("causality") == "output"]
    structure = root.find("ModelStructure")
    if structure is None:
        structure = ElementTree.SubElement(root, "ModelStructure")
    structure.clear()
    for tag in ("Outputs", "InitialUnknowns"):
        group = ElementTree.SubElement(structure, tag)
        for index in outputs:
            ElementTree.SubElement(group, "Unknown", index=index, dependencies="")


def _structure_fmi3(root: ElementTree.Element) -> None:
    for node in root.find("ModelStructure"):
        if node.tag in ("Output", "InitialUnknown"):
            node.set("dependencies", "")


def finish_description(root: ElementTree.Element, spec: dict, *, fmi: int, tool: str) -> None:
    """Finishes pythonfmu's model description `root` in place (module doc)."""
    table = variable_table(spec)
    units = {v.name: v.unit for v in table if v.unit is not None}
    if fmi == 3:
        units["time"] = "s"
    used = [name for name in UNITS if name in units.values()]
    _unit_definitions(root, used)
    _set_units(root, units, fmi=fmi)
    (_structure_fmi2 if fmi == 2 else _structure_fmi3)(root)
    root.set("generationTool", f"drakesync {spec['versions']['drakesync']} ({tool})")


def documentation(spec: dict) -> str:
    """documentation/index.html: what the host needs."""
    v = spec["versions"]
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{spec['scenario_name']}</title></head><body>
<h1>{model_description_text(spec)}</h1>
<p>Exported by drakesync {v['drakesync']}. The FMU carries the scenario, its model files and
drakesync itself (resources/); it runs the Drake Diagram in the host's Python.</p>
<h2>What the host needs</h2>
<ul>
<li>CPython {v['python']} (the exporting minor version) with drake=={v['drake']}, numpy and scipy.</li>
<li>A Python host (fmpy, libcosimpy) provides that Python itself. A C or C++ master (ecos, any FMI
tool) needs a Python built with a shared libpython (--enable-shared): set
<code>DRAKESYNC_FMU_PYTHON</code> to that environment (its folder or its python), or export with
<code>drakesync export-fmu --python ENV</code> to record it. The FMU's binary loads the library
itself (no LD_PRELOAD).</li>
<li>Linux x86_64 (Drake has no Windows wheels).</li>
</ul>
<p>Where something is missing, instantiation fails with one log line naming it.</p>
</body></html>
"""
