"""The benchmark's short mode (N = 3 and 10, 2 s) and its oracles, so that
neither can rot."""

import json
import sys

import numpy as np
import pytest
from paths import BENCHMARKS

sys.path.insert(0, str(BENCHMARKS))

import bench  # noqa: E402
import oracles  # noqa: E402

from drakesync.random_networks import random_graph, random_network  # noqa: E402
from drakesync.scenario import load_scenario  # noqa: E402


@pytest.mark.slow
def test_short_benchmark_runs_every_engine_and_agrees(tmp_path, capsys):
    document = bench.main(["--short", "--out", str(tmp_path)])
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["results"] == json.loads(json.dumps(document["results"]))
    assert (tmp_path / "cost.png").stat().st_size > 0
    rows = {(r["n_robots"], r["engine"]): r for r in saved["results"]}
    assert set(rows) == {(n, e) for n in bench.SHORT_SIZES for e in bench.ENGINES}
    bounds = {"exact": 1e-9, "numpy-rk4": 1e-5, "numba-rk4": 1e-5,
              "diagram": 1e-6, "diagram-compiled": 1e-6,
              "native": 1e-7, "native-full": 1e-7, "native-rk4": 1e-5}
    for (_n, engine), row in rows.items():
        if engine == "diagram-compiled" and row["note"]:
            continue                      # not available: skipped with a note
        assert not row["note"], row
        assert row["max_dq_rad"] < bounds[engine], row
        assert row["s_per_sim_s"] > 0 and row["build_s"] >= 0
    assert rows[(3, "numba-rk4")]["ratio_to_numba"] == 1.0
    assert "| 10 | exact |" in capsys.readouterr().out


def test_oracles_agree_with_each_other_and_converge():
    problem = oracles.prepare(load_scenario(
        BENCHMARKS.parent / "diagrams" / "paper.yaml",
        overrides={"simulation.duration": 2.0, "communication.model": "local"}))
    oracles.compile_numba()
    _, q_numpy = oracles.run_numpy(problem)
    _, q_numba = oracles.run_numba(problem)
    _, q_fine = oracles.run_numba(problem, substeps=2)
    _, q_finer = oracles.run_numba(problem, substeps=4)
    np.testing.assert_allclose(q_numpy, q_numba, rtol=0, atol=1e-12)
    # Fourth order: halving the step divides the error by about 16.
    ratio = np.max(np.abs(q_numba - q_finer)) / np.max(np.abs(q_fine - q_finer))
    assert 12 < ratio < 20


def test_random_network_shape():
    rng = np.random.default_rng(0)
    for n_robots in (3, 10, 57):
        degree = np.zeros(n_robots, dtype=int)
        for i, j in random_graph(n_robots, rng):
            degree[i] += 1
            degree[j] += 1
        assert degree.min() >= 2 and degree.max() <= 4
    a, b = random_network(12, 5), random_network(12, 5)
    assert a.network.weights == b.network.weights and a.robots == b.robots
    assert a.n_robots == 12 and a.communication.delay == 0.5
