"""Stability analysis (issue 4): exact margins, the LMIs, eq. (45), the
simulated margin and the `analyze` command's refusals."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from drakesync.analysis import lmi, plots, spectral
from drakesync.analysis import report as report_module
from drakesync.analysis.linear_model import DelaySystem, closed_loop
from drakesync.analysis.report import (
    analyze,
    assumptions,
    bracket_check,
    eq45_bounds,
    format_table,
    simulated_margin,
)
from drakesync.analysis.sampled import sampled_margin
from drakesync.network import Network
from drakesync.scenario import load_scenario, with_overrides
from drakesync.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "diagrams" / "paper.yaml"
RING5 = ROOT / "diagrams" / "ring5.yaml"
BENCHMARK = DelaySystem.from_dict({0: np.array([[-2.0, 0.0], [0.0, -0.9]]),
                                   1: np.array([[-1.0, 0.0], [-1.0, -1.0]])})
BENCHMARK_MARGIN = 6.1725   # literature value (e.g. Gu, Kharitonov & Chen 2003)


def scalar(a, b):
    """x' = −a x − b x(t − τ)."""
    return DelaySystem.from_dict({0: np.array([[-a]]), 1: np.array([[-b]])})


def paper_system(lam=1.0, model="paper"):
    s = load_scenario(PAPER, overrides={"gains.lambda": lam, "communication.model": model})
    return closed_loop(Network.from_scenario(s), joint=0)


@pytest.mark.parametrize("a, b", [(0.5, 1.0), (0.0, 1.0), (-0.5, 1.0), (1.0, 3.0), (-2.0, 2.5)])
def test_scalar_margin_matches_closed_form(a, b):
    expected = math.acos(-a / b) / math.sqrt(b * b - a * a)
    by_crossing = spectral.margin_by_crossings(scalar(a, b))
    by_colloc = spectral.margin_by_collocation(scalar(a, b), tau_max=2 * expected)
    assert by_crossing.tau == pytest.approx(expected, abs=1e-6)
    assert by_colloc.tau == pytest.approx(expected, abs=1e-6)
    assert by_crossing.omega == pytest.approx(math.sqrt(b * b - a * a), abs=1e-6)


@pytest.mark.parametrize("a, b", [(1.0, 1.0), (2.0, 1.0), (1.0, -0.5)])
def test_scalar_stable_for_every_delay(a, b):
    assert spectral.scalar_margin(a, b) is None
    margin = spectral.margin_by_crossings(scalar(a, b))
    assert margin.stable_without_delay and margin.tau is None


def test_benchmark_margin_and_lmis():
    assert spectral.margin_by_crossings(BENCHMARK).tau == pytest.approx(BENCHMARK_MARGIN, abs=1e-3)
    assert spectral.margin_by_collocation(BENCHMARK, tau_max=10.0).tau == pytest.approx(
        BENCHMARK_MARGIN, abs=1e-3)
    sound = lmi.jensen_bound(BENCHMARK, guess=BENCHMARK_MARGIN)
    assert sound.tau is not None and 4.0 < sound.tau < BENCHMARK_MARGIN   # Jensen: about 4.47
    check = lmi.soundness_check(BENCHMARK_MARGIN, B0=BENCHMARK.A0, B1=BENCHMARK.mats[0],
                                tau_cap=20.0)
    assert check["unsound"] and check["printed_bound"]["tau"] > BENCHMARK_MARGIN


def test_printed_lmi_unsound_on_scalar_system():
    exact = spectral.scalar_margin(0.5, 1.0)
    assert exact == pytest.approx(2.418, abs=1e-3)
    check = lmi.soundness_check(exact, tau_cap=20.0)
    assert check["unsound"]
    assert "unsound" in check["explanation"]
    # The sound LMI stays below the exact margin on the same system.
    assert lmi.jensen_bound(scalar(0.5, 1.0), guess=exact).tau < exact


def test_exact_methods_agree_on_paper_scenario():
    system = paper_system(lam=1.0)
    by_crossing = spectral.margin_by_crossings(system)
    by_colloc = spectral.margin_by_collocation(system, tau_max=2 * by_crossing.tau)
    assert by_crossing.tau == pytest.approx(by_colloc.tau, abs=1e-6)
    assert by_crossing.omega == pytest.approx(by_colloc.omega, abs=1e-6)
    # The margin is where the rightmost root crosses: stable just below, unstable above.
    assert spectral.spectral_abscissa(system, by_crossing.tau - 1e-3) < 0
    assert spectral.spectral_abscissa(system, by_crossing.tau + 1e-3) > 0


def test_linear_model_matches_exact_engine_decay():
    """The model's rightmost root is the decay rate the simulation shows."""
    # At τ = 1 s the rightmost pair (−0.048 ± 2.06i) is far from the next (−0.60).
    s = load_scenario(PAPER, overrides={"gains.lambda": 1.0, "communication.delay": 1.0,
                                        "trajectory.amplitude": 0.0,
                                        "simulation.engine": "exact",
                                        "simulation.duration": 40.0})
    result = simulate(s)
    err = np.max(np.abs(result.q - result.q_d[:, None, :]), axis=(1, 2))
    t = result.t
    window = [(t >= a) & (t < a + 3.1) for a in (15.0, 35.0)]    # ≥ one period 2π/2.06 s
    rate = (math.log(err[window[1]].max()) - math.log(err[window[0]].max())) / 20.0
    assert rate == pytest.approx(spectral.spectral_abscissa(paper_system(1.0), 1.0), abs=0.005)


@pytest.mark.slow
def test_simulated_bracket_agrees_with_the_sampled_margin():
    """The runs simulate the sampled loop: at Λ = 1 their bracket holds its
    last stable delay (109 periods) and first unstable one (110)."""
    s = load_scenario(PAPER, overrides={"gains.lambda": 1.0})
    exact = spectral.margin_by_crossings(paper_system(lam=1.0))
    margin = sampled_margin(Network.from_scenario(s)).as_dict()
    assert (margin["periods"], margin["unstable_periods"]) == (109, 110)
    sim = bracket_check(simulated_margin(s, guess=1.10, omega=exact.omega, duration=16.0,
                                         engine="diagram"), margin)
    lo, hi = sim["bracket"]
    assert hi - lo <= 0.02 + 1e-12
    assert sim["agrees"] and sim["disagreement"] == 0.0
    assert len(sim["runs"]) <= 3
    assert {r["tau"]: r["unstable"] for r in sim["runs"]}[lo] is False


def test_bracket_check_reports_disagreement():
    """A bracket whose stable end lies past the sampled loop's first
    unstable delay disagrees, by how far (the issue's directed example:
    [1.49, 1.51] against a margin of 1.15 s)."""
    margin = {"tau": 1.15, "unstable_periods": 116, "period": 0.01}
    sim = bracket_check({"bracket": [1.49, 1.51], "period": 0.01}, margin)
    assert sim["agrees"] is False and sim["disagreement"] == pytest.approx(0.34)
    assert "DISAGREES with the sampled margin by 0.34 s" in report_module._simulated_cell(sim)
    assert bracket_check({"bracket": [1.15, 1.16], "period": 0.01}, margin)["agrees"]


def test_eq45_on_hand_computed_graph():
    # Path graph 1-2-3 with unit weights: Laplacian eigenvalues 0, 1, 3.
    s = with_overrides(load_scenario(PAPER), {
        "network.weights": [[0, 1, 0], [1, 0, 1], [0, 1, 0]], "gains.lambda": 0.5})
    result = eq45_bounds(Network.from_scenario(s))
    assert result["laplacian_eigenvalues"] == pytest.approx([1.0, 3.0])
    by_kappa = {round(b["kappa"]): b["tau_c"] for b in result["bounds"]}
    assert by_kappa[1] == pytest.approx(4 * math.pi / (3 * math.sqrt(3)))   # arccos(−1/2)/sqrt(3/4)
    assert by_kappa[3] == pytest.approx(math.acos(-1 / 6) / math.sqrt(8.75))
    assert result["tau"] == pytest.approx(math.acos(-1 / 6) / math.sqrt(8.75))
    # κ = 1 ≤ Λ = 2 gives no bound.
    result = eq45_bounds(Network.from_scenario(with_overrides(s, {"gains.lambda": 2.0})))
    assert {round(b["kappa"]): b["tau_c"] for b in result["bounds"]}[1] is None
    assert result["tau"] == pytest.approx(math.acos(-2 / 3) / math.sqrt(5))


def ring5_system(model: str, **overrides) -> DelaySystem:
    s = load_scenario(RING5, overrides={"communication.model": model, **overrides})
    return closed_loop(Network.from_scenario(s), joint=0)


@pytest.mark.parametrize("model", ["paper", "local"])
def test_ring5_stable_for_every_delay_found_quickly(model, monkeypatch):
    """ring5 (15 states, delays up to 20 units): the crossing search takes a
    few hundred 15×15 eigen-decompositions (the Kronecker companion it
    replaces was 9000 square) and finds no crossing; collocation, an
    independent method, sees the rightmost root left of the axis."""
    system = ring5_system(model)
    evaluated = []
    circle_eigen = spectral._circle_eigen
    monkeypatch.setattr(spectral, "_circle_eigen",
                        lambda s, thetas: evaluated.append(len(thetas)) or circle_eigen(s, thetas))
    margin = spectral.margin_by_crossings(system)
    assert margin.stable_without_delay and margin.tau is None
    assert sum(evaluated) < 2000
    for tau in (0.5, 2.0, 5.0):
        assert spectral.spectral_abscissa(system, tau, nodes=16) < -0.05


def test_ring5_crossing_agrees_with_collocation():
    """At Λ = 1 the `paper` loop of ring5 has a margin; collocation's scan
    finds the same first crossing."""
    system = ring5_system("paper", **{"gains.lambda": 1.0})
    by_crossing = spectral.margin_by_crossings(system)
    assert by_crossing.tau == pytest.approx(3.9805, abs=1e-4)
    by_colloc = spectral.margin_by_collocation(system, tau_max=1.25 * by_crossing.tau, steps=10)
    assert by_colloc.tau == pytest.approx(by_crossing.tau, abs=1e-6)
    assert by_colloc.omega == pytest.approx(by_crossing.omega, abs=1e-6)


def test_collocation_generator_keeps_only_delayed_histories():
    """The generator carries histories of x only (5 of 15 states for ring5):
    its rightmost roots are those of the full (nodes+1)·d collocation."""
    system = ring5_system("paper")
    assert spectral.generator_matrix(system, 2.0, nodes=16).shape == (15 + 16 * 5,) * 2
    roots = spectral.rightmost_roots(system, 2.0, count=2, nodes=16)
    assert roots[0].real == pytest.approx(-0.38615, abs=1e-5)
    assert abs(roots[0].imag) == pytest.approx(1.505, abs=1e-3)
    residual = np.linalg.svd(spectral.characteristic_matrix(system, roots[0], 2.0), compute_uv=False)
    assert residual[-1] < 1e-9


def test_assumptions_warn_about_mass_scale_and_disconnected_graph():
    s = load_scenario(PAPER)
    assert assumptions(s)["notes"] == []
    with pytest.warns(UserWarning, match="mass_scale = 1.2 is not used"):
        found = assumptions(with_overrides(s, {"controller_model.mass_scale": 1.2}))
    assert not found["exact_cancellation"] and found["mass_scale"] == 1.2
    apart = with_overrides(s, {"network.weights": [[0, 1, 0], [1, 0, 0], [0, 0, 0]]})
    with pytest.warns(UserWarning, match="disconnected"):
        found = assumptions(apart)
    assert found["graph_components"] == [["robot1", "robot2"], ["robot3"]]


@pytest.mark.slow
def test_analyze_writes_report_and_plots(tmp_path, monkeypatch):
    monkeypatch.setattr(plots, "CHART_LAMBDAS", np.array([0.5, 1.0, 3.0]))
    monkeypatch.setattr(plots, "CURVE_POINTS", 8)
    figures = {}
    save = plots.save_figure
    monkeypatch.setattr(plots, "save_figure", lambda fig, path: figures.update({Path(path).name: (
        [t.get_text() for t in fig.axes[0].get_legend().get_texts()],
        [list(line.get_ydata()) for line in fig.axes[0].get_lines()])}) or save(fig, path))
    s = load_scenario(PAPER, overrides={"gains.lambda": 1.0})
    report = analyze(s, models=("paper",), out_dir=tmp_path, simulate_margin=False)
    r = report["models"]["paper"]
    assert r["delay_free"]["kd_minus_kc_positive_definite"] and r["delay_free"]["shortcut_16"]
    exact = r["exact"]["tau"]
    assert r["exact"]["methods_agree_to"] < 1e-6
    assert 0 < r["jensen_lmi"]["tau"] < exact < r["eq45"]["tau"]   # sound below, (45) above
    assert r["printed_lmi"]["soundness"]["unsound"]
    assert r["stable_at_scenario_delay"]                            # τ = 0.5 s < margin
    assert (r["sampled"]["periods"], r["sampled"]["unstable_periods"]) == (109, 110)
    assert "109 periods (1.09 s); unstable at 110 (1.10 s)" in format_table(report)
    saved = json.loads((tmp_path / "analysis.json").read_text())
    assert saved["models"]["paper"]["exact"]["tau"] == pytest.approx(exact)
    assert saved["assumptions"]["exact_cancellation"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [   # written whole, no temporary left
        "analysis.json", "rightmost.png", "stability_chart.png"]
    for name in ("rightmost.png", "stability_chart.png"):
        assert (tmp_path / name).stat().st_size > 0
    table = format_table(report)
    assert "exact margin" in table
    assert "test system x' = −0.5·x − 1·x(t − τ) (not the scenario's)" in table.splitlines()[-1]
    # Λ = 3 is stable for every delay: hatched, and no margin point drawn at the top edge.
    legend, lines = figures["stability_chart.png"]
    assert {"stable (τ < τ*, continuous delays), 'paper'", "stable for every delay, 'paper'"} <= set(legend)
    assert math.isnan(lines[0][2]) and lines[0][1] == pytest.approx(exact)


@pytest.mark.parametrize("edit, needle", [
    (lambda d: d["communication"].update(model="psychic"), "communication.model"),
    (lambda d: d["gains"].update(kp=-1), "gains.kp"),
    (lambda d: d["network"].update(weights=[[0, 0, 0], [0, 0, 0], [1, 1, 0]]), "no spanning tree"),
    (lambda d: d["communication"].update(delay=0.505), "communication.delay"),
    (None, "no such scenario file"),
])
def test_analyze_refuses_bad_scenarios(tmp_path, edit, needle):
    path = tmp_path / "bad.yaml"
    if edit is None:
        needle = str(path)                      # a missing file
    else:
        data = yaml.safe_load(PAPER.read_text())
        edit(data)
        path.write_text(yaml.safe_dump(data))
    proc = subprocess.run([sys.executable, "-m", "drakesync.cli", "analyze", str(path)],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
