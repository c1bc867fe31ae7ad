"""The Diagram's structure and the controller's formulas, checked by hand."""


import numpy as np
import pytest
from paths import PAPER
from paths import RING5 as RING

from drakesync.controller import SyncController
from drakesync.diagram import build_network
from drakesync.engines.diagram import make_simulator
from drakesync.network import Network, laplacian
from drakesync.scenario import load_scenario


def _names(net):
    return {s.get_name() for s in net.diagram.GetSystems()}


@pytest.mark.parametrize("model", ["paper", "local"])
def test_paper_diagram_names_and_links(model):
    scenario = load_scenario(PAPER, overrides={"communication.model": model})
    net = build_network(scenario)
    names = _names(net)
    for i in (1, 2, 3):
        for part in ("plant", "controller", "inverse_dynamics"):
            assert f"robot{i}.{part}" in names
        assert (f"robot{i}.own_history" in names) == (model == "paper")
    links = {f"link {j}->{i}" for i in (1, 2, 3) for j in (1, 2, 3) if i != j}
    assert links <= names
    assert "trajectory" in names
    for name in links:
        line = net.delays[name]
        assert line.steps == 50  # 0.5 s / 0.01 s
        assert line.system.num_discrete_state_groups() == 1


def test_link_wiring_of_every_controller():
    scenario = load_scenario(RING)
    net = build_network(scenario)
    connections = net.diagram.connection_map()
    delays = np.asarray(scenario.communication.link_delays)
    for i, controller in enumerate(net.controllers):
        for k, link in enumerate(net.network.incoming(i)):
            (port,) = controller.get_neighbor_input_ports(k)
            source_system, source_port = connections[(controller, port.get_index())]
            assert source_system.get_name() == f"link {link.sender + 1}->{i + 1}"
            assert link.steps == round(delays[link.sender, i] / 0.01)
            delay = net.delays[source_system.get_name()].system
            upstream, upstream_port = connections[(delay, delay.get_input_port().get_index())]
            assert upstream is net.controllers[link.sender]
            assert upstream_port == net.controllers[link.sender].get_message_output_port().get_index()
    # Robot 1 receives from 2 (0.2 s) and 5 (0.35 s): two own-history lines.
    names = _names(net)
    assert {"robot1.own_history 20", "robot1.own_history 35"} <= names


def test_zero_delay_is_direct_and_has_no_algebraic_loop():
    scenario = load_scenario(PAPER, overrides={"communication.delay": 0})
    net = build_network(scenario)  # Build() throws on an algebraic loop
    assert net.delays == {}
    assert not any("link" in name for name in _names(net))
    controller = net.controllers[0]
    # q depends on the robot's state only; e2 never on neighbours' e2.
    assert not controller.HasDirectFeedthrough(
        controller.get_neighbor_input_ports(0)[1].get_index(),
        controller.get_e2_output_port().get_index())
    assert not controller.HasDirectFeedthrough(
        controller.get_neighbor_input_ports(0)[0].get_index(),
        controller.get_q_output_port().get_index())
    simulator = make_simulator(net)
    simulator.AdvanceTo(0.05)
    assert np.all(np.isfinite(simulator.get_context().get_continuous_state_vector().CopyToVector()))


def test_delay_lines_start_with_the_initial_messages():
    scenario = load_scenario(RING)
    net = build_network(scenario)
    simulator = make_simulator(net)
    context = simulator.get_context()
    q0 = np.array([r.q0 for r in scenario.robots])
    K = np.asarray(scenario.network.weights)
    for name, line in net.delays.items():
        sender = line.sender
        e2_0 = sum(K[sender, j] * (q0[sender] - q0[j]) for j in range(5))
        expected = np.tile(np.concatenate([q0[sender], e2_0]), line.steps + 1)
        state = line.system.GetMyContextFromRoot(context).get_discrete_state(0).value()
        np.testing.assert_allclose(state, expected, rtol=0, atol=1e-14, err_msg=name)
        assert not np.allclose(state, 0)


def _controller_context(controller, rng, n):
    context = controller.CreateDefaultContext()
    values = {}
    for k in range(controller.num_input_ports()):
        port = controller.get_input_port(k)
        values[port.get_name()] = rng.normal(size=port.size())
        port.FixValue(context, values[port.get_name()])
    z = rng.normal(size=2 * n)
    context.SetContinuousState(z)
    return context, values, z


@pytest.mark.parametrize("model", ["paper", "local", "direct"])
def test_controller_output_equals_spec_formulas(model):
    """One evaluation of robot1.controller against docs/specification.md written out."""
    delay = 0.0 if model == "direct" else 0.3
    spec_model = "paper" if model == "direct" else model
    scenario = load_scenario(RING, overrides={
        "communication.model": spec_model, "communication.link_delays": None,
        "communication.delay": delay,
        "gains.kp": [[10, 11], [12, 13], [14, 15], [16, 17], [18, 19]],
        "gains.lambda": [[1.5, 2.5]] * 5, "network.beta": [
            [0, 0.3, 0, 0, 0.9], [0.3, 0, 0.2, 0, 0], [0, 0.2, 0, 0.1, 0],
            [0, 0, 0.1, 0, 0.6], [0.9, 0, 0, 0.6, 0]]})
    network = Network.from_scenario(scenario)
    controller = SyncController(network=network, robot_index=0)
    rng = np.random.default_rng(7)
    context, u, z = _controller_context(controller, rng, 2)
    q, v = u["state"][:2], u["state"][2:]
    q_d, qd_dot, qd_ddot = u["q_d"], u["qd_dot"], u["qd_ddot"]
    z1, z2 = z[:2], z[2:]
    K = np.asarray(scenario.network.weights)
    beta = np.asarray(scenario.network.beta)
    kp, kd, lam = np.array([10, 11.0]), 20.0, np.array([1.5, 2.5])
    neighbours = (1, 4)  # robot2 and robot5
    if model == "direct":
        e2 = sum(beta[0, j] * (q - u[f"robot{j + 1}.q"]) for j in neighbours)
        coupling = sum(K[0, j] * (e2 - u[f"robot{j + 1}.e2"]) for j in neighbours) + lam * e2
    elif model == "paper":
        own = u["own_history 30"]  # every link 0.3 s = 30 periods
        e2 = sum(beta[0, j] * (own[:2] - u[f"robot{j + 1}.message"][:2]) for j in neighbours)
        coupling = sum(K[0, j] * (own[2:] - u[f"robot{j + 1}.message"][2:])
                       for j in neighbours) + lam * own[2:]
    else:
        e2 = sum(beta[0, j] * (q - u[f"robot{j + 1}.message"][:2]) for j in neighbours)
        coupling = sum(K[0, j] * (e2 - u[f"robot{j + 1}.message"][2:])
                       for j in neighbours) + lam * e2
    e = (q - q_d) + lam * z1 + z2
    e_dot = (v - qd_dot) + lam * (q - q_d) + e2
    vdot = qd_ddot - kp * e - kd * e_dot - lam * (v - qd_dot) + coupling
    np.testing.assert_allclose(controller.get_e2_output_port().Eval(context), e2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(controller.get_vdot_desired_output_port().Eval(context), vdot,
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(controller.get_message_output_port().Eval(context),
                               np.concatenate([q, e2]), rtol=0, atol=1e-12)
    derivatives = controller.AllocateTimeDerivatives()
    controller.CalcTimeDerivatives(context, derivatives)
    np.testing.assert_allclose(derivatives.CopyToVector(), np.concatenate([q - q_d, e2]),
                               rtol=0, atol=1e-12)


def test_laplacian_is_degree_minus_weights():
    K = np.array([[0, 0.8, 0.5], [0.8, 0, 0.2], [0.5, 0.2, 0]])
    np.testing.assert_array_equal(laplacian(K), [[1.3, -0.8, -0.5], [-0.8, 1.0, -0.2],
                                                 [-0.5, -0.2, 0.7]])
