"""The Monte Carlo benchmark's quick mode (benchmarks/bench_monte_carlo.py),
so that it cannot rot."""

import json
import sys

import pytest
from paths import BENCHMARKS

sys.path.insert(0, str(BENCHMARKS))

import bench_monte_carlo  # noqa: E402


@pytest.mark.slow
def test_quick_benchmark_measures_every_row(tmp_path, capsys):
    rows = bench_monte_carlo.main(["--quick", "--out", str(tmp_path)])
    assert json.loads((tmp_path / "monte_carlo.json").read_text()) == json.loads(json.dumps(rows))
    for key in ("single_point_runs_per_s", "batched_runs_per_s", "parallel_batched_runs_per_s"):
        assert rows[key] > 0
    sweep = rows["sweep"]
    assert (sweep["n1"], sweep["n2"]) == (20, 60) and sweep["t2_s"] > 0
    out = capsys.readouterr().out
    assert "| sweep marginal, 2 workers (20 → 60 seeds:" in out and "load average" in out
