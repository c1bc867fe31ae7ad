"""The compiled controller (Drake C++ systems) against the Python reference
`SyncController`: same ports, same dependencies, same trajectories."""


import numpy as np
import pytest
from paths import PAPER

from drakesync.controller import SyncController
from drakesync.controller_compiled import CompiledSyncController
from drakesync.diagram import build_network
from drakesync.network import Network
from drakesync.random_networks import random_network
from drakesync.scenario import load_scenario, with_overrides
from drakesync.simulate import simulate

AGREEMENT_RAD = 1e-9


def _paper(delay=0.5, model="paper"):
    return load_scenario(PAPER, overrides={"communication.delay": delay,
                                           "communication.model": model})


def _random10(model):
    # Per-link delays: whole periods in [0, 0.3] s, zero-step links included,
    # so that robots have several own-history lines (`paper` model).
    return random_network(10, 7, delay=0.3, per_link_delays=True, model=model)


SCENARIOS = {
    "paper": lambda: _paper(),
    "paper-local": lambda: _paper(model="local"),
    "paper-direct": lambda: _paper(delay=0.0),
    "random10-paper": lambda: _random10("paper"),
    "random10-local": lambda: _random10("local"),
    "random10-direct": lambda: with_overrides(_random10("paper"), {
        "communication.link_delays": None, "communication.delay": 0.0}),
}


def _ports(system):
    inputs = [(system.get_input_port(k).get_name(), system.get_input_port(k).size())
              for k in range(system.num_input_ports())]
    outputs = [(system.get_output_port(k).get_name(), system.get_output_port(k).size())
               for k in range(system.num_output_ports())]
    return inputs, outputs


@pytest.mark.parametrize("name", SCENARIOS)
def test_same_ports_and_dependencies_as_python(name):
    network = Network.from_scenario(SCENARIOS[name]())
    for i in range(network.n_robots):
        python = SyncController(network=network, robot_index=i)
        compiled = CompiledSyncController(network=network, robot_index=i)
        assert _ports(compiled) == _ports(python)
        assert compiled.num_continuous_states() == python.num_continuous_states() == 4
        for k in range(len(network.incoming(i))):
            for a, b in zip(compiled.get_neighbor_input_ports(k),
                            python.get_neighbor_input_ports(k)):
                assert a.get_name() == b.get_name()
        paper = network.model == "paper" and not network.direct
        for steps in network.own_history_steps(i) if paper else []:
            assert (compiled.get_own_history_input_port(steps).get_name()
                    == python.get_own_history_input_port(steps).get_name())
        state = compiled.get_state_input_port().get_index()
        q = compiled.get_q_output_port().get_index()
        for k in range(compiled.num_input_ports()):
            # q needs the robot's own state only.
            assert compiled.HasDirectFeedthrough(k, q) == (k == state)
            if compiled.get_input_port(k).get_name().endswith(".e2"):
                # e2 and the message never need a neighbour's e2 (τ = 0 loop).
                for out in (compiled.get_e2_output_port(), compiled.get_message_output_port()):
                    assert not compiled.HasDirectFeedthrough(k, out.get_index())
            # Everything a Python output needs, the compiled one needs too.
            for out in range(compiled.num_output_ports()):
                if python.HasDirectFeedthrough(k, out):
                    assert compiled.HasDirectFeedthrough(k, out)


def _run(scenario, controller, duration):
    return simulate(with_overrides(scenario, {
        "simulation.controller": controller, "simulation.duration": duration}))


@pytest.mark.parametrize("name,duration", [
    ("paper", 3.0), ("paper-local", 3.0), ("paper-direct", 2.0),
    ("random10-paper", 1.0), ("random10-local", 1.0), ("random10-direct", 1.0)])
def test_same_trajectories_as_python(name, duration):
    """Both Diagrams have the same states and the same integrator (the
    scenario's error-controlled one), so they take the same steps; the
    trajectories agree to rounding.  3 s covers the 2τ = 1 s
    of the `paper` model's coupling; 1 s covers the random network's 0.3 s."""
    scenario = SCENARIOS[name]()
    python, compiled = (_run(scenario, c, duration) for c in ("python", "compiled"))
    assert python.t.shape == compiled.t.shape and python.t[-1] == pytest.approx(duration)
    assert np.max(np.abs(compiled.q - python.q)) < AGREEMENT_RAD
    assert np.max(np.abs(compiled.e2 - python.e2)) < AGREEMENT_RAD
    assert np.max(np.abs(compiled.v - python.v)) < 1e3 * AGREEMENT_RAD
    assert np.max(np.abs(compiled.tau - python.tau)) < 1e5 * AGREEMENT_RAD
    # The runs moved: the comparison is not between two resting networks.
    assert np.max(np.abs(python.q[-1] - python.q[0])) > 0.1


def test_compiled_runs_no_python_per_step():
    """The compiled network has no Python LeafSystem (each would cost a
    Python call per evaluation)."""
    net = build_network(with_overrides(_paper(), {"simulation.controller": "compiled"}))
    for system in net.diagram.GetSystems():
        assert not isinstance(system, SyncController)
        assert type(system).__module__.startswith("pydrake") or isinstance(
            system, CompiledSyncController), system.get_name()
    for controller in net.controllers:
        for leaf in controller.GetSystems():
            assert type(leaf).__module__.startswith("pydrake"), leaf.get_name()
