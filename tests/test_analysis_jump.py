"""Mean-square stability of the sampled loop under Bernoulli loss (issue 21
item 4): the jump-linear system against the deterministic sampled margin
and against Monte Carlo runs of the exact engine."""

import itertools

import numpy as np
import pytest

from drakesync.analysis import jump, sampled
from drakesync.network import Network
from drakesync.scenario import load_scenario, with_overrides
from drakesync.simulate import simulate

TWO_ROBOTS = {"robots": [{"name": "robot1", "q0": [1.0, 1.0]}, {"name": "robot2", "q0": [-1.0, -1.0]}],
              "network.weights": [[0, 3.0], [3.0, 0]], "gains.kp": 15, "gains.kd": 20, "gains.lambda": 1.0}


def two_robots(paper_yaml, **overrides):
    return load_scenario(paper_yaml, overrides=TWO_ROBOTS | overrides)


@pytest.mark.parametrize("delay, unstable", [(0.26, False), (0.27, True)])
def test_every_message_arriving_is_the_sampled_loop(paper_yaml, delay, unstable):
    """σ = all arrive: the jump system's map has the sampled loop's verdict
    (stable up to 26 periods, unstable from 27)."""
    net = Network.from_scenario(two_robots(paper_yaml, **{"communication.delay": delay}))
    mats, _ = jump.jump_matrices(net, joint=0)
    radius = np.max(np.abs(np.linalg.eigvals(mats[-1])))
    assert bool(radius > 1) is unstable
    assert (sampled.unstable_roots(sampled.sampled_loop(net, joint=0)) > 0) is unstable


def _monte_carlo_rate(scenario, seeds: int) -> float:
    """The growth rate (1/s) of the mean over seeds of |q − q_d|², fitted
    over the second half of the runs (exact engine, homogeneous loop)."""
    base = with_overrides(scenario, {"trajectory.amplitude": 0.0, "simulation.engine": "exact",
                                     "simulation.duration": 20.0, "simulation.log_period": 0.1})
    squares = []
    for seed in range(1, seeds + 1):
        run = simulate(with_overrides(base, {"communication.seed": seed}))
        squares.append(((run.q - run.q_d[:, None, :]) ** 2).sum(axis=(1, 2)))
    mean = np.mean(squares, axis=0)
    t = np.arange(len(mean)) * 0.1
    late = t >= 10.0
    return float(np.polyfit(t[late], np.log(mean[late]), 1)[0])


@pytest.mark.parametrize("delay, loss, stable", [(0.2, 0.5, True), (0.25, 0.9, False)])
def test_mean_square_rate_against_monte_carlo(paper_yaml, delay, loss, stable):
    """ln(ρ)/h is the growth rate of E|x|²: 200 seeds of the exact engine
    give it to 0.05/s, mean-square stable (−1.459/s) or not (+0.481/s: no
    run diverges in 20 s, the mean square grows)."""
    s = two_robots(paper_yaml, **{"communication.delay": delay, "communication.loss": loss})
    report = jump.mean_square_report(s)
    assert report["applicable"] and report["stable"] is stable
    assert _monte_carlo_rate(s, 200) == pytest.approx(report["rate_per_s"], abs=0.05)


def test_mean_square_refuses_what_it_cannot_model(paper_yaml):
    paper = load_scenario(paper_yaml, overrides={"communication.loss": 0.2})   # two links into each robot
    assert "oldest held message" in jump.mean_square_report(paper)["reason"]
    jitter = two_robots(paper_yaml, **{"communication.delay": 0.1, "communication.jitter": 2})
    assert "communication.jitter" in jump.mean_square_report(jitter)["reason"]
    local = load_scenario(paper_yaml, overrides={"communication.loss": 0.2, "communication.model": "local",
                                                 "communication.delay": 0.05})
    assert jump.mean_square_report(local)["applicable"]


def test_analyze_reports_the_mean_square_verdict(monkeypatch, paper_yaml):
    from drakesync.analysis import report, varying
    monkeypatch.setattr(varying, "largest_extra_periods", lambda *a, **k: 3)
    s = two_robots(paper_yaml, **{"communication.delay": 0.25, "communication.loss": 0.9})
    result = report.analyze(s, models=("paper",), simulate_margin=False)
    assert result["models"]["paper"]["varying"]["mean_square"]["stable"] is False
    assert "False (ρ = 1.004825, E|x|² rate +0.481/s)" in report.format_table(result)


def _adversarial(S: int, E: int):
    """Periodic age schedules of two links within [S, S + E] periods: held
    at the oldest age, sawtooth lost runs (phase-shifted between the links),
    hold at the oldest age, drop (to S or half way) and hold there, then
    climb back, the links in or out of phase."""
    yield np.full((1, 2), S + E)
    saw = np.arange(S, S + E + 1)
    for shift in range(0, E + 1, max(1, E // 3)):
        yield np.stack([saw, np.roll(saw, shift)], axis=1)
    for hold, low, dwell in itertools.product((1, 5, 16, 32), (S, S + E // 2), (1, 8)):
        seq = np.array([S + E] * hold + [low] * dwell + list(range(low + 1, S + E)))
        for shift in (0, len(seq) // 2):
            yield np.stack([seq, np.roll(seq, shift)], axis=1)


def test_age_pattern_growth_matches_the_exact_engine(tmp_path, paper_yaml):
    """An adversarial schedule (20 periods at age 29, drop to 10, climb)
    replayed on the exact engine decays at the rate of its period map."""
    from drakesync.schedule import Schedule
    s = two_robots(paper_yaml, **{"communication.delay": 0.1})
    net = Network.from_scenario(s)
    seq = np.array([29] * 20 + list(range(10, 29)))
    pattern = np.stack([seq, np.roll(seq, len(seq) // 2)], axis=1)
    rate = np.log(jump.age_pattern_growth(net, pattern)) / 0.01
    T = 6001
    held = np.maximum(np.arange(T)[:, None] - pattern[np.arange(T) % len(pattern)], -1)
    Schedule(held=np.maximum.accumulate(held, axis=0), sender=np.array([link.sender for link in net.links]),
             receiver=np.array([link.receiver for link in net.links]),
             steps=np.array([link.steps for link in net.links]), period=0.01).save(tmp_path / "s.npz")
    run = simulate(with_overrides(s, {"communication.schedule": str(tmp_path / "s.npz"),
                                      "trajectory.amplitude": 0.0, "simulation.engine": "exact",
                                      "simulation.duration": 60.0, "simulation.log_period": 0.01}))
    err = np.abs(run.q - run.q_d[:, None, :]).max(axis=(1, 2))

    def peak(a, b):
        return np.log(err[(run.t >= a) & (run.t < b)].max())
    assert (peak(50, 60) - peak(30, 40)) / 20 == pytest.approx(rate, abs=0.01)
    assert rate == pytest.approx(-0.488, abs=0.001)


@pytest.mark.slow
def test_interval_lmi_is_sound_against_adversarial_schedules(paper_yaml):
    """The Wirtinger LMI (order 1, the default at this size) certifies E = 9
    extra periods on the two-robot network where the Jensen one (order 0)
    certifies 6, and every adversarial schedule within E = 9 decays.  The
    first that grows is at E = 16: 16 periods at age 26, a drop to 10 held
    8 periods, the climb back (growth 1.000076 per period; every schedule
    of the family decays at E = 15, the constant age first grows at 17).
    So the certificate covers 9/16 of the destabilising extra age (6/16
    before).  Values from `varying.largest_extra_periods(s, order=…)` and
    a search over 2876 such schedules per E with `jump.age_pattern_growth`."""
    from drakesync.analysis import varying
    s = two_robots(paper_yaml, **{"communication.delay": 0.1})
    net = Network.from_scenario(s)
    assert varying.certificate_order(net) == 1
    assert varying.largest_extra_periods(s, order=0) == 6
    certified = varying.largest_extra_periods(s)
    assert certified == 9
    for E in range(certified + 1):
        assert max(jump.age_pattern_growth(net, a) for a in _adversarial(10, E)) < 1
    growth = {E: max(jump.age_pattern_growth(net, a) for a in _adversarial(10, E)) for E in (15, 16)}
    assert growth[15] < 1 < growth[16]
    constant = [jump.age_pattern_growth(net, np.full((1, 2), 10 + E)) for E in (16, 17)]
    assert constant[0] < 1 < constant[1]


@pytest.mark.slow
def test_gilbert_elliott_mean_square_rate_against_monte_carlo(paper_yaml):
    """Burst loss (good -> bad 0.02, bad -> good 0.5, every bad message
    lost) at 0.25 s: one second moment per pair of chain states; its rate
    −0.339/s against 200 seeds' −0.335/s."""
    s = two_robots(paper_yaml, **{"communication.delay": 0.25, "communication.loss_model": "gilbert_elliott",
                                  "communication.gilbert_elliott": {"good_to_bad": 0.02, "bad_to_good": 0.5}})
    report = jump.mean_square_report(s)
    assert report["stable"] and report["rate_per_s"] == pytest.approx(-0.339, abs=0.001)
    assert _monte_carlo_rate(s, 200) == pytest.approx(report["rate_per_s"], abs=0.05)
