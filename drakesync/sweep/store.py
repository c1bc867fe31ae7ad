"""A sweep's files, all written by the client, atomically, as each point
completes:

    DIR/runs/<point>/metrics.json   a completed point (the metrics, the
                                    scenario as run, and a `sweep` section
                                    with the grid values and a digest)
    DIR/runs/<point>/result.npz     with keep_results only
    DIR/runs/<point>/failed.json    a point that raised or whose worker died
    DIR/sweep.csv                   one row per recorded grid point

Resume: a point whose metrics.json holds the same scenario digest (and
result.npz where kept) is complete and is not run again; failed and missing
points are.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from drakesync.results import Result, RunStatus, atomic_write_text, metrics_document, write_result
from drakesync.sweep.grid import Axis, Point, format_value

CSV_NAME = "sweep.csv"
RUNS_DIR = "runs"
METRIC_COLUMNS = ("status", "final_tracking_error", "final_sync_error", "settling_time_s",
                  "diverged_at_s", "wall_time_s")
MAX_ERROR_CHARS = 500       # of a failed point's reason in the CSV (all of it: failed.json)


def completed_metrics(run_dir: Path, point: Point, *, keep_results: bool) -> dict | None:
    """A point's metrics.json where it is complete for this scenario (same
    digest, result.npz present where kept), else None."""
    try:
        doc = json.loads((run_dir / "metrics.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("sweep", {}).get("digest") != point.digest:
        return None
    if keep_results and not (run_dir / "result.npz").is_file():
        return None
    return doc


def record_result(run_dir: Path, result: Result, *, sweep: dict, keep_results: bool) -> dict:
    """Writes a completed point's files (`sweep`: its metrics.json's sweep
    section); returns its metrics document."""
    (run_dir / "failed.json").unlink(missing_ok=True)
    if not keep_results:
        (run_dir / "result.npz").unlink(missing_ok=True)
    write_result(result, run_dir, arrays=keep_results, sweep=sweep)
    return json.loads(json.dumps(metrics_document(result, sweep=sweep)))


def record_failure(run_dir: Path, point: Point, error: str, detail: str = "") -> dict:
    """Writes a failed point's failed.json (reason `error` in one line, the
    traceback or other `detail`); returns its document."""
    for name in ("metrics.json", "result.npz"):
        (run_dir / name).unlink(missing_ok=True)
    doc = {"status": str(RunStatus.FAILED), "error": error, "engine": point.scenario.simulation.engine,
           "sweep": {"point": point.name, "values": point.values, "digest": point.digest},
           "detail": detail}
    atomic_write_text(run_dir / "failed.json", json.dumps(doc, indent=2, default=str) + "\n")
    return doc


def csv_row(point: Point, doc: dict, axes: list[Axis]) -> dict:
    """A point's sweep.csv row from its metrics or failure document."""
    row = {"point": point.name}
    for axis in axes:
        row[axis.path] = format_value(point.values[axis.path])
    row["engine"] = doc.get("engine", point.scenario.simulation.engine)
    for column in METRIC_COLUMNS:
        value = doc.get(column)
        row[column] = "" if value is None else value
    error = doc.get("error", "")
    row["error"] = error if len(error) <= MAX_ERROR_CHARS \
        else error[:MAX_ERROR_CHARS - 3] + "..."
    return row


def csv_columns(axes: list[Axis]) -> list[str]:
    return ["point", *(a.path for a in axes), "engine", *METRIC_COLUMNS, "error"]


def write_csv(path: Path, rows: list[dict], axes: list[Axis]) -> None:
    """sweep.csv, numbers at full precision."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=csv_columns(axes), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    atomic_write_text(path, buffer.getvalue())


def read_csv(path: str | Path) -> list[dict]:
    """sweep.csv rows as dicts of text."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))
