"""The exact sampled-data engine against the full Diagram, and its refusals.

Reference runs are the Diagram with a fixed-step fifth-order Runge-Kutta at
the communication period (≈2e-8 rad from the exact solution on the paper
scenario), kept to a few simulated seconds so the file runs in well under a
minute.
"""

import json

import numpy as np
import pytest
from paths import PAPER

from drakesync.exact import EXACT
from drakesync.random_networks import random_network
from drakesync.results import write_result
from drakesync.scenario import ScenarioError, load_scenario, with_overrides
from drakesync.simulate import simulate

AGREEMENT_RAD = 1e-6            # the bound on |Δq|
REFERENCE = {
    "simulation.integrator.scheme": "runge_kutta5",
    "simulation.integrator.error_control": False,
    "simulation.integrator.max_step": 0.01,
}


def _paper(**overrides):
    return load_scenario(PAPER, overrides={"simulation.duration": 3.0, **overrides})


def _assert_agrees(scenario):
    exact = EXACT.run(scenario)
    diagram = simulate(with_overrides(scenario, REFERENCE))
    np.testing.assert_array_equal(exact.t, diagram.t)
    assert np.max(np.abs(exact.q - diagram.q)) < AGREEMENT_RAD
    assert np.max(np.abs(exact.v - diagram.v)) < 10 * AGREEMENT_RAD
    assert np.max(np.abs(exact.e2 - diagram.e2)) < AGREEMENT_RAD
    assert np.max(np.abs(exact.tau - diagram.tau)) < 1e-4
    np.testing.assert_allclose(exact.q_d, diagram.q_d, atol=1e-12)
    assert exact.status == diagram.status
    return exact


@pytest.mark.parametrize("model", ["paper", "local"])
def test_paper_scenario_agrees_with_diagram(model):
    exact = _assert_agrees(_paper(**{"communication.model": model}))
    assert exact.metrics.engine == "exact"
    assert exact.metrics.wall_time_s > 0 and exact.metrics.build_time_s > 0


def test_random_network_with_per_link_delays_agrees_with_diagram():
    scenario = random_network(10, 3, delay=0.2, per_link_delays=True, duration=2.0)
    steps = np.asarray(scenario.communication.link_delays)[np.asarray(scenario.network.weights) > 0]
    assert 0 in steps and len(set(steps)) > 3      # mixed, zero-step links included
    _assert_agrees(scenario)


def test_direct_wiring_agrees_with_diagram():
    _assert_agrees(_paper(**{"communication.delay": 0.0}))


def test_coarser_logging_is_a_subsample():
    fine = EXACT.run(_paper())
    coarse = EXACT.run(_paper(**{"simulation.log_period": 0.05}))
    np.testing.assert_allclose(coarse.t, fine.t[::5], atol=1e-12)
    np.testing.assert_array_equal(coarse.q, fine.q[::5])
    np.testing.assert_array_equal(coarse.tau, fine.tau[::5])


def test_synchronised_start_stays_on_the_trajectory():
    # Every robot on q_d(0) with q̇_d(0): every error is zero and stays zero.
    scenario = with_overrides(_paper(), {
        "robots": [{"name": f"robot{i + 1}", "q0": [0.0, 0.0], "v0": [1.0, 1.0]}
                    for i in range(3)]})
    result = EXACT.run(scenario)
    assert np.max(np.abs(result.q - result.q_d[:, None, :])) < 1e-12


def test_divergence_stops_the_run():
    scenario = _paper(**{"network.weights": [[0, 8, 5], [8, 0, 2], [5, 2, 0]],
                         "communication.delay": 1.0, "simulation.duration": 60.0})
    result = EXACT.run(scenario)
    assert result.status == "diverged"
    assert result.metrics.diverged_at_s < 60.0
    assert np.max(np.abs(result.q[-1])) > 1e3 and np.all(np.abs(result.q[:-1]) <= 1e3)


@pytest.mark.parametrize("overrides, words", [
    ({"controller_model.mass_scale": 0.9}, "mass_scale"),
    ({"simulation.log_period": 0.015}, "log_period"),
])
def test_refused_where_not_exact(overrides, words):
    scenario = _paper(**overrides, **{"simulation.engine": "exact"})
    with pytest.raises(ScenarioError, match=words) as error:
        EXACT.require(scenario)
    assert "\n" not in str(error.value)
    assert str(error.value).startswith(f"{PAPER}: ")          # names the scenario file
    with pytest.raises(ScenarioError, match=words):
        simulate(scenario)


def test_engine_exact_through_simulate_writes_the_same_files(tmp_path):
    result = simulate(_paper(**{"simulation.engine": "exact"}))
    write_result(result, tmp_path)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["engine"] == "exact"
    assert {"wall_time_s", "build_time_s", "status"} <= set(metrics)
    with np.load(tmp_path / "result.npz") as arrays:
        assert arrays["q"].shape == result.q.shape == (301, 3, 2)


def test_a_run_in_chunks_is_the_same_run(monkeypatch):
    """The kernel runs in calls of CHUNK_PERIODS periods (signals are handled
    between two): 7-period chunks, a schedule and a log every 3 periods give
    the one-call run bit for bit."""
    from drakesync.exact import engine
    scenario = _paper(**{"simulation.duration": 2.0, "simulation.log_period": 0.03,
                         "communication.loss": 0.3, "communication.seed": 5})
    whole = EXACT.run(scenario)
    monkeypatch.setattr(engine, "CHUNK_PERIODS", 7)
    chunked = EXACT.run(scenario)
    for key in ("t", "q", "v", "e2", "tau"):
        np.testing.assert_array_equal(chunked.arrays[key], whole.arrays[key])
