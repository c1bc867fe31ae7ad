"""A sweep's files, all written by the client, atomically, as each chunk of
points completes:

    DIR/runs/chunk-<time>-<id>.parquet   one table per completed chunk: a row
                                         per point (RECORD_SCHEMA: its name,
                                         digest, grid values, metrics or
                                         failure, its schedule's largest
                                         extra age)
    DIR/runs/<point>/failed.json         a point that raised or whose worker
                                         died (the reason and the traceback)
    DIR/runs/<point>/metrics.json        with keep_results only (the metrics,
    DIR/runs/<point>/result.npz          the scenario as run, the arrays)
    DIR/sweep.csv                        one row per recorded grid point
    DIR/.sweep.lock                      held while a sweep writes here

The chunk tables are Parquet (pyarrow): append-only (a new file per chunk,
never rewritten), columnar and typed, so 100 000 points are read back in
about a second, where a file per point took minutes.  A later table's row
for a point replaces an earlier one's (a failed point run again).

Resume: a point whose latest row holds the same scenario digest and a
result (and, where kept, result.npz) is complete and is not run again;
failed and missing points are, and only they (a chunk interrupted halfway
wrote no table: its points are missing).
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import io
import json
import os
import time
import uuid
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from drakesync.errors import UsageError
from drakesync.results import (
    Metrics,
    Result,
    RunStatus,
    as_written,
    atomic_write,
    atomic_write_text,
    write_result,
)
from drakesync.sweep.grid import Axis, Point

CSV_NAME = "sweep.csv"
RUNS_DIR = "runs"
LOCK_NAME = ".sweep.lock"
CHUNK_GLOB = "chunk-*.parquet"
METRIC_COLUMNS = ("status", "final_tracking_error", "final_sync_error", "settling_time_s",
                  "diverged_at_s", "wall_time_s")
# Instants on the log grid (k · log period): printed to 12 digits, 7.06 and not 7.0600000000000005.
INSTANT_COLUMNS = ("settling_time_s", "diverged_at_s")
MAX_ERROR_CHARS = 500       # of a failed point's reason in the CSV (all of it: failed.json)

_METRIC_TYPES = {"status": pa.string(), "final_tracking_error": pa.float64(),
                 "final_sync_error": pa.float64(), "converged": pa.bool_(),
                 "settling_time_s": pa.float64(), "diverged_at_s": pa.float64(),
                 "sim_time_s": pa.float64(), "engine": pa.string(), "wall_time_s": pa.float64(),
                 "build_time_s": pa.float64(), "output_time_s": pa.float64(),
                 "generate_time_s": pa.float64(), "compile_time_s": pa.float64(),
                 "tables_time_s": pa.float64(), "cache_hit": pa.bool_(), "integrator": pa.string()}
RECORD_SCHEMA = pa.schema([("point", pa.string()), ("digest", pa.string()), ("values", pa.string()),
                           *_METRIC_TYPES.items(), ("error", pa.string()), ("host", pa.string()),
                           ("pid", pa.int64()), ("extra_periods", pa.int64())])


def metrics_record(point: Point, metrics: Metrics, *, host: str, pid: int,
                   extra_periods: int | None = None) -> dict:
    """A completed point's row (and document: what sweep.csv, summary.csv
    and the pictures read); `extra_periods` the largest extra age of its
    drawn schedule where the worker knows it (batched runs)."""
    fields = {name: getattr(metrics, name) for name in _METRIC_TYPES}       # not asdict: 0.5 ms a point
    return {**_identity(point), **fields, "status": str(metrics.status), "error": None, "host": host,
            "pid": pid, "extra_periods": extra_periods}


def failure_record(point: Point, error: str) -> dict:
    """A failed point's row: status `failed` and the reason (one line)."""
    return {**_identity(point), "status": str(RunStatus.FAILED), "engine": point.scenario.simulation.engine,
            "error": error}


def _identity(point: Point) -> dict:
    return {"point": point.name, "digest": point.digest,
            "values": json.dumps(point.values, default=str)}


def write_chunk(runs: Path, records: list[dict]) -> Path:
    """One completed chunk's table, DIR/runs/chunk-<time>-<id>.parquet
    (names sort in the order written)."""
    table = pa.Table.from_pylist([{k: r.get(k) for k in RECORD_SCHEMA.names} for r in records],
                                 schema=RECORD_SCHEMA)
    path = runs / f"chunk-{time.time_ns():020d}-{uuid.uuid4().hex[:8]}.parquet"
    atomic_write(path, lambda tmp: pq.write_table(table, tmp))
    return path


def read_records(runs: Path) -> dict[str, dict]:
    """The latest row of every point recorded in DIR/runs (by point name);
    a table that cannot be read (cut short by a crash) is skipped."""
    latest = {}
    for path in sorted(runs.glob(CHUNK_GLOB)):
        try:
            rows = pq.read_table(path).to_pylist()     # a table of an older schema reads too
        except (OSError, pa.ArrowException):
            continue
        latest.update((row["point"], row) for row in rows)
    return latest


def completed(points: list[Point], runs: Path, *, keep_results: bool) -> dict[int, dict]:
    """The records of the points already complete (resume), by point index:
    same digest, a result (not failed), result.npz where kept."""
    records = read_records(runs)
    docs = {}
    for point in points:
        row = records.get(point.name)
        if row is None or row["digest"] != point.digest or row["status"] == RunStatus.FAILED:
            continue
        if keep_results and not (runs / point.name / "result.npz").is_file():
            continue
        docs[point.index] = row
    return docs


def keep_result(run_dir: Path, result: Result, *, sweep: dict) -> None:
    """A kept point's metrics.json and result.npz (`--keep-results`)."""
    (run_dir / "failed.json").unlink(missing_ok=True)
    write_result(result, run_dir, arrays=True, sweep=sweep)


def record_failure(run_dir: Path, point: Point, error: str, detail: str = "") -> dict:
    """Writes a failed point's failed.json (reason `error` in one line, the
    traceback or other `detail`); returns its record."""
    for name in ("metrics.json", "result.npz"):
        (run_dir / name).unlink(missing_ok=True)
    doc = {"status": str(RunStatus.FAILED), "error": error, "engine": point.scenario.simulation.engine,
           "sweep": {"point": point.name, "values": point.values, "digest": point.digest},
           "detail": detail}
    atomic_write_text(run_dir / "failed.json", json.dumps(doc, indent=2, default=str) + "\n")
    return failure_record(point, error)


@contextlib.contextmanager
def sweep_lock(out_dir: Path):
    """Holds DIR/.sweep.lock while the block runs: a second sweep into the
    same folder is refused (UsageError) rather than mixing its files."""
    out_dir.mkdir(parents=True, exist_ok=True)
    with open(out_dir / LOCK_NAME, "a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "another process"
            raise UsageError(f"{out_dir}: another sweep is writing there ({holder}); wait for it to"
                             " finish or give another --out") from None
        f.truncate(0)
        f.write(f"pid {os.getpid()}\n")
        f.flush()
        try:
            yield
        finally:
            f.truncate(0)


def csv_row(point: Point, doc: dict, axes: list[Axis]) -> dict:
    """A point's sweep.csv row from its record: the grid values as the user
    gave them, the metrics, the error."""
    row = {"point": point.name}
    for axis in axes:
        row[axis.path] = axis.spell(point.values[axis.path])
    row["engine"] = doc.get("engine") or point.scenario.simulation.engine
    for column in METRIC_COLUMNS:
        row[column] = cell_text(doc.get(column), instant=column in INSTANT_COLUMNS)
    error = doc.get("error") or ""
    row["error"] = error if len(error) <= MAX_ERROR_CHARS \
        else error[:MAX_ERROR_CHARS - 3] + "..."
    return row


def cell_text(value, *, instant: bool = False) -> str:
    """A CSV cell: floats at full precision (an `instant`, a time on the log
    grid, as a user writes it: 7.06, not 7.0600000000000005), empty for
    None."""
    if value is None:
        return ""
    if not isinstance(value, float):
        return str(value)
    return repr(as_written(value) if instant else value)


def csv_columns(axes: list[Axis]) -> list[str]:
    return ["point", *(a.path for a in axes), "engine", *METRIC_COLUMNS, "error"]


def write_csv(path: Path, rows: list[dict], axes: list[Axis]) -> None:
    """sweep.csv."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=csv_columns(axes), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, buffer.getvalue())


def read_csv(path: str | Path) -> list[dict]:
    """sweep.csv rows as dicts of text."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))
