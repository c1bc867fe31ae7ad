"""The native engine under arrival schedules (lost and late messages,
docs/specification.md): the hand-made two-robot schedule against hand-worked e2, agreement
with the exact engine and the Diagram (paper scenario with loss 0.3 and
jitter 0-5 periods, both delay models; Gilbert-Elliott on zero-delay links;
a directed 10-robot network; model error, which only the Diagram and the
native engine run), an on-time schedule equal to the fixed delays bit for
bit, and the end of the schedule.
"""

import numpy as np
import pytest
import test_networks as networks

from drakesync.exact import EXACT
from drakesync.native import NATIVE, Simulation, program
from drakesync.plan import prepare
from drakesync.simulate import choose_engine, engine_of, simulate

AGREEMENT_RAD = 1e-6
LOSSY = networks.LOSSY                      # loss 0.3, jitter 0-5 periods, seed 11
hand_scenario = networks.hand_scenario      # the fixture: two robots replaying the hand schedule
_paper = networks._paper                    # the paper scenario, 5 s


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    """Every test builds into one fresh cache of this session."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path_factory.getbasetemp() / "xdg-cache"))


def _against_exact(scenario):
    """max |Δq|, |Δe2| of the native engine against the exact engine; both runs."""
    native, exact = NATIVE.run(scenario), EXACT.run(scenario)
    np.testing.assert_array_equal(native.t, exact.t)
    np.testing.assert_array_equal(native.schedule.held, exact.schedule.held)
    return np.max(np.abs(native.q - exact.q)), np.max(np.abs(native.e2 - exact.e2)), native, exact


def test_hand_schedule_gives_hand_worked_e2(hand_scenario):
    # As tests/test_networks.py: e2_1 logged at t_k is β (q_1 − q_2)(t_m), m
    # the send time held at period k − 1; link 1->2 on time (S = 1).
    result = NATIVE.run(hand_scenario)
    q = np.concatenate([result.q[:1], result.q])           # q[m + 1] = q(t_m), q(t_{−1}) = q0
    held_1 = np.array([-1] + networks.HAND_HELD_2_TO_1[:-1])
    held_2 = np.maximum(np.arange(11) - 2, -1)
    close = dict(rtol=0, atol=1e-12)
    np.testing.assert_allclose(result.e2[:, 0], 0.5 * (q[held_1 + 1, 0] - q[held_1 + 1, 1]), **close)
    np.testing.assert_allclose(result.e2[:, 1], 0.5 * (q[held_2 + 1, 1] - q[held_2 + 1, 0]), **close)
    for k in (5, 6):                                       # message 3 held, message 1 dropped
        np.testing.assert_allclose(result.e2[k, 0], 0.5 * (result.q[3, 0] - result.q[3, 1]), **close)
    np.testing.assert_allclose(result.e2[1, 0], 0.5 * (np.array([1.0, 0.5]) - [-1.0, 0.2]), **close)
    dq, de2, _, _ = _against_exact(hand_scenario)
    assert dq < 1e-8 and de2 < 1e-8                      # RK6, one step per period


@pytest.mark.parametrize("model", ["paper", "local"])
def test_paper_scenario_with_loss_and_jitter_agrees_with_the_exact_engine(model):
    dq, de2, native, _ = _against_exact(_paper(**LOSSY, **{"communication.model": model}))
    assert dq < AGREEMENT_RAD and de2 < AGREEMENT_RAD
    held = native.schedule.held
    assert np.any(np.diff(held, axis=0) == 0) and np.any(np.diff(held, axis=0) > 1)    # losses, catch-ups
    assert np.max(np.arange(len(held))[:, None] - held) > 50 + 5      # a message older than S + 5: a loss


def test_gilbert_elliott_on_zero_delay_links_agrees_with_the_exact_engine():
    scenario = _paper(**{"communication.delay": 0.0, "communication.loss_model": "gilbert_elliott",
                         "communication.gilbert_elliott": {"good_to_bad": 0.1, "bad_to_good": 0.3},
                         "simulation.duration": 3.0})
    dq, de2, _, _ = _against_exact(scenario)
    assert dq < AGREEMENT_RAD and de2 < AGREEMENT_RAD


def test_directed_ten_robot_network_with_loss_and_jitter_agrees_with_the_exact_engine():
    dq, de2, native, _ = _against_exact(networks.directed_network(10, 4, loss=0.3, jitter=3, seed=2))
    assert dq < AGREEMENT_RAD and de2 < AGREEMENT_RAD
    assert native.status != "diverged"


def test_model_error_with_loss_and_jitter_agrees_with_the_diagram():
    # Where the exact engine is refused: the native engine stands in for it.
    scenario = _paper(**LOSSY, **{"controller_model.mass_scale": 1.3, "simulation.duration": 2.0,
                                  "simulation.engine": "native"})
    engine_of(scenario.simulation.engine).require(scenario)
    assert choose_engine(scenario) == "native"
    native = simulate(scenario)
    diagram = simulate(_paper(**LOSSY, **networks.REFERENCE, **{"controller_model.mass_scale": 1.3,
                                                       "simulation.duration": 2.0}))
    np.testing.assert_array_equal(native.schedule.held, diagram.schedule.held)
    assert native.metrics.engine == "native"
    assert np.max(np.abs(native.q - diagram.q)) < AGREEMENT_RAD
    assert np.max(np.abs(native.e2 - diagram.e2)) < AGREEMENT_RAD


def test_on_time_schedule_equals_the_fixed_delays_bit_for_bit(tmp_path):
    plain = _paper(**{"simulation.duration": 1.0,
                      "communication.link_delays": [[0, 0.3, 0.5], [0.5, 0, 0.2], [0.1, 0.2, 0]]})
    a, b = NATIVE.run(plain), NATIVE.run(networks._replay_fixed(plain, tmp_path))
    assert a.schedule is None and b.schedule is not None
    for key in ("q", "v", "e2", "tau"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))


def test_the_run_stops_where_the_schedule_ends():
    scenario = _paper(**LOSSY, **{"simulation.duration": 0.5})
    simulation = Simulation(program(scenario), scenario)
    assert simulation.schedule.n_periods == 51
    (q, *_), diverged = simulation.run(prepare(scenario).grid.log_times)
    assert len(q) == 51 and not diverged
    assert simulation.step_to(0.51) == 0                   # period 50: the schedule's last
    with pytest.raises(ValueError, match="arrival schedule ends at period 50"):
        simulation.step_to(0.53)
    assert simulation.time == pytest.approx(0.51)
    simulation.close()
