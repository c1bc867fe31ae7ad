"""Arrival schedules (`drakesync.schedule`) against values worked out by
hand, their draws (determinism, the counter-based keys, the loss and jitter
rates), schedule.npz and its checked replay, and `NetworkLink` on its own."""

import dataclasses
import io

import numpy as np
import pytest
from paths import PAPER
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from drakesync.errors import ScenarioError
from drakesync.network import Network
from drakesync.network_link import NetworkLink
from drakesync.scenario import load_scenario, with_overrides
from drakesync.schedule import (
    INITIAL,
    fixed_send_periods,
    gilbert_elliott_states,
    held_send_periods,
    load_schedule,
    make_schedule,
    ring_depth,
    uniforms,
)

# One link of S = 1 period over 11 periods: messages 2 and 5 lost, message
# 1 three periods late (it arrives at 5, after message 3: dropped), message
# 4 one period late.  Arrivals m + S + d_m: m0 -> 1, m1 -> 5, m3 -> 4,
# m4 -> 6, m6 -> 7, m7 -> 8, m8 -> 9, m9 -> 10 (m10 -> 11, past the end).
HAND_LOST = np.array([0, 0, 1, 0, 0, 1, 0, 0, 0, 0, 0], dtype=bool)
HAND_EXTRA = np.array([0, 3, 0, 0, 1, 0, 0, 0, 0, 0, 0])
HAND_HELD = [-1, 0, 0, 0, 3, 3, 4, 6, 7, 8, 9]


def test_arrival_rule_by_hand():
    held = held_send_periods(lost=HAND_LOST, extra=HAND_EXTRA, steps=1, n_periods=11)
    assert held.tolist() == HAND_HELD
    assert ring_depth(held) == 4                       # message 0 still held at period 3: age 3


def test_fixed_link_holds_k_minus_s():
    assert fixed_send_periods(steps=3, n_periods=6).tolist() == [-1, -1, -1, 0, 1, 2]
    assert held_send_periods(lost=np.zeros(6, bool), extra=np.zeros(6, int), steps=3,
                             n_periods=6).tolist() == [-1, -1, -1, 0, 1, 2]
    assert ring_depth(fixed_send_periods(steps=3, n_periods=6)) == 4     # S + 1, as DiscreteTimeDelay


def test_every_message_lost_holds_the_initial_one():
    held = held_send_periods(lost=np.ones(5, bool), extra=np.zeros(5, int), steps=0, n_periods=5)
    assert held.tolist() == [INITIAL] * 5
    assert ring_depth(held) == 6


def test_gilbert_elliott_chain_by_hand():
    # π_bad = 0.1 / (0.1 + 0.3) = 0.25: u0 = 0.1 starts bad; 0.5 ≥ 0.3 stays
    # bad; 0.05 < 0.3 back to good; 0.9, 0.2 ≥ 0.1 stay good.
    bad = gilbert_elliott_states(good_to_bad=0.1, bad_to_good=0.3, u=np.array([0.1, 0.5, 0.05, 0.9, 0.2]))
    assert bad.tolist() == [True, True, False, False, False]


def test_uniforms_are_counter_based():
    draw = dict(seed=7, sender=1, receiver=0, stream=0)
    long = uniforms(**draw, size=1000)
    np.testing.assert_array_equal(uniforms(**draw, size=100), long[:100])      # a prefix
    assert not np.array_equal(uniforms(**{**draw, "seed": 8}, size=100), long[:100])
    assert not np.array_equal(uniforms(**{**draw, "sender": 0, "receiver": 1}, size=100), long[:100])
    assert not np.array_equal(uniforms(**{**draw, "stream": 1}, size=100), long[:100])
    assert 0.0 <= long.min() and long.max() < 1.0


def _paper(**overrides):
    return load_scenario(PAPER, overrides={"simulation.duration": 5.0, **overrides})


def _schedule(scenario, **kwargs):
    return make_schedule(scenario, Network.from_scenario(scenario), **kwargs)


def _bytes(schedule) -> bytes:
    buffer = io.BytesIO()
    schedule.save(buffer)
    return buffer.getvalue()


def test_same_seed_same_schedule_and_bytes_different_seed_different():
    scenario = _paper(**{"communication.loss": 0.3, "communication.jitter": 5, "communication.seed": 4})
    first, again = _schedule(scenario), _schedule(scenario)
    assert first.held.shape == (501, 6)                # periods 0 ... 500, six links
    np.testing.assert_array_equal(first.held, again.held)
    assert _bytes(first) == _bytes(again)
    other = _schedule(with_overrides(scenario, {"communication.seed": 5}))
    assert not np.array_equal(first.held, other.held)
    longer = _schedule(scenario, n_periods=1001)        # a longer run starts the same way
    np.testing.assert_array_equal(longer.held[:501], first.held)


def test_no_loss_no_jitter_no_schedule():
    assert _schedule(_paper()) is None
    assert _schedule(_paper(**{"communication.loss": 0, "communication.jitter": 0})) is None


def test_per_link_loss_schedules_only_that_link():
    loss = [[0, 0, 0], [0.5, 0, 0], [0, 0, 0]]          # link 2 -> 1 only
    scenario = _paper(**{"communication.loss": loss})
    network = Network.from_scenario(scenario)
    assert [link.name for link in network.links if link.scheduled] == ["link 2->1"]
    schedule = _schedule(scenario)
    for k, link in enumerate(network.links):
        if not link.scheduled:
            np.testing.assert_array_equal(schedule.held[:, k], fixed_send_periods(steps=50, n_periods=501))
    column = schedule.column((network.links[0],))
    on_time = fixed_send_periods(steps=50, n_periods=501)
    assert np.all(np.diff(column) >= 0) and np.all(column <= on_time)
    assert np.any(column < on_time)                                   # some messages lost


def test_loss_and_jitter_rates():
    # 20 000 messages on the six links of the paper scenario (h = 0.01 s, 200 s).
    scenario = _paper(**{"simulation.duration": 200.0, "communication.delay": 0.0,
                         "communication.loss": 0.3, "communication.jitter": [0.5, 0.0, 0.5]})
    held = _schedule(scenario).held[1000:]
    fresh = np.diff(held, axis=0) > 0                 # a newer message arrived
    # Message m is ever held when not lost (0.7) and either on time (0.5) or,
    # 2 periods late, not overtaken by m + 1 or m + 2 arriving on time
    # (each 0.7 · 0.5): 0.7 (0.5 + 0.5 · 0.65²) = 0.497875.
    assert abs(fresh.mean() - 0.497875) < 0.01
    ages = np.arange(1000, 1000 + len(held))[:, None] - held
    assert set(np.unique(ages[1:][fresh]).tolist()) == {0, 2}    # 0 or 2 periods late, never 1


def test_gilbert_elliott_loss_rate_and_bursts():
    scenario = _paper(**{"simulation.duration": 200.0, "communication.delay": 0.0,
                         "communication.loss_model": "gilbert_elliott",
                         "communication.gilbert_elliott": {"good_to_bad": 0.05, "bad_to_good": 0.25}})
    held = _schedule(scenario).held
    fresh = np.diff(held, axis=0) > 0
    assert abs(1 - fresh.mean() - 0.05 / 0.3) < 0.02            # π_bad, each bad message lost
    gaps = np.diff(np.flatnonzero(fresh[:, 0]))
    assert abs(np.mean(gaps[gaps > 1] - 1) - 1 / 0.25) < 0.8     # mean burst 1 / bad_to_good


def _set(held, k, link, value):
    held = held.copy()
    held[k, link] = value
    return held


def _write(path, schedule):
    with open(path, "wb") as f:
        schedule.save(f)
    return path


def test_replay_reads_the_file_back(tmp_path):
    scenario = _paper(**{"communication.loss": 0.3, "communication.jitter": 2})
    path = _write(tmp_path / "schedule.npz", _schedule(scenario))
    replayed = _schedule(with_overrides(scenario, {"communication.schedule": str(path),
                                                   "simulation.duration": 2.0}))
    np.testing.assert_array_equal(replayed.held, _schedule(scenario).held[:201])


@pytest.mark.parametrize("edit, words", [
    (lambda held: held[:100], "at least 501 periods"),
    (lambda held: _set(held, 60, 0, 11), "held\\[60, 0\\] = 11 .* link 2->1 .* period 60"),
    (lambda held: _set(held, 300, 1, -2), "held\\[300, 1\\] = -2"),
    (lambda held: held.astype(float), "whole numbers"),
])
def test_replay_refuses_a_file_that_is_not_a_schedule(tmp_path, edit, words):
    scenario = _paper(**{"communication.loss": 0.2})
    network = Network.from_scenario(scenario)
    good = make_schedule(scenario, network)
    bad = dataclasses.replace(good, held=edit(good.held))
    path = _write(tmp_path / "bad.npz", bad)
    with pytest.raises(ScenarioError, match=words) as error:
        load_schedule(path, network=network, n_periods=501, where="paper.yaml: communication.schedule")
    message = str(error.value)
    assert message.startswith("paper.yaml: communication.schedule: ") and "\n" not in message


def test_replay_refuses_another_networks_schedule(tmp_path):
    other = _paper(**{"network.weights": [[0, 0.8, 0], [0.8, 0, 0.2], [0, 0.2, 0]],
                      "communication.loss": 0.2})
    path = _write(tmp_path / "other.npz", _schedule(other))
    with pytest.raises(ScenarioError, match="links .* are not this scenario's"):
        load_schedule(path, network=Network.from_scenario(_paper()), n_periods=501, where="x")


class _Clock(LeafSystem):
    """Outputs the time t (1 number): the message sent at t_m is m·h."""

    def __init__(self):
        super().__init__()
        self.DeclareVectorOutputPort("t", 1, lambda context, out: out.SetAtIndex(0, context.get_time()))


def test_network_link_outputs_the_held_message():
    h = 0.01
    held = np.array(HAND_HELD)
    builder = DiagramBuilder()
    clock = builder.AddSystem(_Clock())
    link = builder.AddSystem(NetworkLink(held=held, period=h, size=1, depth=ring_depth(held)))
    builder.Connect(clock.get_output_port(), link.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    link_context = link.GetMyMutableContextFromRoot(context)
    link.fill(link_context, np.array([-99.0]))                 # the initial message
    assert link.get_output_port().Eval(link_context)[0] == -99.0
    seen = []
    for k in range(len(held)):
        simulator.AdvanceTo((k + 0.5) * h)
        seen.append(link.get_output_port().Eval(link_context)[0])
    expected = [-99.0 if m == INITIAL else m * h for m in HAND_HELD]
    np.testing.assert_allclose(seen, expected, rtol=0, atol=1e-15)
    with pytest.raises(RuntimeError, match="arrival schedule ends at period 10"):
        simulator.AdvanceTo((len(held) + 0.5) * h)
