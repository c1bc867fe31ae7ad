"""The analysis on larger networks: every stage batches its points by a
memory budget (CHUNK_BYTES) instead of holding a tensor over all of them,
and a stage that does not scale says so instead of running for an hour."""

import logging
import tracemalloc

import numpy as np
import pytest

from drakesync.analysis import plots, sampled, spectral
from drakesync.analysis.linear_model import closed_loop
from drakesync.network import Network
from drakesync.scenario import load_scenario

# ring8 starts from paper.yaml, whose uniform delay its link delays replace
pytestmark = pytest.mark.filterwarnings("ignore:.*link_delays set every link's delay")

PAPER_SAMPLED_LAMBDA2 = (239, 240)   # the paper scenario's sampled margin (test_analysis_sampled.py)


def ring8(paper_yaml) -> Network:
    """Eight robots on a bidirectional ring with one chord, per-link delays
    0.02–0.12 s: a 24-state loop with 12 delay multiples (up to 12 of the
    unit), equal gains."""
    n = 8
    rng = np.random.default_rng(3)
    weights, delays = np.zeros((n, n)), np.zeros((n, n))
    for i in range(n):
        for j in ((i + 1) % n, (i - 1) % n):
            weights[i, j], delays[i, j] = 2.0, rng.choice([0.02, 0.04, 0.06, 0.08, 0.1])
    weights[0, 4] = weights[4, 0] = 1.0
    delays[0, 4], delays[4, 0] = 0.12, 0.1
    overrides = {"robots": [{"name": f"robot{i + 1}", "q0": [0.1 * i, -0.1 * i]} for i in range(n)],
                 "network.weights": weights.tolist(), "communication.link_delays": delays.tolist(),
                 "gains.kp": 15, "gains.kd": 20, "gains.lambda": 1.0}
    return Network.from_scenario(load_scenario(paper_yaml, overrides=overrides))


def _peak_bytes(f, *args):
    tracemalloc.start()
    try:
        result = f(*args)
        return result, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_circle_eigen_memory_is_its_batch_not_its_points(paper_yaml, monkeypatch):
    """1024 points of θ on the 24-state ring: V⁻¹A_mV for every point and
    delay at once would be 1024·12·24² complex (113 MB); in batches of
    1 MB the peak stays a few MB, with the same eigenvalues and reaches as
    one batch of every point."""
    system = closed_loop(ring8(paper_yaml), joint=0)
    assert (system.dim, len(system.mults)) == (24, 12)
    thetas = np.linspace(0.0, np.pi, 1024)
    monkeypatch.setattr(spectral, "CHUNK_BYTES", 1 << 40)
    ev_whole, reach_whole = spectral._circle_eigen(system, thetas)
    monkeypatch.setattr(spectral, "CHUNK_BYTES", 1 << 20)
    assert spectral.theta_chunk(4 * 24 * 24) < 100
    (ev, reach), peak = _peak_bytes(spectral._circle_eigen, system, thetas)
    assert peak < 6 << 20
    np.testing.assert_allclose(ev, ev_whole, rtol=0, atol=1e-12)
    np.testing.assert_allclose(reach, reach_whole, rtol=1e-9, atol=0)
    assert reach.min() > 0                        # finite, non-zero reaches throughout


def test_mid_size_crossing_margin_is_the_collocation_margin(paper_yaml, monkeypatch):
    """The crossing search on the 24-state ring, its θ points and Newton
    seeds in batches of 1 MB (the seeds refined together, batch by batch),
    and collocation, an independent method, give the same first crossing
    (0.598427 s, ω 4.6918 rad/s)."""
    system = closed_loop(ring8(paper_yaml), joint=0)
    monkeypatch.setattr(spectral, "CHUNK_BYTES", 1 << 20)
    batches = []
    refine = spectral._refine_crossings
    monkeypatch.setattr(spectral, "_refine_crossings",
                        lambda s, omega, u: batches.append(len(omega)) or refine(s, omega, u))
    by_crossing = spectral.margin_by_crossings(system)
    assert len(batches) >= 2 and max(batches) == spectral.theta_chunk(8 * 24 * 24)
    by_colloc = spectral.margin_by_collocation(system, tau_max=1.25 * by_crossing.tau, steps=10)
    assert by_crossing.tau == pytest.approx(0.598427, abs=1e-6)
    assert by_colloc.tau == pytest.approx(by_crossing.tau, abs=1e-9)
    assert by_colloc.omega == pytest.approx(by_crossing.omega, abs=1e-7)


def test_return_difference_in_batches(paper_yaml, monkeypatch):
    """The sampled loop's return difference on 50 000 points of the circle
    (the winding grid refines up to 4 million) in batches of 1 MB: the
    values of one batch, at a peak of the result's size, not the
    (points, N, N) matrices'."""
    net = ring8(paper_yaml)
    loop = sampled.sampled_loop(net, joint=0)
    assert loop.modes is None                     # per-link delays: the whole 8×8 determinant
    theta = np.linspace(0.0, np.pi, 50_000)
    whole = loop.return_difference(theta)
    monkeypatch.setattr(spectral, "CHUNK_BYTES", 1 << 20)
    batched, peak = _peak_bytes(loop.return_difference, theta)
    np.testing.assert_allclose(batched, whole, rtol=1e-12, atol=0)
    assert peak < whole.nbytes * 2 + (8 << 20) < 50_000 * 64 * 16


def test_torus_test_over_its_cost_is_not_run(paper_yaml, monkeypatch, caplog):
    """Past TORUS_MAX_COST the delay-independent test is not run (a logged
    line with its cost instead of an hour of eigenvalues), and the scan
    alone gives the same sampled margin of the paper scenario."""
    net = Network.from_scenario(load_scenario(paper_yaml))
    loop = sampled.sampled_loop(net, joint=0, steps={key: sampled.TORUS_POINT for key in sampled.ray(net)[0]})
    assert sampled.torus_cost(loop) == pytest.approx(20202 * 6**3)
    monkeypatch.setattr(sampled, "TORUS_MAX_COST", 1e6)
    with caplog.at_level(logging.INFO, logger="drakesync.analysis.sampled"):
        margin = sampled.sampled_margin(net, model="paper")
    assert margin.torus_radius is None
    assert (margin.periods, margin.unstable_periods) == PAPER_SAMPLED_LAMBDA2
    assert "torus test is not run" in caplog.text and "4.4e+06 flops, limit 1e+06" in caplog.text


def test_stability_chart_over_its_budget_is_not_drawn(paper_yaml, tmp_path, monkeypatch, caplog):
    """Where the first Λ's margin says the chart's curve would take over
    CHART_BUDGET_S, the chart is not drawn (one logged line), not computed
    for minutes."""
    monkeypatch.setattr(plots, "CHART_BUDGET_S", 0.0)
    path = tmp_path / "stability_chart.png"
    with caplog.at_level(logging.INFO, logger="drakesync.analysis.plots"):
        drawn = plots.stability_chart(load_scenario(paper_yaml), {"models": {"paper": {}, "local": {}}}, path)
    assert drawn is False and not path.exists()
    assert "stability chart is not drawn" in caplog.text and "'paper' loop" in caplog.text
    assert "'local'" not in caplog.text            # the first model over budget ends the chart
