"""Monte Carlo at the speed of the engines (issue 26): the schedules of many
seeds drawn in one call, the exact engine's batched runs, each equal to the
single-point path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drakesync.exact import EXACT
from drakesync.exact.draws import draw_held
from drakesync.plan import prepare
from drakesync.scenario import load_scenario
from drakesync.simulate import simulate

GILBERT_ELLIOTT = {"communication.loss_model": "gilbert_elliott",
                   "communication.gilbert_elliott": {"good_to_bad": 0.1, "bad_to_good": 0.3,
                                                     "loss_good": 0.01, "loss_bad": 0.8}}
# Seeds at both ends of [0, 2^63) and between: the key's word 0.
SEEDS = [0, 1, 7, 123456789012345, 2**63 - 1]


@pytest.mark.parametrize("overrides", [
    {"communication.loss": 0.6, "communication.jitter": 20},
    {"communication.loss": 0.3},
    {"communication.jitter": 5},
    {**GILBERT_ELLIOTT, "communication.jitter": 3},
    # Two lossy links among six fixed ones: fixed columns hold k − S.
    {"communication.loss": [[0, 0.5, 0], [0, 0, 0], [0.2, 0, 0]]},
], ids=["loss-jitter", "loss", "jitter", "gilbert-elliott", "two-links"])
def test_batched_draw_is_each_seeds_schedule(paper_yaml, overrides):
    base = {**overrides, "simulation.duration": 3}
    held = draw_held(prepare(load_scenario(paper_yaml, overrides=base)), np.array(SEEDS))
    assert held.shape == (len(SEEDS), 301, 6)
    for row, seed in zip(held, SEEDS):
        alone = prepare(load_scenario(paper_yaml, overrides={**base, "communication.seed": seed}))
        np.testing.assert_array_equal(row, alone.held)
    assert not np.array_equal(held[0], held[1])


PHYSICS = ("final_tracking_error", "final_sync_error", "settling_time_s", "diverged_at_s", "sim_time_s")


@pytest.mark.parametrize("overrides, status", [
    ({"communication.loss": 0.6, "communication.jitter": 20}, "converged"),
    # τ = 1.5 s at Λ = 0.5 is past the margin: every seed diverges, each at its own time.
    ({"communication.loss": 0.5, "communication.jitter": 10, "communication.delay": 1.5,
      "gains.lambda": 0.5}, "diverged"),
    ({"communication.model": "local", "communication.loss": 0.3}, "bounded"),
], ids=["paper", "diverging", "local"])
def test_batched_runs_equal_the_single_point_path(paper_yaml, overrides, status):
    """The same seeds give the same metrics batched and alone (to 1e-12 rad)."""
    base = {**overrides, "simulation.engine": "exact"}
    seeds = [3, 11, 2**40 + 1]
    batched = EXACT.run_seeds(prepare(load_scenario(paper_yaml, overrides=base)), seeds)
    assert [m.status for m in batched] == [status] * 3
    for seed, metrics in zip(seeds, batched):
        alone = simulate(load_scenario(paper_yaml, overrides={**base, "communication.seed": seed})).metrics
        assert metrics.status == alone.status and metrics.engine == alone.engine == "exact"
        for key in PHYSICS:
            a, b = getattr(metrics, key), getattr(alone, key)
            assert (a is None and b is None) or math.isclose(a, b, rel_tol=0, abs_tol=1e-12), (key, a, b)
    values = [m.diverged_at_s if status == "diverged" else m.final_sync_error for m in batched]
    assert len(set(values)) > 1           # realisations, not one run three times


def test_run_seeds_needs_a_drawn_schedule(paper_yaml):
    plan = prepare(load_scenario(paper_yaml, overrides={"simulation.duration": 1}))
    assert not EXACT.batches(plan)
    with pytest.raises(ValueError, match="schedule drawn from the seed"):
        EXACT.run_seeds(plan, [1, 2])


def test_extra_ages_of_the_batch(paper_yaml):
    """The largest extra age of every batched schedule (what the sweep
    records for the certified share) is the analysis's for that seed."""
    from drakesync.analysis.varying import schedule_extra_periods
    from drakesync.exact.draws import extra_periods
    base = {"communication.loss": 0.5, "communication.jitter": 4, "simulation.duration": 3}
    plan = prepare(load_scenario(paper_yaml, overrides=base))
    late = extra_periods(draw_held(plan, np.array(SEEDS)), plan.network.table.steps)
    expected = [schedule_extra_periods(load_scenario(paper_yaml, overrides={**base, "communication.seed": s}))
                for s in SEEDS]
    assert late.tolist() == expected and len(set(expected)) > 1


def test_native_batch_equals_its_single_runs(paper_yaml):
    """Model error (mass scale 1.2) runs on the native engine: one compiled
    library, a Simulation per seed's schedule, the metrics of `simulate`."""
    pytest.importorskip("drakesync.native")
    from drakesync.errors import RunRefused
    from drakesync.native import NATIVE
    from drakesync.native.build import require_compiler
    try:
        require_compiler()
    except RunRefused as e:
        pytest.skip(str(e))
    base = {"communication.loss": 0.5, "communication.jitter": 5, "controller_model.mass_scale": 1.2,
            "simulation.engine": "native", "simulation.duration": 5}
    seeds = [4, 9]
    plan = prepare(load_scenario(paper_yaml, overrides=base))
    batched = NATIVE.run_held(plan, draw_held(plan, np.array(seeds)))
    for seed, metrics in zip(seeds, batched):
        alone = simulate(load_scenario(paper_yaml, overrides={**base, "communication.seed": seed})).metrics
        assert metrics.status == alone.status and metrics.engine == "native"
        for key in PHYSICS:
            a, b = getattr(metrics, key), getattr(alone, key)
            assert (a is None and b is None) or math.isclose(a, b, rel_tol=0, abs_tol=1e-12), (key, a, b)
    assert batched[0].final_sync_error != batched[1].final_sync_error


@pytest.mark.parametrize("extra", [[], ["controller_model.mass_scale=1.2"]], ids=["exact", "native"])
def test_a_chunk_of_seeds_runs_batched(paper_yaml, extra):
    """A worker's chunk of seeds runs in one batch (each outcome with its
    schedule's extra age) and gives each point's `run_point` metrics."""
    from drakesync.sweep import make_grid, parse_axes
    from drakesync.sweep.worker import Chunk, run_chunk, run_point
    points = make_grid(paper_yaml, parse_axes(["communication.seed=1:3:1", "communication.loss=0.5",
                                               "simulation.duration=3", *extra]))
    outcomes = run_chunk(Chunk(points=tuple(points), keep_arrays=False, seeds=True))
    assert all(isinstance(o["extra_periods"], int) for o in outcomes)
    for point, outcome in zip(points, outcomes):
        alone = run_point(point)["metrics"]
        assert outcome["metrics"].engine == alone.engine == ("native" if extra else "exact")
        assert (outcome["metrics"].status, outcome["metrics"].final_sync_error) \
            == (alone.status, alone.final_sync_error)
