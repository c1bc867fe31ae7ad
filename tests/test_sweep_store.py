"""Sweeps made for many points (issues 23, 26): seed values that stay
integers, repeated grid points refused, a seed grid validated once, seed
sweeps that are not Monte Carlo, values printed as given, the chunk tables,
resume per point, --keep-results, one sweep per folder."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from drakesync import cli
from drakesync.errors import ScenarioError, UsageError
from drakesync.plan import prepare
from drakesync.scenario import load_scenario
from drakesync.sweep import dask_client, grid, make_grid, parse_axes, read_csv, run_sweep
from drakesync.sweep.store import csv_row, read_records, sweep_lock
from drakesync.sweep.summary import summarize, write_summary

LOSSY = "communication.loss=0.5"


@pytest.fixture(scope="module")
def client():
    with dask_client(n_workers=1, dashboard=False) as c:
        yield c


def _seeds(paper_yaml, item: str) -> list[int]:
    points = make_grid(paper_yaml, parse_axes([item, LOSSY]))
    assert len({p.name for p in points}) == len({p.digest for p in points}) == len(points)
    return [p.scenario.communication.seed for p in points]


def test_seed_values_stay_integers(paper_yaml):
    """The issue's collisions: range values were rounded to 12 digits and
    values went through float (2^53 + 1 became 2^53, seeds near 2^63 fell
    on one double outside the range)."""
    assert _seeds(paper_yaml, "communication.seed=1000000000000:1000000000004:1") \
        == [1000000000000 + k for k in range(5)]
    assert _seeds(paper_yaml, "communication.seed=9007199254740993,9007199254740992") \
        == [9007199254740993, 9007199254740992]
    assert _seeds(paper_yaml, "communication.seed=9223372036854775000:9223372036854775807:400") \
        == [9223372036854775000, 9223372036854775400, 9223372036854775800]
    axes = parse_axes(["communication.seed=9007199254740993,9007199254740992", LOSSY])
    point = make_grid(paper_yaml, axes)[0]
    assert csv_row(point, {"status": "converged"}, axes)["communication.seed"] == "9007199254740993"


@pytest.mark.parametrize("item, shown", [
    ("communication.seed=1,1,2", "the value 1 is given twice;"),
    ("communication.seed=1,1.0", "the value 1.0 is given twice (as 1);"),
    ("communication.delay=0.5,0.50", "the value 0.50 is given twice (as 0.5);"),
])
def test_repeated_grid_points_are_refused(paper_yaml, tmp_path, capsys, item, shown):
    with pytest.raises(UsageError, match="every grid point must differ"):
        parse_axes([item])
    out = tmp_path / "s"
    assert cli.main(["sweep", str(paper_yaml), "--set", item, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and shown in err and not out.exists()


@pytest.mark.slow
def test_seed_grid_is_validated_once(paper_yaml, monkeypatch):
    """`--set communication.seed=1:100000:1` (the documented maximum): the
    scenario is validated once, each seed as a value (it took ~20 ms a
    point, 35 minutes before anything started)."""
    calls = []
    real = grid.scenario_from_dict
    monkeypatch.setattr(grid, "scenario_from_dict", lambda *a, **k: calls.append(1) or real(*a, **k))
    points = make_grid(paper_yaml, parse_axes(["communication.seed=1:100000:1", LOSSY]))
    assert len(points) == 100_000 and len(calls) == 1
    assert points[-1].scenario.communication.seed == 100_000
    assert points[-1].scenario.communication.loss == [[0.5]]
    calls.clear()
    make_grid(paper_yaml, parse_axes(["communication.seed=1:50:1", "communication.loss=0.1,0.5"]))
    assert len(calls) == 2                      # once per value of the other keys


@pytest.mark.parametrize("seed", ["-1", "1.5", "9223372036854775808"])
def test_bad_seed_values_name_the_point(paper_yaml, seed):
    with pytest.raises(ScenarioError, match=rf"grid point communication.seed={seed}, communication.loss=0.5:"
                                            r" .*communication.seed: must be a whole number in \[0, 2\^63\)"):
        make_grid(paper_yaml, parse_axes([f"communication.seed=3,{seed}", LOSSY]))


def test_replayed_schedule_runs_one_seed(paper_yaml, tmp_path):
    """Seeds over a replayed `communication.schedule` are one run, not N
    identical runs summarised as N realisations."""
    plan = prepare(load_scenario(paper_yaml, overrides={"communication.loss": 0.3}))
    plan.schedule.save(tmp_path / "schedule.npz")
    text = paper_yaml.read_text().replace("  model: paper\n", "  model: paper\n  schedule: schedule.npz\n")
    (tmp_path / "replay.yaml").write_text(text)
    axes = parse_axes(["communication.seed=1:5:1", "gains.lambda=1,2"])
    with pytest.warns(UserWarning, match=r"5 seeds give one run at gains.lambda=1: communication.schedule"
                                         r" replays schedule.npz; running seed 1 only"):
        points = make_grid(tmp_path / "replay.yaml", axes)
    assert [(p.values["communication.seed"], p.values["gains.lambda"]) for p in points] == [(1, 1), (1, 2)]


def test_values_print_as_given(paper_yaml, tmp_path):
    """Float noise (7.0600000000000005) stays out of sweep.csv and
    summary.csv: grid values as the user typed them, instants on the log
    grid to 12 digits; errors at full precision."""
    axes = parse_axes(["communication.delay=0.50,1e-2", "communication.seed=1,2", LOSSY])
    points = make_grid(paper_yaml, axes)
    settling = 706 * 0.01
    assert repr(settling) == "7.0600000000000005"
    docs = {p.index: {"status": "converged", "settling_time_s": settling, "final_sync_error": 0.1 + 0.2}
            for p in points}
    row = csv_row(points[0], docs[0], axes)
    assert (row["communication.delay"], row["communication.loss"]) == ("0.50", "0.5")
    assert row["settling_time_s"] == "7.06" and row["final_sync_error"] == "0.30000000000000004"
    write_summary(tmp_path / "summary.csv", summarize(points, docs, axes), axes)
    table = read_csv(tmp_path / "summary.csv")
    assert [r["communication.delay"] for r in table] == ["0.50", "1e-2"]
    assert table[0]["median_settling_time_s"] == "7.06"


def test_resume_per_point_and_kept_results(paper_yaml, tmp_path, client):
    """A sweep of 12 seeds into the folder of one of 6: only the 6 new seeds
    run (in other chunks than before), the first 6 keep their rows.  With
    --keep-results a point whose result.npz is gone runs again, alone."""
    out = tmp_path / "mc"
    base = [LOSSY, "simulation.duration=2"]
    first = run_sweep(paper_yaml, parse_axes(["communication.seed=1:6:1", *base]), out, client=client,
                      plots=False, progress=False)
    assert (first.total, first.ran) == (6, 6)
    before = {r["point"]: r for r in read_csv(out / "sweep.csv")}
    tables = set(out.glob("runs/chunk-*.parquet"))
    second = run_sweep(paper_yaml, parse_axes(["communication.seed=1:12:1", *base]), out, client=client,
                       plots=False, progress=False)
    assert (second.total, second.skipped, second.ran) == (12, 6, 6)
    after = {r["point"]: r for r in read_csv(out / "sweep.csv")}
    assert all(after[name] == row for name, row in before.items())
    assert len(set(out.glob("runs/chunk-*.parquet")) - tables) >= 1
    assert len(read_records(out / "runs")) == 12

    kept = tmp_path / "kept"
    axes = parse_axes(["communication.seed=1:3:1", *base])
    run_sweep(paper_yaml, axes, kept, client=client, plots=False, progress=False, keep_results=True)
    npz = sorted(kept.glob("runs/*/result.npz"))
    assert len(npz) == 3 and all((p.parent / "metrics.json").is_file() for p in npz)
    assert np.load(npz[0])["q"].shape == (201, 3, 2)
    npz[1].unlink()
    again = run_sweep(paper_yaml, axes, kept, client=client, plots=False, progress=False, keep_results=True)
    assert (again.skipped, again.ran) == (2, 1) and npz[1].is_file()


def test_second_sweep_into_the_folder_is_refused(paper_yaml, tmp_path, capsys):
    out = tmp_path / "busy"
    with sweep_lock(out):
        with pytest.raises(UsageError, match=r"another sweep is writing there \(pid \d+\)"):
            run_sweep(paper_yaml, parse_axes(["communication.seed=1,2", LOSSY]), out, client=object())
        assert cli.main(["sweep", str(paper_yaml), "--set", "gains.lambda=1", "--out", str(out)]) == 2
        assert "another sweep is writing there" in capsys.readouterr().err
    assert not list(out.glob("runs/*"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with sweep_lock(out):              # free again once the first is done
            pass
