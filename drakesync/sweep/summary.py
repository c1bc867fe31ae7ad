"""Monte Carlo statistics of a sweep over `communication.seed`.

A sweep whose keys include `communication.seed` runs every realisation of
the lossy, jittery network once per value of the other keys.  `summarize`
groups the points by the values of the other keys (every other axis, one
group when there is none) and counts, per group:

    runs                    seeds with a result (converged, bounded or diverged)
    converged, diverged     how many of those
    failed                  seeds whose run raised or whose worker died (not in runs)
    fraction_converged      converged / runs, with its 95 % Wilson score interval
                            [fraction_low, fraction_high]
    median_settling_time_s  nearest-rank percentiles (s) of the settling time, a
    p90_settling_time_s     run that never settles counting as +inf (written `inf`)
    worst_final_sync_error  the largest final synchronisation error (rad)

`write_summary` writes them as DIR/summary.csv, one row per group.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from pathlib import Path
from typing import Any

from drakesync.errors import UsageError
from drakesync.results import RunStatus, atomic_write_text
from drakesync.sweep.grid import SEED, Axis, Point, value_key
from drakesync.sweep.store import cell_text

SUMMARY_NAME = "summary.csv"
Z95 = 1.959963984540054         # the two-sided 95 % quantile of the normal distribution
RESULT_STATUSES = (RunStatus.CONVERGED, RunStatus.BOUNDED, RunStatus.DIVERGED)
COLUMNS = ("runs", "converged", "diverged", "failed", "fraction_converged", "fraction_low",
           "fraction_high", "median_settling_time_s", "p90_settling_time_s",
           "worst_final_sync_error")
INSTANT_COLUMNS = ("median_settling_time_s", "p90_settling_time_s")


def wilson_interval(*, successes: int, trials: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval (low, high) of a binomial proportion:
    `successes` of `trials` (trials ≥ 1), `z` the normal quantile (1.96:
    95 %).  Unlike p ± z·√(p(1−p)/n) it stays inside [0, 1] and is not empty
    at 0 or `trials` successes."""
    if trials < 1 or not 0 <= successes <= trials:
        raise UsageError(f"wilson_interval: {successes} successes of {trials} trials"
                         " (needs 0 ≤ successes ≤ trials, trials ≥ 1)")
    p, n, z2 = successes / trials, trials, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    # Exact at the ends (0 and 1 successes out of n), not 1e-17 away.
    return (0.0 if successes == 0 else centre - half, 1.0 if successes == trials else centre + half)


def nearest_rank(values: list[float], *, fraction: float) -> float:
    """The nearest-rank percentile: the smallest of `values` that at least
    `fraction` (0 < fraction ≤ 1) of them do not exceed (+inf allowed)."""
    if not values or not 0 < fraction <= 1:
        raise UsageError(f"nearest_rank: {len(values)} values, fraction {fraction}"
                         " (needs values and 0 < fraction ≤ 1)")
    ordered = sorted(values)
    return ordered[max(math.ceil(fraction * len(ordered) - 1e-9), 1) - 1]


@dataclasses.dataclass(frozen=True)
class GroupStats:
    """The Monte Carlo statistics of one value of the other keys (`values`:
    path -> value, every axis but the seed).  Fractions and percentiles are
    None where the group has no run."""

    values: dict[str, Any]
    runs: int
    converged: int
    diverged: int
    failed: int
    fraction_converged: float | None
    fraction_low: float | None
    fraction_high: float | None
    median_settling_time_s: float | None
    p90_settling_time_s: float | None
    worst_final_sync_error: float | None


def is_monte_carlo(axes: list[Axis]) -> bool:
    """Whether a sweep over `axes` is a Monte Carlo sweep (sweeps the seed)."""
    return any(a.path == SEED for a in axes)


def other_axes(axes: list[Axis]) -> list[Axis]:
    """The axes a summary groups by: all but the seed's."""
    return [a for a in axes if a.path != SEED]


def _number(value) -> float:
    """A metric (None: never reached) as a float, +inf for None."""
    return math.inf if value is None else float(value)


def group_stats(values: dict[str, Any], docs: list[dict]) -> GroupStats:
    """The statistics of one group from its points' metrics documents
    (`docs`: one per seed that was recorded, results and failures)."""
    results = [d for d in docs if d.get("status") in RESULT_STATUSES]
    statuses = [d["status"] for d in results]
    runs, converged = len(results), statuses.count(RunStatus.CONVERGED)
    empty = dict(fraction_converged=None, fraction_low=None, fraction_high=None,
                 median_settling_time_s=None, p90_settling_time_s=None,
                 worst_final_sync_error=None)
    if runs:
        settling = [_number(d.get("settling_time_s")) for d in results]
        low, high = wilson_interval(successes=converged, trials=runs)
        empty = dict(fraction_converged=converged / runs, fraction_low=low, fraction_high=high,
                     median_settling_time_s=nearest_rank(settling, fraction=0.5),
                     p90_settling_time_s=nearest_rank(settling, fraction=0.9),
                     worst_final_sync_error=max(_number(d.get("final_sync_error"))
                                                for d in results))
    return GroupStats(values=values, runs=runs, converged=converged,
                      diverged=statuses.count(RunStatus.DIVERGED),
                      failed=sum(d.get("status") == RunStatus.FAILED for d in docs), **empty)


def summarize(points: list[Point], docs: dict[int, dict], axes: list[Axis]) -> list[GroupStats]:
    """One `GroupStats` per value of the other keys, in grid order, from the
    points' metrics documents `docs` (by point index; points not recorded
    yet are left out of every count)."""
    others = other_axes(axes)
    groups: dict[str, tuple[dict, list[dict]]] = {}
    for point in points:
        values = {a.path: point.values[a.path] for a in others}
        key = value_key(values)
        groups.setdefault(key, (values, []))
        if point.index in docs:
            groups[key][1].append(docs[point.index])
    return [group_stats(values, found) for values, found in groups.values()]


def write_summary(path: Path, groups: list[GroupStats], axes: list[Axis]) -> None:
    """DIR/summary.csv: the other keys' values and `COLUMNS`, one row per
    group (numbers at full precision; empty where a group has no run)."""
    others = other_axes(axes)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow([*(axis.path for axis in others), *COLUMNS])
    for group in groups:
        writer.writerow([*(axis.spell(group.values[axis.path]) for axis in others),
                         *(cell_text(getattr(group, column), instant=column in INSTANT_COLUMNS)
                           for column in COLUMNS)])
    atomic_write_text(path, buffer.getvalue())
