"""Counterexamples of issue 21 items 1 and 5: defective Laplacians (Jordan
blocks) that the whole-loop crossing search missed, and the certificate's
bookkeeping of extra ages (bisection from a large start, the initial
message, total loss)."""

import json

import numpy as np
import pytest

from drakesync.analysis import spectral, varying
from drakesync.analysis.linear_model import closed_loop, joint_systems, modal_systems
from drakesync.analysis.margins import ExtraAgeCache, age_scenario, exact_margin, scenario_margin
from drakesync.analysis.report import analyze, format_table
from drakesync.network import Network
from drakesync.scenario import load_scenario
from drakesync.schedule import make_schedule

EQUAL = {"gains.kp": 15, "gains.kd": 20}
# The leader chain 1 -> 2 -> 3 with equal weights: Kc has the eigenvalue 2 twice, one Jordan block.
CHAIN3 = EQUAL | {"network.weights": [[0, 0, 0], [2, 0, 0], [0, 2, 0]], "gains.lambda": 1.0}
CHAIN3_MARGIN = 1.1265531     # s: the mode κ = 2 alone (a 3-state loop, a simple root)
# Four robots, 1 -> 2 -> 3 -> 4 with weight 1.5: one Jordan block of size 3.
CHAIN4 = EQUAL | {"robots": [{"name": f"robot{i + 1}", "q0": [0.1 * i, 0.1 * i]} for i in range(4)],
                  "network.weights": [[0, 0, 0, 0], [1.5, 0, 0, 0], [0, 1.5, 0, 0], [0, 0, 1.5, 0]]}
CHAIN4_MARGINS = {0.5: 1.3335432, 1.0: 1.8906236}   # s, the mode κ = 1.5 alone
TWO_ROBOTS = {"robots": [{"name": "robot1", "q0": [2.5, 2.5]}, {"name": "robot2", "q0": [-2.0, -2.0]}],
              "network.weights": [[0, 3.0], [3.0, 0]], **EQUAL, "gains.lambda": 1.0}


def _net(paper_yaml, overrides):
    return Network.from_scenario(load_scenario(paper_yaml, overrides=overrides))


def test_jordan_block_mode_is_a_simple_root(paper_yaml):
    """The mode of the repeated eigenvalue gives the margin to 1e-7 s (the
    reference the whole loop is checked against)."""
    net = _net(paper_yaml, CHAIN3)
    modes = modal_systems(closed_loop(net, joint=0), laplacian=net.Kc)
    taus = sorted(spectral.margin_by_crossings(m).tau or np.inf for _, m in modes)
    assert taus[0] == pytest.approx(CHAIN3_MARGIN, abs=1e-7) and taus[1] == taus[0]
    assert taus[2] == np.inf                       # the consensus mode


def test_whole_loop_crossing_search_finds_a_double_root(paper_yaml):
    """The whole 9-state loop has the mode's root twice (a Jordan block);
    the crossing search used to find no crossing at all ("stable for every
    delay")."""
    margin = spectral.margin_by_crossings(closed_loop(_net(paper_yaml, CHAIN3), joint=0))
    assert margin.tau == pytest.approx(CHAIN3_MARGIN, abs=1e-6)


@pytest.mark.parametrize("lam", sorted(CHAIN4_MARGINS))
def test_triple_jordan_block_margin_is_never_above_the_mode(paper_yaml, lam):
    """A Jordan block of size 3: the root is known on the whole loop only to
    about eps^(1/3); the reported margin is the smallest method's, within
    1e-4 s of the mode's and never above it."""
    net = _net(paper_yaml, CHAIN4 | {"gains.lambda": lam})
    found = exact_margin([closed_loop(net, joint=0)], laplacian=net.Kc)
    assert not found["stable_for_every_delay"]
    assert CHAIN4_MARGINS[lam] - 1e-4 < found["tau"] <= CHAIN4_MARGINS[lam] + 1e-9
    whole = found["per_joint"][0]["crossings"]["tau"]
    assert whole == pytest.approx(CHAIN4_MARGINS[lam], abs=1e-4)


def test_jordan_chain_margin_over_joints_and_for_the_sweep_pictures(paper_yaml):
    """`analyze`'s exact margin of the chain said "stable for every delay"
    with the methods apart by inf; the scenario margin (the sweep pictures'
    τ*) too."""
    s = load_scenario(paper_yaml, overrides=CHAIN3)
    net = Network.from_scenario(s)
    found = exact_margin(joint_systems(net), laplacian=net.Kc)
    assert found["tau"] == pytest.approx(CHAIN3_MARGIN, abs=1e-6)
    assert found["methods_agree_to"] < 1e-6
    assert not found["stable_for_every_delay"]
    assert scenario_margin(s) == pytest.approx(CHAIN3_MARGIN, abs=1e-6)


def test_largest_extra_periods_bisects_from_a_large_start(monkeypatch, paper_yaml):
    """From start 40 with the limit 64 the doubling overshoots at once; the
    answer used to be the start (40) where the true E is 45."""
    tried = []

    def certificate(scenario, *, extra_periods, model=None, order=None):
        tried.append(extra_periods)
        return {"holds": extra_periods <= 45}

    monkeypatch.setattr(varying, "extra_age_certificate", certificate)
    s = load_scenario(paper_yaml)
    for start in (0, 10, 40, 45, 46, 64, 100):
        assert varying.largest_extra_periods(s, start=start) == 45
    assert max(tried) <= varying.MAX_BURST_PERIODS
    assert varying.largest_extra_periods(s, start=50, limit=30) == 30


def _initial_lateness(scenario) -> int:
    """Periods beyond its delay that some link holds the initial message."""
    schedule = make_schedule(scenario, Network.from_scenario(scenario))
    first = np.argmax(schedule.held >= 0, axis=0)
    first = np.where((schedule.held >= 0).any(axis=0), first, schedule.n_periods)
    return int(np.max(first - schedule.steps))


def test_schedule_extra_periods_counts_the_initial_message(paper_yaml):
    """Seed 69 holds the initial message 9 periods late and no later
    message as late within 2 s: the count used to skip held = −1 (8)."""
    s = load_scenario(paper_yaml, overrides=TWO_ROBOTS | {
        "communication.delay": 0.4, "communication.loss": 0.5, "communication.seed": 69,
        "simulation.duration": 2.0})
    assert _initial_lateness(s) == 9
    assert varying.schedule_extra_periods(s) == 9


def test_total_loss_is_never_covered(paper_yaml):
    """loss = 1: every receiver holds the initial message for the whole run
    (n_periods − S late), which no certificate covers."""
    s = load_scenario(paper_yaml, overrides=TWO_ROBOTS | {
        "communication.delay": 0.1, "communication.loss": 1.0, "simulation.duration": 2.0})
    assert varying.schedule_extra_periods(s) == 201 - 10
    assert _initial_lateness(s) == 201 - 10


def test_analyze_table_says_total_loss_is_not_covered(monkeypatch, paper_yaml):
    monkeypatch.setattr(varying, "largest_extra_periods", lambda *a, **k: 6)
    s = load_scenario(paper_yaml, overrides=TWO_ROBOTS | {
        "communication.delay": 0.1, "communication.loss": 1.0, "simulation.duration": 2.0})
    report = analyze(s, models=("paper",), simulate_margin=False)
    assert report["models"]["paper"]["varying"]["within"] == 0.0
    assert "191 (not covered)" in format_table(report)


def test_an_interval_lmi_too_large_to_solve_is_not_none_certified(monkeypatch, paper_yaml, caplog, tmp_path):
    """Past MAX_UNKNOWNS the LMI is not solved: the table said "none
    certified" and "not covered" (a bisection of skipped solves read as
    failures), and a sweep picture cached None as "not even E = 0".  The
    report also reads the plan's schedule: none is drawn again."""
    monkeypatch.setattr(varying, "MAX_UNKNOWNS", 10)
    drawn = []
    monkeypatch.setattr(varying, "make_schedule", lambda *a: drawn.append(a) or make_schedule(*a))
    s = load_scenario(paper_yaml, overrides=TWO_ROBOTS | {
        "communication.delay": 0.1, "communication.loss": 0.3, "simulation.duration": 2.0})
    report = analyze(s, models=("paper",), simulate_margin=False)
    v = report["models"]["paper"]["varying"]
    assert v["skipped"].startswith("not solved:") and v["extra_periods"] is None and not drawn
    table = format_table(report)
    assert "not solved (too large)" in table and "(the LMI was not solved)" in table
    assert "none certified" not in table and "not covered" not in table
    with caplog.at_level("WARNING"):
        assert ExtraAgeCache(tmp_path / "certificates.json").largest("d", s) is None
    assert "interval LMI is not solved" in caplog.text


def test_monte_carlo_share_at_total_loss_is_zero(tmp_path, paper_yaml):
    """A sweep with loss 1.0 drew its cells "≥1.00 certified": every seed
    holds the initial message for the whole run, so none is covered."""
    from drakesync.sweep import pictures
    from drakesync.sweep.grid import make_grid, parse_axes, scenario_digest
    from drakesync.sweep.summary import summarize
    axes = parse_axes(["communication.seed=1:3:1", "communication.loss=1.0", "simulation.duration=2"])
    points = make_grid(paper_yaml, axes)
    digest = scenario_digest(age_scenario(points[0].scenario))
    (tmp_path / pictures.CERTIFICATES_NAME).write_text(json.dumps({digest: 6}))
    assert pictures.certified_shares(points, summarize(points, {}, axes), tmp_path) == [(6, 0.0)]


def test_extra_age_cache_computes_once(tmp_path, monkeypatch, paper_yaml):
    calls = []
    monkeypatch.setattr(varying, "largest_extra_periods", lambda s: calls.append(s) or 7)
    lossy = load_scenario(paper_yaml, overrides={"communication.loss": 0.3, "communication.seed": 4})
    base = age_scenario(lossy)
    assert base.communication.loss is None and base.communication.seed == 0
    path = tmp_path / "certificates.json"
    assert ExtraAgeCache(path).largest("d1", lossy) == 7
    assert ExtraAgeCache(path).largest("d1", lossy) == 7          # from the file
    assert len(calls) == 1 and calls[0] == base
    assert json.loads(path.read_text()) == {"d1": 7}
