"""Analysis of real networks (issue 16): directed graphs by complex
Laplacian modes, the interval time-varying delay LMI, packet loss."""

import cmath
import math

import numpy as np
import pytest

from drakesync.analysis import spectral
from drakesync.analysis.linear_model import DelaySystem, closed_loop, modal_systems
from drakesync.analysis.report import _margin_run, analyze, format_table
from drakesync.network import Network
from drakesync.scenario import load_scenario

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
