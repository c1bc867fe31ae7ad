"""Monte Carlo summaries of sweeps over `communication.seed` (issue 16):
the statistics against a hand count, the Wilson interval against published
values, the fraction-converged pictures and one small sweep end to end.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from paths import PAPER

from drakesync.errors import UsageError
from drakesync.sweep import dask_client, make_grid, parse_axes, pictures, read_csv, run_sweep
from drakesync.sweep.summary import nearest_rank, summarize, wilson_interval, write_summary

PAPER_MARGIN_S = 2.41476        # the paper scenario's exact delay margin τ* (Λ = 2)


@pytest.mark.parametrize("successes, trials, low, high", [
    # Newcombe, Statistics in Medicine 17 (1998) 857-872, table I, method 3.
    (81, 263, 0.2553, 0.3662),
    (15, 148, 0.0624, 0.1605),
    (0, 20, 0.0, 0.1611),
    (1, 29, 0.0061, 0.1718),
    (5, 10, 0.2366, 0.7634),
    (10, 10, 0.7225, 1.0),
])
def test_wilson_interval_published_values(successes, trials, low, high):
    lo, hi = wilson_interval(successes=successes, trials=trials)
    assert (round(lo, 4), round(hi, 4)) == (low, high)


def test_wilson_interval_refuses_no_trials():
    with pytest.raises(UsageError, match="0 trials"):
        wilson_interval(successes=0, trials=0)
    with pytest.raises(UsageError, match="3 successes of 2"):
        wilson_interval(successes=3, trials=2)


def test_nearest_rank():
    values = [4.0, 1.0, 3.0, 2.0, math.inf, 5.0, 6.0, 7.0, 8.0, 9.0]
    assert nearest_rank(values, fraction=0.5) == 5.0      # the 5th of 10
    assert nearest_rank(values, fraction=0.9) == 9.0      # the 9th (0.9 · 10 is 9.000…02)
    assert nearest_rank(values, fraction=1.0) == math.inf
    assert nearest_rank([2.5], fraction=0.9) == 2.5
    with pytest.raises(UsageError):
        nearest_rank([], fraction=0.5)


def _doc(status, settling=None, sync=1e-6):
    return {"status": status, "settling_time_s": settling, "final_sync_error": sync}


def test_statistics_against_a_hand_count(tmp_path):
    """Five seeds at two losses, documents written by hand: loss 0.1 has four
    runs (3 converged settling at 5, 6, 7 s, one bounded that never
    settles) and a failed seed; loss 0.5 has three runs (1 converged, 1
    diverged, 1 bounded settling at 20 s), a failed seed and one not run."""
    axes = parse_axes(["communication.seed=1:5:1", "communication.loss=0.1,0.5",
                       "simulation.duration=2"])
    points = make_grid(PAPER, axes)
    by = {(p.values["communication.seed"], p.values["communication.loss"]): p.index
          for p in points}
    docs = {by[1, 0.1]: _doc("converged", 5.0, 2e-9), by[2, 0.1]: _doc("converged", 7.0, 3e-9),
            by[3, 0.1]: _doc("converged", 6.0, 1e-9), by[4, 0.1]: _doc("bounded", None, 0.02),
            by[5, 0.1]: {"status": "failed", "error": "RuntimeError: x"},
            by[1, 0.5]: _doc("converged", 9.0, 4e-4), by[2, 0.5]: _doc("diverged", None, math.inf),
            by[3, 0.5]: _doc("bounded", 20.0, 0.003),
            by[4, 0.5]: {"status": "failed", "error": "worker died"}}
    light, lossy = summarize(points, docs, axes)
    assert light.values == {"communication.loss": 0.1, "simulation.duration": 2}
    assert (light.runs, light.converged, light.diverged, light.failed) == (4, 3, 0, 1)
    assert light.fraction_converged == 0.75
    assert (light.fraction_low, light.fraction_high) == wilson_interval(successes=3, trials=4)
    # Settling times 5, 6, 7, inf: the 2nd (median) and the 4th (90th percentile).
    assert (light.median_settling_time_s, light.p90_settling_time_s) == (6.0, math.inf)
    assert light.worst_final_sync_error == 0.02
    assert (lossy.runs, lossy.converged, lossy.diverged, lossy.failed) == (3, 1, 1, 1)
    assert lossy.fraction_converged == pytest.approx(1 / 3, abs=1e-15)
    # 9, 20, inf: the 2nd and the 3rd.
    assert (lossy.median_settling_time_s, lossy.p90_settling_time_s) == (20.0, math.inf)
    assert lossy.worst_final_sync_error == math.inf

    write_summary(tmp_path / "summary.csv", [light, lossy], axes)
    rows = read_csv(tmp_path / "summary.csv")
    assert [r["communication.loss"] for r in rows] == ["0.1", "0.5"]
    assert "communication.seed" not in rows[0]
    assert rows[0]["runs"] == "4" and rows[0]["fraction_converged"] == "0.75"
    assert float(rows[0]["fraction_low"]) == pytest.approx(0.3006418, abs=1e-7)
    assert rows[1]["p90_settling_time_s"] == "inf" and rows[1]["worst_final_sync_error"] == "inf"


def test_group_without_runs_has_empty_fractions(tmp_path):
    axes = parse_axes(["communication.seed=1,2", "communication.loss=0.1"])
    (group,) = summarize(make_grid(PAPER, axes), {}, axes)
    assert (group.runs, group.failed, group.fraction_converged, group.median_settling_time_s) \
        == (0, 0, None, None)
    write_summary(tmp_path / "s.csv", [group], axes)
    (row,) = read_csv(tmp_path / "s.csv")
    assert row["runs"] == "0" and row["fraction_converged"] == "" and row["fraction_low"] == ""


def _capture(monkeypatch) -> list:
    figures = []
    monkeypatch.setattr(pictures, "save_figure", lambda fig, path: figures.append(fig) or path)
    return figures


def _fake_docs(points, converged) -> dict:
    """Documents whose status is converged where `converged(values)`."""
    return {p.index: _doc("converged" if converged(p.values) else "bounded", 5.0)
            for p in points}


def test_fraction_line_over_jitter_draws_the_constant_delay_line(tmp_path, monkeypatch):
    """τ = 2 s, h = 0.01 s: the longest delay τ + J·h reaches τ* = 2.415 s at
    J = 41.5 periods."""
    figures = _capture(monkeypatch)
    axes = parse_axes(["communication.seed=1:4:1", "communication.jitter=0,20,40,60",
                       "communication.delay=2"])
    points = make_grid(PAPER, axes)
    docs = _fake_docs(points, lambda v: v["communication.seed"] <= 4 - v["communication.jitter"] / 20)
    groups = summarize(points, docs, axes)
    assert [g.fraction_converged for g in groups] == [1.0, 0.75, 0.5, 0.25]
    (path,) = pictures.plot_monte_carlo(points, groups, axes, tmp_path, certificate=False)
    assert path.name == "fraction_converged.png"
    (fig,) = figures
    ax = fig.axes[0]
    (vline,) = [line for line in ax.lines if line.get_linestyle() == "--"]
    assert vline.get_xdata()[0] == pytest.approx((PAPER_MARGIN_S - 2.0) / 0.01, abs=0.01)
    assert "not a certificate" in vline.get_label()
    assert list(ax.lines[0].get_ydata()) == [1.0, 0.75, 0.5, 0.25]


def test_fraction_heatmap_over_delay_and_loss(tmp_path, monkeypatch):
    figures = _capture(monkeypatch)
    axes = parse_axes(["communication.delay=0.5,1.5,2.5", "communication.loss=0,0.5",
                       "communication.seed=1,2"])
    points = make_grid(PAPER, axes)
    docs = _fake_docs(points, lambda v: v["communication.delay"] < 2
                      and (v["communication.loss"] == 0 or v["communication.seed"] == 1))
    (path,) = pictures.plot_monte_carlo(points, summarize(points, docs, axes), axes, tmp_path,
                                           certificate=False)
    assert path.name == "fraction_converged_heatmap.png"
    (fig,) = figures
    ax = fig.axes[0]
    cells = np.ma.filled(ax.collections[0].get_array(), np.nan).reshape(2, 3)
    assert cells.tolist() == [[1.0, 1.0, 0.0], [0.5, 0.5, 0.0]]    # rows: loss 0, 0.5
    (curve,) = ax.lines
    assert curve.get_xdata() == pytest.approx([PAPER_MARGIN_S] * 2, abs=1e-5)
    assert list(curve.get_ydata()) == [0.0, 0.5]


def test_monte_carlo_sweep_end_to_end(tmp_path):
    """Four seeds at losses 0 and 0.9 over 3 s on the exact engine (one
    local worker): summary.csv counts what sweep.csv says.  At loss 0 every
    seed is the same run (nothing random): one run, with a warning, not
    four identical ones counted as four realisations."""
    axes = parse_axes(["communication.seed=1:4:1", "communication.loss=0,0.9",
                       "simulation.duration=3"])
    with dask_client(n_workers=1, dashboard=False) as client, \
            pytest.warns(UserWarning, match=r"communication.seed: 4 seeds give one run at"
                                            r" communication.loss=0: no link .*running seed 1 only"):
        summary = run_sweep(PAPER, axes, tmp_path / "mc", client=client, margin=False,
                            progress=False)
    rows = read_csv(summary.csv_path)
    assert len(rows) == 5 and {r["engine"] for r in rows} == {"exact"}
    assert [r["communication.seed"] for r in rows if r["communication.loss"] == "0"] == ["1"]
    assert summary.summary_path == tmp_path / "mc" / "summary.csv"
    table = read_csv(summary.summary_path)
    assert [r["communication.loss"] for r in table] == ["0", "0.9"]
    assert [int(r["runs"]) for r in table] == [1, 4]
    for line in table:
        seeds = [r for r in rows if r["communication.loss"] == line["communication.loss"]]
        converged = sum(r["status"] == "converged" for r in seeds)
        assert int(line["converged"]) == converged
        assert float(line["worst_final_sync_error"]) == max(float(r["final_sync_error"])
                                                            for r in seeds)
    lossless = [r for r in rows if r["communication.loss"] == "0"][0]
    assert table[0]["median_settling_time_s"] == (lossless["settling_time_s"] or "inf")
    lossy = {r["final_sync_error"] for r in rows if r["communication.loss"] == "0.9"}
    assert len(lossy) == 4                     # four realisations
    assert [p.name for p in summary.pictures] == ["fraction_converged.png"]
    assert summary.pictures[0].stat().st_size > 0


def test_certified_share_of_seeds(tmp_path):
    """With the largest certified extra age E already in
    DIR/certificates.json, the share per point is the share of its seeds
    whose drawn schedules never hold a message more than E periods late."""
    from drakesync.analysis.margins import age_scenario
    from drakesync.analysis.varying import schedule_extra_periods
    from drakesync.sweep.grid import scenario_digest
    axes = parse_axes(["communication.seed=1:6:1", "communication.loss=0,0.5",
                       "simulation.duration=2"])
    points = make_grid(PAPER, axes)
    late = sorted(schedule_extra_periods(p.scenario) for p in points
                  if p.values["communication.loss"] == 0.5)
    assert len(late) == 6 and late[0] >= 1 and late[0] < late[-1]
    extra = late[2]                  # at least 3 of the 6 seeds within, not all
    digest = scenario_digest(age_scenario(points[0].scenario))
    (tmp_path / pictures.CERTIFICATES_NAME).write_text(json.dumps({digest: extra}))
    lossless, lossy = pictures.certified_shares(points, summarize(points, {}, axes), tmp_path)
    assert lossless == (extra, 1.0)
    assert lossy == (extra, sum(x <= extra for x in late) / 6)
    assert 0.5 <= lossy[1] < 1


def test_sweep_command_names_the_summary(tmp_path, capsys):
    """`drakesync sweep` over seeds says where summary.csv is."""
    from drakesync.cli import main
    out = tmp_path / "mc"
    assert main(["sweep", str(PAPER), "--set", "communication.seed=1:2:1",
                 "--set", "communication.loss=0.5", "--set", "simulation.duration=2",
                 "--workers", "1", "--no-plots", "--out", str(out)]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.endswith(f"wrote {out / 'sweep.csv'} and {out / 'summary.csv'}")
    assert len(read_csv(out / "summary.csv")) == 1
