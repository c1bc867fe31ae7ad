"""The FMU's model description, finished after pythonfmu wrote it, and its
documentation: what both FMI versions get the same way.

`finish_description(root, spec, fmi=...)` adds to pythonfmu's XML:
- `UnitDefinitions` and a `unit` on every variable that has one
  (`variables.UNITS`); `min` / `max` where the scenario loader has a range
  (loss in [0, 1], delays, weights and gains >= 0, J and the seed; FMI's
  bounds are inclusive, so a gain of 0 is refused at exit-initialization);
- ModelStructure with `dependencies=""` on every output: the outputs
  change only in doStep, never directly with an input, so a master sees no
  algebraic loop when an output is wired back into an input through
  another FMU.  The initial unknowns (FMI 2 gets the `InitialUnknowns`
  pythonfmu leaves out) have no `dependencies`: in Initialization Mode an
  output follows the parameters (the controller's first torque, the gains)
  and, with `external_trajectory`, the leader's inputs: every known;
- `generationTool` naming drakesync and its version (and the FMI library).
"""

from __future__ import annotations

from xml.etree import ElementTree

from drakesync.fmu.variables import UNITS, FmuSpec, variable_table


def model_description_text(spec: FmuSpec) -> str:
    """The model's one-line description."""
    return (f"drakesync network '{spec.scenario_name}': {len(spec.robots)} robots,"
            f" {spec.n_joints} joints each, communication period h = {spec.period:g} s")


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


def _set_ranges(root: ElementTree.Element, table, *, fmi: int) -> None:
    ranges = {v.name: v for v in table if v.min is not None or v.max is not None}
    for node in root.find("ModelVariables"):
        v = ranges.get(node.get("name"))
        if v is None:
            continue
        typed = node if fmi == 3 else next(iter(node))
        for key in ("min", "max"):
            bound = getattr(v, key)
            if bound is not None:
                typed.set(key, repr(float(bound)) if isinstance(bound, float) else str(bound))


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
            unknown = ElementTree.SubElement(group, "Unknown", index=index)
            if tag == "Outputs":
                unknown.set("dependencies", "")


def _structure_fmi3(root: ElementTree.Element) -> None:
    for node in root.find("ModelStructure"):
        if node.tag == "Output":
            node.set("dependencies", "")
        elif node.tag == "InitialUnknown":
            node.attrib.pop("dependencies", None)
            node.attrib.pop("dependenciesKind", None)


def finish_description(root: ElementTree.Element, spec: FmuSpec, *, fmi: int, tool: str) -> None:
    """Finishes pythonfmu's model description `root` in place (module doc)."""
    table = variable_table(spec)
    units = {v.name: v.unit for v in table if v.unit is not None}
    if fmi == 3:
        units["time"] = "s"
    used = [name for name in UNITS if name in units.values()]
    _unit_definitions(root, used)
    _set_units(root, units, fmi=fmi)
    _set_ranges(root, table, fmi=fmi)
    (_structure_fmi2 if fmi == 2 else _structure_fmi3)(root)
    root.set("generationTool", f"drakesync {spec.versions['drakesync']} ({tool})")


def documentation(spec: FmuSpec) -> str:
    """documentation/index.html: what the host needs."""
    v = spec.versions
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{spec.scenario_name}</title></head><body>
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
