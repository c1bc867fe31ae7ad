"""Analysis of real networks (issue 16): directed graphs by complex
Laplacian modes, the interval time-varying delay LMI, packet loss."""

import cmath
import math

import numpy as np
import pytest

from drakesync.analysis import lmi, spectral, varying
from drakesync.analysis.linear_model import (
    DelaySystem,
    VaryingDelaySystem,
    closed_loop,
    modal_systems,
    varying_loop,
)
from drakesync.analysis.report import _margin_run, analyze, format_table
from drakesync.network import Network
from drakesync.scenario import load_scenario, with_overrides

# A directed ring 1 <- 2 <- 3 <- 1 (robot i listens to robot i+1), equal gains.
DIRECTED_RING = {"network.weights": [[0, 2, 0], [0, 0, 2], [2, 0, 0]],
                 "gains.kp": 15, "gains.kd": 20, "gains.lambda": 1.0}
DIRECTED_RING_MARGIN = 0.393622  # the crossing search's τ* (s) to 1e-6 (both methods, every mode)


def directed_ring(paper_yaml, **overrides):
    return load_scenario(paper_yaml, overrides=DIRECTED_RING | overrides)


def complex_scalar_margin(a: float, b: float, phi: float) -> float:
    """x' = −a x − b e^{iφ} x(t − τ), b > |a|: iω + a + b e^{i(φ − ωτ)} = 0 at
    ω = ±sqrt(b² − a²), so φ − ωτ ≡ arg(−(a + iω)) (mod 2π); the smallest τ > 0."""
    taus = []
    for omega in (math.sqrt(b * b - a * a), -math.sqrt(b * b - a * a)):
        psi = cmath.phase(-(a + 1j * omega))
        taus.append(((phi - psi) / omega) % (2 * math.pi / abs(omega)))
    return min(taus)


@pytest.mark.parametrize("a, b, phi", [(0.5, 1.0, 0.7), (0.5, 1.0, -0.7), (-0.3, 2.0, 1.2)])
def test_complex_scalar_margin_matches_closed_form(a, b, phi):
    system = DelaySystem.from_dict({0: np.array([[-a + 0j]]), 1: np.array([[-b * cmath.exp(1j * phi)]])})
    expected = complex_scalar_margin(a, b, phi)
    by_crossing = spectral.margin_by_crossings(system)
    by_colloc = spectral.margin_by_collocation(system, tau_max=2 * expected)
    assert not system.is_real
    assert by_crossing.tau == pytest.approx(expected, abs=1e-8)
    assert by_colloc.tau == pytest.approx(expected, abs=1e-8)
    assert abs(by_crossing.omega) == pytest.approx(math.sqrt(b * b - a * a), abs=1e-8)


def test_directed_modes_give_the_whole_loops_margin(paper_yaml):
    net = Network.from_scenario(directed_ring(paper_yaml))
    whole = closed_loop(net, joint=0)
    modes = modal_systems(whole, laplacian=net.Kc)
    kappas = sorted((k for k, _ in modes), key=lambda k: (k.real, k.imag))
    # Eigenvalues of the directed ring's Laplacian: 2(1 − e^{±2πi/3}) = 3 ± i√3, and 0.
    assert kappas == pytest.approx([0, 3 - 1j * math.sqrt(3), 3 + 1j * math.sqrt(3)], abs=1e-12)
    margins = {round(k.imag): spectral.margin_by_crossings(m) for k, m in modes}
    assert margins[0].tau is None                                    # consensus mode: no delay term
    assert margins[2].tau == pytest.approx(margins[-2].tau, abs=1e-12)   # conjugate modes ...
    assert margins[2].omega == pytest.approx(-margins[-2].omega, abs=1e-9)  # ... opposite ω
    full = spectral.margin_by_crossings(whole)
    assert full.tau == pytest.approx(DIRECTED_RING_MARGIN, abs=1e-6)
    assert margins[2].tau == pytest.approx(full.tau, abs=1e-10)
    assert spectral.margin_by_collocation(modes[1][1], tau_max=0.8).tau == pytest.approx(full.tau, abs=1e-8)
    # Unequal gains: the loop does not split.
    unequal = Network.from_scenario(directed_ring(paper_yaml, **{"gains.kp": [18, 10, 15]}))
    assert modal_systems(closed_loop(unequal, joint=0), laplacian=unequal.Kc) is None


def test_directed_margin_against_simulated_bracket(paper_yaml):
    """Exact-engine runs at 5 % below and above the margin (on the h grid)
    decay and grow: the next roots are at Re s < −0.7, so 30 s show it."""
    s = directed_ring(paper_yaml)
    h = s.communication.period
    below, above = (math.floor(0.95 * DIRECTED_RING_MARGIN / h) * h,
                    math.ceil(1.05 * DIRECTED_RING_MARGIN / h) * h)
    runs = [_margin_run(s, tau, duration=30.0, engine="exact", window=2.0) for tau in (below, above)]
    assert [r["unstable"] for r in runs] == [False, True]
    assert runs[0]["growth_rate"] < -0.03 and runs[1]["growth_rate"] > 0.03


def test_analyze_reports_paper_conditions_not_applicable_on_directed_graph(paper_yaml):
    report = analyze(directed_ring(paper_yaml), models=("paper",), simulate_margin=False)
    r = report["models"]["paper"]
    for key in ("eq45", "printed_lmi"):
        assert r[key]["applicable"] is False and r[key]["tau"] is None
    assert r["delay_free"]["applicable"] is False and r["delay_free"]["kp_positive"]
    assert r["exact"]["tau"] == pytest.approx(DIRECTED_RING_MARGIN, abs=1e-6)
    assert r["exact"]["per_joint"][0]["modal"]["difference_to_whole_loop"] < 1e-10
    table = format_table(report)
    assert table.count("not applicable (directed graph)") == 4
    modal_row = next(line for line in table.splitlines() if line.startswith("exact margin by Laplacian"))
    assert modal_row.split()[-1] == "0.3936"


# Two robots, strongly coupled: constant-delay exact margin 0.27666 s at ω = 6.30 rad/s.
TWO_ROBOTS = {"robots": [{"name": "robot1", "q0": [2.5, 2.5]}, {"name": "robot2", "q0": [-2.0, -2.0]}],
              "network.weights": [[0, 3.0], [3.0, 0]], "gains.kp": 15, "gains.kd": 20,
              "gains.lambda": 1.0, "communication.delay": 0.1}
TWO_ROBOTS_CERTIFIED = 9    # periods beyond the 10 of the link, the Wirtinger LMI: ages in [0.10, 0.20] s


def test_varying_loop_at_constant_ages_is_the_closed_loop(paper_yaml):
    net = Network.from_scenario(load_scenario(paper_yaml))
    tau = net.links[0].delay
    loop = varying_loop(net, joint=0, ages={(link.sender, link.receiver): (tau, tau) for link in net.links})
    whole = closed_loop(net, joint=0)
    assert len(loop.mats) == 36          # 6 links, 24 two-hop paths, 6 (oldest, link) paths
    for m, A in zip(whole.mults, whole.mats):
        summed = sum(B for B, a in zip(loop.mats, loop.lower) if a == pytest.approx(m * tau))
        np.testing.assert_allclose(summed, A[:, :3], atol=1e-14)
        assert not A[:, 3:].any()        # only positions are delayed
    np.testing.assert_allclose(loop.A0, whole.A0, atol=0)


def test_interval_lmi_on_benchmark():
    """ẋ = A x + A_d x(t − h(t)), the benchmark of test_analysis.py: h(t) ∈ [0, h̄]
    with ḣ unbounded is certified to h̄ = 1.86 (Park, Ko & Jeong 2011 report 1.86
    for this LMI's family); a thin interval near τ gives the constant-delay Jensen
    bound (4.47 s)."""
    A0, Ad = np.array([[-2.0, 0.0], [0.0, -0.9]]), np.array([[-1.0, 0.0], [-1.0, -1.0]])

    def holds(lo, hi):
        return lmi.interval_lmi_holds(VaryingDelaySystem(A0=A0, cols=np.arange(2), mats=(Ad,),
                                                         lower=(lo,), upper=(hi,)))
    bound = lmi.largest_delay(lambda h: holds(0.0, h), tau_cap=10.0, tol=1e-3)
    assert bound.tau == pytest.approx(1.8575, abs=2e-3)
    assert holds(4.4, 4.401) and not holds(4.5, 4.501)


def test_bessel_legendre_interval_lmi_on_benchmark():
    """The same benchmark with the tighter orders (lmi module doc): order 1
    (Wirtinger, S-procedure on the sub-interval averages) certifies h(t) ∈
    [0, 2.11] where order 0 stops at 1.8575; a thin interval at 6.0 is
    certified by order 2 and none at 6.15, below the exact margin 6.1725 s
    (values from these bisections)."""
    A0, Ad = np.array([[-2.0, 0.0], [0.0, -0.9]]), np.array([[-1.0, 0.0], [-1.0, -1.0]])

    def holds(lo, hi, order):
        return lmi.interval_lmi_holds(VaryingDelaySystem(A0=A0, cols=np.arange(2), mats=(Ad,),
                                                         lower=(lo,), upper=(hi,)), order=order)
    bound = lmi.largest_delay(lambda h: holds(0.0, h, 1), tau_cap=10.0, tol=1e-3)
    assert bound.tau == pytest.approx(2.11, abs=2e-3)
    assert holds(6.0, 6.001, 2) and not holds(6.0, 6.001, 1)
    assert not any(holds(tau, tau + 1e-3, order) for tau in (6.15, 6.2) for order in (1, 2))


def test_varying_delay_certificate_is_sound_on_monte_carlo_runs(paper_yaml):
    """The certified ages lie below the constant-delay margin, and exact-engine
    runs whose schedules stay inside them converge (3 seeds, jitter up to the
    certified extra age)."""
    s = load_scenario(paper_yaml, overrides=TWO_ROBOTS)
    margin = spectral.margin_by_crossings(closed_loop(Network.from_scenario(s), joint=0)).tau
    assert margin == pytest.approx(0.27666, abs=1e-5)
    assert varying.largest_extra_periods(s) == TWO_ROBOTS_CERTIFIED
    h = s.communication.period
    cert = varying.varying_delay_certificate(s, tau_min=0.1, tau_max=0.1 + (TWO_ROBOTS_CERTIFIED + 1) * h)
    assert cert["holds"] and cert["tau_max"] < margin
    assert varying.varying_delay_certificate(s, tau_min=0.1, tau_max=0.1 + 2 * margin)["holds"] is False
    for seed in (1, 2, 3):
        run = with_overrides(s, {"communication.jitter": TWO_ROBOTS_CERTIFIED, "communication.seed": seed})
        assert varying.schedule_extra_periods(run) <= TWO_ROBOTS_CERTIFIED
        result = _margin_run(run, 0.1, duration=20.0, engine="exact", window=2.0)
        assert result["growth_rate"] < -0.5


def test_loss_certificate_counts_the_covered_seeds(paper_yaml):
    s = load_scenario(paper_yaml, overrides=TWO_ROBOTS | {"communication.jitter": 3,
                                                          "communication.loss": 0.3})
    seeds = range(1, 11)
    cert = varying.loss_certificate(s, seeds=seeds)
    assert (cert.jitter, cert.extra_periods, cert.burst, cert.order) == (3, TWO_ROBOTS_CERTIFIED, 6, 1)
    late = [varying.schedule_extra_periods(with_overrides(s, {"communication.seed": k})) for k in seeds]
    assert cert.within == pytest.approx(np.mean([x <= TWO_ROBOTS_CERTIFIED for x in late]))
    assert 0 < cert.within < 1                  # some schedules lose more than 3 in a row
