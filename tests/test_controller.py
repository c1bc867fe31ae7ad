"""Both controllers declare the ports their docstrings' `.. pydrake_system::`
blocks name, as pydrake's own systems document theirs."""

import re

import pytest
from paths import PAPER

from drakesync.controller import SyncController
from drakesync.controller_compiled import CompiledSyncController
from drakesync.network import Network
from drakesync.scenario import load_scenario, with_overrides


def _port_block(cls) -> dict[str, list[str]]:
    """input_ports and output_ports of the class's pydrake_system block:
    each a pattern (robotJ: any robot, S: any number of periods), with the
    wiring it applies to."""
    block = cls.__doc__.split(".. pydrake_system::", 1)[1]
    ports, key = {"input_ports": [], "output_ports": []}, None
    for line in block.splitlines():
        line = line.strip()
        if line.rstrip(":") in ports:
            key = line.rstrip(":")
        elif line.startswith("- ") and key:
            ports[key].append(line[2:])
    return ports


def _matches(entry: str, name: str) -> bool:
    pattern = entry.split(" (")[0]
    pattern = re.escape(pattern).replace("robotJ", r"robot\d+").replace(r"\ S", r"\ \d+")
    return re.fullmatch(pattern, name) is not None


def _declared(system, kind: str) -> list[str]:
    if kind == "input_ports":
        return [system.get_input_port(k).get_name() for k in range(system.num_input_ports())]
    return [system.get_output_port(k).get_name() for k in range(system.num_output_ports())]


@pytest.mark.parametrize("cls", [SyncController, CompiledSyncController])
@pytest.mark.parametrize("delay", [0.0, 0.5])
def test_declared_ports_are_the_documented_ones(cls, delay):
    block = _port_block(cls)
    network = Network.from_scenario(with_overrides(load_scenario(PAPER), {"communication.delay": delay}))
    system = cls(network=network, robot_index=0)
    for kind, entries in block.items():
        declared = _declared(system, kind)
        for name in declared:
            assert any(_matches(entry, name) for entry in entries), f"{kind}: {name} undocumented"
        # every entry that applies to this wiring is declared
        wiring = "direct" if delay == 0 else "sampled"
        for entry in entries:
            applies = "(" not in entry or wiring in entry
            if applies:
                assert any(_matches(entry, name) for name in declared), f"{kind}: {entry} missing"
    assert _port_block(SyncController) == _port_block(CompiledSyncController)
