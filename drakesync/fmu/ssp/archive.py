"""`export_ssp(scenario_file, output)`: a scenario's network composed robot
by robot as an SSP 1.0 archive (System Structure and Parameterization):

    SystemStructure.ssd     one ssd:Component per robot and the network,
                            typed connectors, every connection, the default
                            experiment with the master step h (and libcosim's
                            osp:FixedStepAlgorithm annotation)
    resources/robotK.fmu    (FMI 2, or FMI 3 with fmi=3) robot K's arm and controller (`parts.robot_part`)
    resources/network.fmu   every link's delay line, loss, jitter, seed
    resources/torques.fmu   the robots' external torques, held at its
                            parameters (0), wired to each robot's tau_ext
    resources/*.ssv         the parameter sets (gains, weights; delays,
                            loss, jitter, seed, β; torques) bound to their
                            components, each named PARAMETER_SET

fmu/README.md says how each master runs it.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from xml.etree import ElementTree

from drakesync.errors import UsageError
from drakesync.fmu import binary
from drakesync.fmu.ssp import build, parts
from drakesync.fmu.ssp.parts import Kind, Part, Type
from drakesync.network import robot_name
from drakesync.plan import Plan, prepare
from drakesync.scenario import load_scenario

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
PARAMETER_SET = "initialValues"       # ecospy's init(parameter_set=...) names it
NETWORK = "network"

for _prefix, _uri in (("ssd", SSD), ("ssc", SSC), ("ssv", SSV), ("osp", OSP)):
    ElementTree.register_namespace(_prefix, _uri)


def _q(ns: str, tag: str) -> str:
    return f"{{{ns}}}{tag}"


def connections(plan: Plan) -> list[tuple[str, str, str, str]]:
    """(start component, start connector, end component, end connector) of
    every connection: each robot's message, period and beta_digest to the network, the
    network's deliveries and held_until to each robot, the torques
    component's robotK.tau_ext[j] to robot K's tau_ext[j]."""
    net, n = plan.network, plan.network.n_joints
    out = []
    for i in range(net.n_robots):
        name = robot_name(i)
        out += [(name, signal, NETWORK, f"{name}.{signal}") for signal in parts.message_names("", n)]
        out.append((name, "period", NETWORK, f"{name}.period"))
        out.append((name, "beta_digest", NETWORK, f"{name}.beta_digest"))
        out.append((NETWORK, "held_until", name, "held_until"))
        senders = [link.sender for link in net.incoming(i)]
        out += [(NETWORK, f"{name}.{signal}", name, signal) for signal in parts.delivery_names(senders, n)]
        out += [(parts.TORQUES, f"{name}.{signal}", name, signal) for signal in parts.joints("tau_ext", n)]
    return out


def _component(elements, part: Part, *, source: str, parameters: str, wired: set[str]) -> None:
    """Part's ssd:Component: a connector for each parameter, output and
    wired input (every input is wired: FMPy's runner refuses an input
    connector without a connection)."""
    component = ElementTree.SubElement(elements, _q(SSD, "Component"), name=part.name, source=source,
                                       type="application/x-fmu-sharedlibrary")
    connectors = ElementTree.SubElement(component, _q(SSD, "Connectors"))
    for v in part.variables:
        if v.kind == Kind.INPUT and v.name not in wired:
            continue
        connector = ElementTree.SubElement(connectors, _q(SSD, "Connector"), name=v.name,
                                           kind=v.kind.name.lower())
        ElementTree.SubElement(connector, _q(SSC, "Real" if v.type == Type.REAL else "Integer"))
    bindings = ElementTree.SubElement(component, _q(SSD, "ParameterBindings"))
    ElementTree.SubElement(bindings, _q(SSD, "ParameterBinding"), source=parameters)


def system_structure(plan: Plan, all_parts: list[Part]) -> bytes:
    """SystemStructure.ssd."""
    name = plan.scenario.name
    root = ElementTree.Element(_q(SSD, "SystemStructureDescription"), version="1.0", name=name,
                               generationTool="drakesync")
    system = ElementTree.SubElement(root, _q(SSD, "System"), name=name,
                                    description="robots and network composed robot by robot")
    elements = ElementTree.SubElement(system, _q(SSD, "Elements"))
    wiring = connections(plan)
    for part in all_parts:
        _component(elements, part, source=f"resources/{part.name}.fmu",
                   parameters=f"resources/{part.name}.ssv",
                   wired={end_connector for _, _, end, end_connector in wiring if end == part.name})
    wires = ElementTree.SubElement(system, _q(SSD, "Connections"))
    for start, start_connector, end, end_connector in wiring:
        ElementTree.SubElement(wires, _q(SSD, "Connection"), startElement=start,
                               startConnector=start_connector, endElement=end, endConnector=end_connector)
    experiment = ElementTree.SubElement(root, _q(SSD, "DefaultExperiment"), startTime="0.0",
                                        stopTime=repr(plan.grid.duration))
    annotations = ElementTree.SubElement(experiment, _q(SSD, "Annotations"))
    annotation = ElementTree.SubElement(annotations, _q(SSC, "Annotation"), type="com.opensimulationplatform")
    algorithm = ElementTree.SubElement(annotation, _q(OSP, "Algorithm"))
    ElementTree.SubElement(algorithm, _q(OSP, "FixedStepAlgorithm"), baseStepSize=repr(plan.grid.period))
    ElementTree.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ElementTree.tostring(root, encoding="utf-8")


def parameter_set(part: Part) -> bytes:
    """The part's .ssv: its parameters' values (the scenario's)."""
    root = ElementTree.Element(_q(SSV, "ParameterSet"), version="1.0", name=PARAMETER_SET)
    values = ElementTree.SubElement(root, _q(SSV, "Parameters"))
    for v in part.variables:
        if v.kind != Kind.PARAMETER:
            continue
        parameter = ElementTree.SubElement(values, _q(SSV, "Parameter"), name=v.name)
        if v.type == Type.REAL:
            ElementTree.SubElement(parameter, _q(SSV, "Real"), value=repr(float(v.start)),
                                   **({"unit": v.unit} if v.unit else {}))
        else:
            ElementTree.SubElement(parameter, _q(SSV, "Integer"), value=str(int(v.start)))
    ElementTree.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ElementTree.tostring(root, encoding="utf-8")


def export_ssp(scenario_file: str | Path, output: str | Path, *, overrides: dict | None = None,
               fmi: int = 2) -> Path:
    """Writes the SSP archive of a scenario file (with key-path overrides)
    at `output`, its FMUs of FMI version `fmi`; returns its path.
    ScenarioError (one line) for a scenario a composed network cannot carry
    (`parts.check_composable`), UsageError for a bad `fmi`."""
    if fmi not in binary.PLATFORMS:
        raise UsageError(f"--fmi {fmi}: use 2 or 3")
    plan = prepare(load_scenario(scenario_file, overrides=overrides))
    network = parts.network_part(plan)         # first: it refuses what a composed network cannot carry
    all_parts = [*build.robot_parts(plan), network, parts.torques_part(plan)]
    output = Path(output)
    with tempfile.TemporaryDirectory(prefix="drakesync_ssp_") as tmp:
        members = {"SystemStructure.ssd": system_structure(plan, all_parts)}
        for part in all_parts:
            fmu = build.build_fmu(plan, part, Path(tmp) / f"{part.name}.fmu", fmi=fmi)
            members[f"resources/{part.name}.fmu"] = fmu.read_bytes()
            members[f"resources/{part.name}.ssv"] = parameter_set(part)
        build.write_zip(output, members)
    return output
