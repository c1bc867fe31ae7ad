"""Real networks through the engines: lost and late messages (a hand-made
schedule checked against hand-worked values, the Diagram's `NetworkLink`
against the exact engine), directed graphs, schedule.npz with the results
and its replay, and that nothing changes without the new keys.

Agreement runs use the Diagram with a fixed-step fifth-order Runge-Kutta at
the communication period, as tests/test_exact.py does, on a few simulated
seconds.
"""

import warnings

import numpy as np
import pytest
from paths import PAPER
from pydrake.systems.primitives import DiscreteTimeDelay

from drakesync.diagram import build_network, graphviz_text
from drakesync.errors import ScenarioError
from drakesync.exact import EXACT
from drakesync.network import Network
from drakesync.network_link import NetworkLink
from drakesync.random_networks import random_network
from drakesync.results import write_result
from drakesync.scenario import load_scenario, scenario_from_dict, warn_if_disconnected, with_overrides
from drakesync.schedule import SCHEDULE_FILE, fixed_send_periods, make_schedule
from drakesync.simulate import choose_engine, engine_of, simulate

AGREEMENT_RAD = 1e-6
REFERENCE = {
    "simulation.integrator.scheme": "runge_kutta5",
    "simulation.integrator.error_control": False,
    "simulation.integrator.max_step": 0.01,
}
LOSSY = {"communication.loss": 0.3, "communication.jitter": 5, "communication.seed": 11}


def _paper(**overrides):
    return load_scenario(PAPER, overrides={"simulation.duration": 5.0, **overrides})


def _agreement(scenario, *, controller="compiled"):
    """max |Δq|, |Δe2| of the exact engine against the Diagram; both runs."""
    exact = EXACT.run(scenario)
    diagram = simulate(with_overrides(scenario, {**REFERENCE, "simulation.controller": controller}))
    np.testing.assert_array_equal(exact.t, diagram.t)
    np.testing.assert_array_equal(exact.schedule.held, diagram.schedule.held)
    return np.max(np.abs(exact.q - diagram.q)), np.max(np.abs(exact.e2 - diagram.e2)), exact, diagram


# --- a two-robot schedule given by hand ------------------------------------

# Link 2->1 (S = 1 period, h = 0.01 s, periods 0 ... 10): messages 2 and 5
# lost, message 1 three periods late (arrives at period 5, after message 3:
# dropped), message 4 one period late; tests/test_schedule.py works it out.
HAND_HELD_2_TO_1 = [-1, 0, 0, 0, 3, 3, 4, 6, 7, 8, 9]
TWO_ROBOTS = {
    "name": "two",
    "robots": [{"name": "robot1", "q0": [1.0, 0.5]}, {"name": "robot2", "q0": [-1.0, 0.2]}],
    "gains": {"kp": 10, "kd": 20},
    "network": {"weights": [[0, 0.5], [0.5, 0]]},
    "communication": {"delay": 0.01, "period": 0.01},
    "simulation": {"duration": 0.1, "log_period": 0.01},
}


@pytest.fixture
def hand_scenario(tmp_path):
    """The two robots replaying the hand schedule (link 1->2 on time)."""
    plain = scenario_from_dict(TWO_ROBOTS, origin="two.yaml", base_dir=str(tmp_path))
    network = Network.from_scenario(with_overrides(plain, {"communication.loss": 0.5}))
    schedule = make_schedule(with_overrides(plain, {"communication.loss": 0.5}), network)
    held = np.stack([HAND_HELD_2_TO_1, fixed_send_periods(steps=1, n_periods=11)], axis=1)
    with open(tmp_path / "hand.npz", "wb") as f:
        type(schedule)(held=held, sender=schedule.sender, receiver=schedule.receiver,
                       steps=schedule.steps, period=schedule.period).save(f)
    return with_overrides(plain, {"communication.schedule": "hand.npz"})


@pytest.mark.parametrize("engine", ["python", "compiled", "exact"])
def test_hand_schedule_gives_hand_worked_e2(hand_scenario, engine):
    # Paper model (28): e2_1 on (t_{k-1}, t_k] is β (q_1 − q_2)(t_m), m the
    # send time held at period k − 1, both robots' samples of that time; the
    # initial history (m = −1) is q0.  Logged samples are taken at t_k⁻.
    if engine == "exact":
        result = EXACT.run(hand_scenario)
    else:
        result = simulate(with_overrides(hand_scenario, {**REFERENCE, "simulation.controller": engine}))
    q = np.concatenate([result.q[:1], result.q])           # q[m + 1] = q(t_m), q(t_{−1}) = q0
    held_1 = np.array([-1] + HAND_HELD_2_TO_1[:-1])         # what e2 at t_k used
    held_2 = np.maximum(np.arange(11) - 2, -1)
    close = dict(rtol=0, atol=1e-12)
    np.testing.assert_allclose(result.e2[:, 0], 0.5 * (q[held_1 + 1, 0] - q[held_1 + 1, 1]), **close)
    np.testing.assert_allclose(result.e2[:, 1], 0.5 * (q[held_2 + 1, 1] - q[held_2 + 1, 0]), **close)
    # By hand at t = 0.05 s (k = 5: message 3 held) and 0.06 s (k = 6: still 3, message 1 dropped).
    for k in (5, 6):
        np.testing.assert_allclose(result.e2[k, 0], 0.5 * (result.q[3, 0] - result.q[3, 1]), **close)
    np.testing.assert_allclose(result.e2[1, 0], 0.5 * (np.array([1.0, 0.5]) - [-1.0, 0.2]), **close)


def test_hand_schedule_exact_agrees_with_diagram(hand_scenario):
    dq, de2, _, _ = _agreement(hand_scenario, controller="python")
    assert dq < AGREEMENT_RAD and de2 < AGREEMENT_RAD


# --- agreement with lost and late messages ---------------------------------

@pytest.mark.parametrize("model", ["paper", "local"])
def test_paper_scenario_with_loss_and_jitter_agrees(model):
    scenario = _paper(**LOSSY, **{"communication.model": model})
    dq, de2, exact, _ = _agreement(scenario)
    assert dq < AGREEMENT_RAD and de2 < AGREEMENT_RAD
    held = exact.schedule.held
    assert np.any(np.diff(held, axis=0) == 0) and np.any(np.diff(held, axis=0) > 1)    # losses, catch-ups


def test_python_controller_agrees_with_loss_and_jitter():
    dq, de2, _, _ = _agreement(_paper(**LOSSY, **{"simulation.duration": 2.0}), controller="python")
    assert dq < AGREEMENT_RAD and de2 < AGREEMENT_RAD


def test_gilbert_elliott_on_zero_delay_links_agrees():
    scenario = _paper(**{"communication.delay": 0.0, "communication.loss_model": "gilbert_elliott",
                         "communication.gilbert_elliott": {"good_to_bad": 0.1, "bad_to_good": 0.3},
                         "simulation.duration": 3.0})
    assert not Network.from_scenario(scenario).direct               # sampled, as the schedule says
    dq, de2, _, _ = _agreement(scenario)
    assert dq < AGREEMENT_RAD and de2 < AGREEMENT_RAD


def directed_network(n_robots: int, graph_seed: int, **communication):
    """random_network's graph made directed: robot 1 a leader that listens
    to nobody, the ring one way (robot k+1 listens to robot k), each chord
    one way or both; every robot hears robot 1 through the ring."""
    base = random_network(n_robots, graph_seed, delay=0.2, duration=3.0)
    weights = np.array(base.network.weights)
    rng = np.random.default_rng(graph_seed)
    for i in range(n_robots):
        for j in range(i + 1, n_robots):
            if weights[i, j] == 0:
                continue
            if j == i + 1 or (i, j) == (0, n_robots - 1):
                weights[i, j] = 0.0                              # the ring, one way
            elif rng.random() < 0.6:
                weights[(i, j) if rng.random() < 0.5 else (j, i)] = 0.0
    weights[0] = 0.0                                             # the leader
    weights[1, 0] = max(weights[1, 0], 0.2)
    return with_overrides(base, {"network.weights": weights.tolist(),
                                 **{f"communication.{k}": v for k, v in communication.items()}})


def test_directed_ten_robot_network_with_loss_and_jitter_agrees():
    scenario = directed_network(10, 4, loss=0.3, jitter=3, seed=2)
    K = np.array(scenario.network.weights)
    assert not np.array_equal(K, K.T) and not K[0].any()
    network = Network.from_scenario(scenario)
    assert len(network.links) == np.count_nonzero(K) and network.incoming(0) == []
    dq, de2, exact, _ = _agreement(scenario)
    assert dq < AGREEMENT_RAD and de2 < AGREEMENT_RAD
    assert exact.status != "diverged"


def test_directed_network_without_loss_agrees():
    scenario = directed_network(10, 4)
    exact = EXACT.run(scenario)
    diagram = simulate(with_overrides(scenario, REFERENCE))
    assert exact.schedule is None and diagram.schedule is None
    assert np.max(np.abs(exact.q - diagram.q)) < AGREEMENT_RAD


# --- directed graphs at the door -------------------------------------------

def test_directed_graph_without_spanning_tree_is_refused_with_the_reason():
    with pytest.raises(ScenarioError) as error:
        _paper(**{"network.weights": [[0, 0, 0], [0.8, 0, 0], [0, 0, 0]]})
    message = str(error.value)
    assert message.startswith(f"{PAPER}: network.weights: the directed graph has no spanning tree")
    assert "{robot1}; {robot3}" in message and "\n" not in message


def test_leader_follower_chain_is_accepted_without_a_warning():
    scenario = _paper(**{"network.weights": [[0, 0, 0], [0.8, 0, 0], [0, 0.2, 0]]})
    network = Network.from_scenario(scenario)
    assert [link.name for link in network.links] == ["link 1->2", "link 2->3"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert warn_if_disconnected(scenario) == [[0, 1, 2]]


def test_disconnected_undirected_graph_still_warns():
    scenario = _paper(**{"network.weights": [[0, 0.8, 0], [0.8, 0, 0], [0, 0, 0]]})
    with pytest.warns(UserWarning, match="disconnected"):
        warn_if_disconnected(scenario)


# --- nothing changes without the new keys ----------------------------------

def test_without_loss_or_jitter_the_diagram_is_todays():
    plain = _paper(**{"simulation.duration": 1.0})
    zero = _paper(**{"simulation.duration": 1.0, "communication.loss": 0, "communication.jitter": 0})
    built = build_network(plain)
    assert built.schedule is None
    assert all(type(line.system) is DiscreteTimeDelay for line in built.delays.values())
    assert sorted(built.delays) == ["link 1->2", "link 1->3", "link 2->1", "link 2->3", "link 3->1",
                                    "link 3->2", "robot1.own_history", "robot2.own_history",
                                    "robot3.own_history"]
    assert graphviz_text(built, max_depth=2) == graphviz_text(build_network(zero), max_depth=2)
    a, b = simulate(plain), simulate(zero)
    np.testing.assert_array_equal(a.q, b.q)
    assert a.schedule is None


def _replay_fixed(scenario, tmp_path):
    """`scenario` replaying a schedule where every link is on time: every
    link a NetworkLink, every message as a DiscreteTimeDelay delivers it."""
    network = Network.from_scenario(with_overrides(scenario, {"communication.loss": 0.5}))
    n_periods = int(round(scenario.simulation.duration / scenario.communication.period)) + 1
    schedule = make_schedule(with_overrides(scenario, {"communication.loss": 0.5}), network)
    held = np.stack([fixed_send_periods(steps=link.steps, n_periods=n_periods) for link in network.links], 1)
    path = tmp_path / "on_time.npz"
    with open(path, "wb") as f:
        type(schedule)(held=held, sender=schedule.sender, receiver=schedule.receiver,
                       steps=schedule.steps, period=schedule.period).save(f)
    return with_overrides(scenario, {"communication.schedule": str(path)})


@pytest.mark.parametrize("controller", ["compiled", "python"])
def test_network_links_on_time_equal_the_delay_lines_bit_for_bit(tmp_path, controller):
    plain = _paper(**{"simulation.duration": 1.0, "simulation.controller": controller,
                      "communication.link_delays": [[0, 0.3, 0.5], [0.5, 0, 0.2], [0.1, 0.2, 0]]})
    replay = _replay_fixed(plain, tmp_path)
    built = build_network(replay)
    assert all(type(line.system) is NetworkLink for line in built.delays.values())
    assert "robot1.own_history oldest" in built.delays
    a, b = simulate(plain), simulate(replay)
    # The Python controller sums the same samples in the same order; the
    # compiled one's matrices gain a column per own-history line, which
    # changes the order of its sums (rounding only).
    tolerance = 0.0 if controller == "python" else 1e-12
    for key in ("q", "v", "e2", "tau"):
        np.testing.assert_allclose(getattr(a, key), getattr(b, key), rtol=tolerance, atol=tolerance)
    np.testing.assert_array_equal(EXACT.run(plain).q, EXACT.run(replay).q)


# --- schedule.npz with the results, replay ---------------------------------

def test_results_carry_schedule_npz_and_replay_it(tmp_path):
    scenario = _paper(**LOSSY, **{"simulation.duration": 2.0})
    first, again = EXACT.run(scenario), EXACT.run(scenario)
    write_result(first, tmp_path / "a")
    write_result(again, tmp_path / "b")
    assert (tmp_path / "a" / SCHEDULE_FILE).read_bytes() == (tmp_path / "b" / SCHEDULE_FILE).read_bytes()
    other = EXACT.run(with_overrides(scenario, {"communication.seed": 12}))
    write_result(other, tmp_path / "c")
    assert (tmp_path / "c" / SCHEDULE_FILE).read_bytes() != (tmp_path / "a" / SCHEDULE_FILE).read_bytes()
    assert np.max(np.abs(other.q - first.q)) > 1e-6
    replay = EXACT.run(with_overrides(scenario, {"communication.schedule":
                                                      str(tmp_path / "a" / SCHEDULE_FILE)}))
    np.testing.assert_array_equal(replay.q, first.q)
    write_result(EXACT.run(_paper(**{"simulation.duration": 1.0})), tmp_path / "plain")
    assert not (tmp_path / "plain" / SCHEDULE_FILE).exists()


def test_native_engine_accepts_a_schedule():
    # tests/test_native_schedule.py runs it against the exact engine and the Diagram.
    scenario = _paper(**LOSSY, **{"simulation.engine": "native"})
    engine_of(scenario.simulation.engine).require(scenario)
    assert choose_engine(scenario) == "exact"


@pytest.mark.parametrize("overrides, words", [
    ({"communication.loss": 1.5}, "communication.loss: must be a probability"),
    ({"communication.loss": [[0, 0.1], [0.1, 0]]}, "communication.loss: must be a 3×3"),
    ({"communication.loss": [[0, 0.1, 0], [0, 0, -0.1], [0, 0, 0]]}, r"communication.loss\[1\]\[2\]"),
    ({"communication.jitter": -1}, "communication.jitter: expected a whole number of periods"),
    ({"communication.jitter": 2.5}, "communication.jitter: expected a whole number"),
    ({"communication.jitter": [0.5, 0.4]}, "sum to 1"),
    ({"communication.seed": "abc"}, "communication.seed: expected a whole number"),
    ({"communication.seed": -3}, r"communication.seed: must be a whole number in \[0, 2\^63\)"),
    ({"communication.loss_model": "burst"}, "unknown loss model 'burst'"),
    ({"communication.loss_model": "gilbert_elliott"}, "communication.gilbert_elliott: missing key"),
    ({"communication.gilbert_elliott.good_to_bad": 0.1, "communication.gilbert_elliott.bad_to_good": 0.5},
     "only read with loss_model: gilbert_elliott"),
    ({"communication.loss_model": "gilbert_elliott", "communication.loss": 0.1,
      "communication.gilbert_elliott.good_to_bad": 0.1, "communication.gilbert_elliott.bad_to_good": 0.5},
     "leave out communication.loss"),
    ({"communication.loss_model": "gilbert_elliott", "communication.gilbert_elliott.good_to_bad": 0,
      "communication.gilbert_elliott.bad_to_good": 0}, "never changes state"),
    ({"communication.schedule": "missing.npz"}, "communication.schedule: no such schedule file"),
])
def test_bad_communication_keys(overrides, words):
    with pytest.raises(ScenarioError, match=words) as error:
        _paper(**overrides)
    assert str(error.value).startswith(f"{PAPER}: ") and "\n" not in str(error.value)


def test_jitter_number_is_uniform_and_round_trips():
    scenario = _paper(**{"communication.jitter": 3, "communication.loss": 0.2})
    assert scenario.communication.jitter == [0.25] * 4 and scenario.communication.loss == [[0.2]]
    again = with_overrides(scenario, {})
    assert again.communication == scenario.communication
