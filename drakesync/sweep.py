"""Parameter sweeps on Dask: `run_sweep(scenario_path, axes, out_dir, ...)`.

A sweep is the full grid of one or more axes (`--set PATH=VALUES`, any
scenario key path).  Every grid point is loaded and validated on the client
before anything is submitted, so a bad value stops the sweep with one line and
nothing started.  Points then run on Dask: a `LocalCluster` of worker
processes (one per core, one thread each) or an existing cluster (a scheduler
address).  Python LeafSystems are never freed in Drake 1.51, so runs go in
worker processes and a worker plugin restarts each worker process after
`restart_after` runs (graceful: Dask moves or recomputes nothing that was not
already fetched).

Engines: a point runs on the exact sampled-data engine (`drakesync.exact`)
where `check_exact_assumptions` accepts it, else on the Diagram; a point whose
scenario (file or `--set`) names `simulation.engine` runs on that engine.  The
CSV's `engine` column says which ran.

Files (all written by the client, atomically, as each point completes):

    DIR/runs/<point>/metrics.json   a completed point (the metrics, the
                                    scenario as run, and a `sweep` section
                                    with the grid values and a digest)
    DIR/runs/<point>/result.npz     with keep_results only
    DIR/runs/<point>/failed.json    a point that raised or whose worker died
    DIR/sweep.csv                   one row per grid point
    DIR/sync_error_heatmap.png      two swept axes; DIR/sync_error.png: one

Resume: a point whose metrics.json holds the same scenario digest (and
result.npz where kept) is complete and is not run again; failed and missing
points are.  A worker that dies mid-run has its point rescheduled by Dask up
to `distributed.scheduler.allowed-failures` times (1 on the local cluster;
an external scheduler uses its own setting, default 3), then the point is
recorded as `failed` with the reason.

Test hook: the environment variable DRAKESYNC_SWEEP_FAULT, read on the client
when a sweep starts and acted on by the worker function, holds `;`-separated
`ACTION:PATH=VALUE` entries; a point whose grid value at PATH equals VALUE
`raise`s a RuntimeError in its run, or `exit`s its worker process (as a
crash would).  It is for the tests only.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import io
import itertools
import json
import math
import os
import re
import socket
import sys
import traceback
import uuid
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from drakesync.results import atomic_write_text
from drakesync.scenario import ScenarioError, read_raw

CSV_NAME = "sweep.csv"
RUNS_DIR = "runs"
METRIC_COLUMNS = ("status", "final_tracking_error", "final_sync_error", "settling_time_s",
                  "diverged_at_s", "wall_time_s")
DEFAULT_RESTART_AFTER = 20
LOCAL_ALLOWED_FAILURES = 1      # a point whose worker dies runs at most twice
FAULT_ENV = "DRAKESYNC_SWEEP_FAULT"
KEY_PREFIX = "drakesync-point-"
RESTART_EVENT = "drakesync-restart"     # logged on the scheduler (client.get_events)
MAX_GRID = 100_000


class SweepError(ScenarioError):
    """A user mistake in a sweep's options (one line, exit 2)."""


# ---------------------------------------------------------------------------
# Axes and the grid


@dataclasses.dataclass(frozen=True)
class Axis:
    """One swept key path and its values (as YAML reads them)."""

    path: str
    values: tuple


def _split_top_level(text: str) -> list[str]:
    """Splits on commas outside brackets: `[[0,1],[1,0]],[[0,2],[2,0]]` is
    two values."""
    parts, depth, start = [], 0, 0
    for k, ch in enumerate(text):
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:k])
            start = k + 1
    parts.append(text[start:])
    return [p.strip() for p in parts]


def _yaml_value(text: str, where: str):
    from pydrake.common.yaml import yaml_load
    try:
        return yaml_load(data=f"value: {text}")["value"]
    except Exception:
        raise SweepError(f"{where}: cannot read value '{text}'") from None


_RANGE = re.compile(r"^\s*([^:\[\]{},]+):([^:\[\]{},]+):([^:\[\]{},]+)\s*$")


def _range_values(text: str, where: str) -> list[float]:
    """`start:stop:step`, stop included when it lies on the grid (to 1e-9
    steps); values rounded to 12 significant digits (0.1 + 0.2 is 0.3)."""
    start, stop, step = _RANGE.match(text).groups()
    try:
        start, stop, step = float(start), float(stop), float(step)
    except ValueError:
        raise SweepError(f"{where}: '{text}' is not start:stop:step with numbers") from None
    if not all(map(math.isfinite, (start, stop, step))):
        raise SweepError(f"{where}: '{text}' must be finite numbers")
    if step == 0 or (stop - start) / step < -1e-9:
        raise SweepError(f"{where}: the range {text} is empty"
                         " (start:stop:step, with step > 0 for stop > start)")
    count = int(math.floor((stop - start) / step + 1e-9)) + 1
    if count > MAX_GRID:
        raise SweepError(f"{where}: the range {text} has {count} values (at most {MAX_GRID})")
    return [float(f"{start + k * step:.12g}") for k in range(count)]


def parse_axis(item: str) -> Axis:
    """`PATH=V1,V2,...` or `PATH=start:stop:step` -> Axis (SweepError for a
    malformed item; paths and values are checked with the grid)."""
    path, sep, text = item.partition("=")
    path = path.strip()
    where = f"--set {item}"
    if not sep or not path:
        raise SweepError(f"{where}: expected PATH=VALUES, e.g. communication.delay=0,0.5,1"
                         " or communication.delay=0:2:0.1")
    if not text.strip():
        raise SweepError(f"{where}: no values after '='")
    if _RANGE.match(text):
        values = _range_values(text, where)
    else:
        pieces = _split_top_level(text)
        if any(not p for p in pieces):
            raise SweepError(f"{where}: an empty value in the list '{text}'")
        values = [_yaml_value(p, where) for p in pieces]
        if any(v is None for v in values):
            raise SweepError(f"{where}: an empty value in the list '{text}'")
    return Axis(path=path, values=tuple(values))


def parse_axes(items: Iterable[str]) -> list[Axis]:
    axes = [parse_axis(item) for item in items or []]
    if not axes:
        raise SweepError("sweep: give at least one --set PATH=VALUES")
    seen = set()
    for axis in axes:
        if axis.path in seen:
            raise SweepError(f"--set {axis.path}: given twice (put every value in one --set)")
        seen.add(axis.path)
    size = math.prod(len(a.values) for a in axes)
    if size > MAX_GRID:
        raise SweepError(f"sweep: the grid has {size} points (at most {MAX_GRID})")
    return axes


def _canonical(value):
    """Numbers as floats (1 and 1.0 are one grid value), lists recursively."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in value.items()}
    return str(value)


def format_value(value) -> str:
    """A grid value as the CSV and point names spell it."""
    value = _canonical(value)
    if isinstance(value, float):
        return str(int(value)) if value.is_integer() and abs(value) < 1e15 else repr(value)
    if isinstance(value, str):
        return value
    return json.dumps(value, separators=(",", ":"))


def point_name(values: dict[str, Any]) -> str:
    """A folder name: readable leaf=value parts and a hash of the values."""
    readable = "_".join(f"{p.rsplit('.', 1)[-1]}={format_value(v)}" for p, v in values.items())
    readable = re.sub(r"[^A-Za-z0-9.=+-]+", "_", readable).strip("_")[:80]
    digest = hashlib.sha1(json.dumps({p: _canonical(v) for p, v in values.items()},
                                     sort_keys=True).encode()).hexdigest()[:8]
    return f"{readable}-{digest}"


@dataclasses.dataclass
class Point:
    """One grid point: its values (path -> value), folder name, validated
    scenario (with the engine it will run on) and that scenario's digest."""

    index: int
    values: dict[str, Any]
    name: str
    scenario: Any
    digest: str

    def describe(self) -> str:
        return ", ".join(f"{p}={format_value(v)}" for p, v in self.values.items())


def _scenario_digest(scenario) -> str:
    from drakesync.scenario import scenario_to_dict
    data = {"scenario": scenario_to_dict(scenario), "base_dir": str(scenario.base_dir)}
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()


def _exact_module():
    """drakesync.exact, or None where it is not there (guarded import)."""
    try:
        from drakesync import exact
    except ImportError:
        return None
    return exact


def _choose_engine(scenario, *, explicit: bool, exact) -> str:
    """The engine a point runs on: the scenario's own where it names one,
    else exact where its assumptions hold, else the Diagram."""
    if explicit:
        if scenario.simulation.engine == "exact":
            if exact is None:
                raise ScenarioError("simulation.engine: exact is not available in this"
                                    " installation (drakesync.exact is missing)")
            exact.check_exact_assumptions(scenario)
        return scenario.simulation.engine
    if exact is None:
        return "diagram"
    trial = dataclasses.replace(
        scenario, simulation=dataclasses.replace(scenario.simulation, engine="exact"))
    try:
        exact.check_exact_assumptions(trial)
    except ScenarioError:
        return "diagram"
    except Exception:
        # Not a user mistake the check knows (e.g. a model file that does not
        # parse): let the run itself fail and record why.
        return "diagram"
    return "exact"


def make_grid(scenario_path: str | Path, axes: list[Axis], *,
              notes: list[str] | None = None) -> list[Point]:
    """Every grid point, loaded and validated (ScenarioError naming the first
    bad point).  `notes` collects one-line remarks (engine availability)."""
    from drakesync.scenario import apply_overrides, scenario_from_dict
    scenario_path = Path(scenario_path)
    raw = read_raw(scenario_path)            # read once; each point is a copy
    file_engine = isinstance(raw.get("simulation"), dict) and "engine" in raw["simulation"]
    exact = _exact_module()
    if exact is None and notes is not None:
        notes.append("the exact engine is not available (drakesync.exact missing):"
                     " every point runs on the Diagram")
    points = []
    for index, combo in enumerate(itertools.product(*(a.values for a in axes))):
        values = {a.path: v for a, v in zip(axes, combo)}
        where = ", ".join(f"{p}={format_value(v)}" for p, v in values.items())
        try:
            try:
                point_raw = apply_overrides(raw, values)
            except ScenarioError as e:
                raise ScenarioError(f"{scenario_path}: {e}") from None
            # As load_scenario does, from the data read once.
            scenario = scenario_from_dict(point_raw, origin=str(scenario_path),
                                          base_dir=scenario_path.parent.resolve())
            if not point_raw.get("name"):
                scenario.name = scenario_path.stem
            explicit = file_engine or "simulation.engine" in values
            scenario.simulation.engine = _choose_engine(scenario, explicit=explicit, exact=exact)
        except ScenarioError as e:
            raise SweepError(f"grid point {where}: {e}") from None
        points.append(Point(index=index, values=values, name=point_name(values),
                            scenario=scenario, digest=_scenario_digest(scenario)))
    return points


# ---------------------------------------------------------------------------
# The worker side


def _parse_faults(text: str | None) -> list[tuple[str, str, Any]]:
    faults = []
    for entry in (text or "").split(";"):
        entry = entry.strip()
        if not entry:
            continue
        action, _, rest = entry.partition(":")
        path, _, value = rest.partition("=")
        if action not in ("raise", "exit") or not path:
            raise SweepError(f"{FAULT_ENV}: cannot read '{entry}' (ACTION:PATH=VALUE,"
                             " ACTION raise or exit)")
        faults.append((action, path.strip(), _canonical(_yaml_value(value, FAULT_ENV))))
    return faults


def _inject_fault(task: dict) -> None:
    for action, path, value in task.get("faults", ()):
        if path in task["values"] and _canonical(task["values"][path]) == value:
            if action == "exit":
                os._exit(17)
            raise RuntimeError(f"injected fault ({FAULT_ENV}) at {path}={format_value(value)}")


def run_point(task: dict) -> dict:
    """Runs one grid point in a worker process.  Returns {"result": Result}
    (arrays dropped unless kept) or {"error": one line, "traceback": text}
    when the run raises; a run that diverges is a result, not an error."""
    try:
        _inject_fault(task)
        import numpy as np

        from drakesync.simulate import simulate
        result = simulate(task["scenario"])
        if not task["keep_arrays"]:
            empty = np.empty((0,))
            result = dataclasses.replace(result, t=empty, q=empty, v=empty, e2=empty,
                                         tau=empty, q_d=empty)
        result.metrics["sweep"] = {
            "point": task["name"], "values": task["values"], "digest": task["digest"],
            "host": socket.gethostname(), "pid": os.getpid()}
        return {"result": result}
    except Exception as e:
        message = " ".join(str(e).split()) or "(no message)"
        return {"error": f"{type(e).__name__}: {message}", "traceback": traceback.format_exc()}


try:
    from distributed.diagnostics.plugin import WorkerPlugin as _WorkerPluginBase
except ImportError:  # pragma: no cover - dask is a dependency
    _WorkerPluginBase = object


class RestartAfterRuns(_WorkerPluginBase):
    """Restarts a worker process (through its nanny) after `runs` grid
    points, once the last point's result has been fetched: Python
    LeafSystems are never freed in Drake 1.51.  The retirement is graceful:
    a point the worker had just started is rescheduled, not counted as a
    failure."""

    name = "drakesync-restart-after-runs"

    def __init__(self, runs: int):
        self.runs = runs

    def setup(self, worker):
        self._worker = worker
        self._done = 0
        self._closing = False

    def transition(self, key, start, finish, **kwargs):
        if not (isinstance(key, str) and key.startswith(KEY_PREFIX)) or self._closing:
            return
        if start == "executing" and finish in ("memory", "error"):
            self._done += 1
        elif start in ("memory", "error") and finish in ("released", "forgotten") \
                and self._done >= self.runs:
            self._closing = True
            self._worker.loop.add_callback(self._restart)

    async def _restart(self):
        from distributed.core import Status
        if self._worker.status != Status.running:     # already closing
            return
        self._worker.log_event(RESTART_EVENT, {"worker": self._worker.address,
                                               "runs": self._done, "pid": os.getpid()})
        await self._worker.close_gracefully(
            restart=True, reason=f"drakesync: restart after {self._done} runs")


# ---------------------------------------------------------------------------
# Files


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


def _record_result(run_dir: Path, result, *, keep_results: bool) -> dict:
    from drakesync.results import metrics_document, write_result
    (run_dir / "failed.json").unlink(missing_ok=True)
    if not keep_results:
        (run_dir / "result.npz").unlink(missing_ok=True)
    write_result(result, run_dir, arrays=keep_results)
    return json.loads(json.dumps(metrics_document(result)))


def _record_failure(run_dir: Path, point: Point, error: str, detail: str = "") -> dict:
    for name in ("metrics.json", "result.npz"):
        (run_dir / name).unlink(missing_ok=True)
    doc = {"status": "failed", "error": error, "engine": point.scenario.simulation.engine,
           "sweep": {"point": point.name, "values": point.values, "digest": point.digest},
           "detail": detail}
    atomic_write_text(run_dir / "failed.json", json.dumps(doc, indent=2, default=str) + "\n")
    return doc


def _row(point: Point, doc: dict, axes: list[Axis]) -> dict:
    row = {"point": point.name}
    for axis in axes:
        row[axis.path] = format_value(point.values[axis.path])
    row["engine"] = doc.get("engine", point.scenario.simulation.engine)
    for column in METRIC_COLUMNS:
        value = doc.get(column)
        row[column] = "" if value is None else value
    error = doc.get("error", "")
    row["error"] = error if len(error) <= 500 else error[:497] + "..."   # all of it: failed.json
    return row


def csv_columns(axes: list[Axis]) -> list[str]:
    return ["point", *(a.path for a in axes), "engine", *METRIC_COLUMNS, "error"]


def write_csv(path: Path, rows: list[dict], axes: list[Axis]) -> None:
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


# ---------------------------------------------------------------------------
# The cluster


def _has_bokeh() -> bool:
    try:
        import bokeh  # noqa: F401
    except ImportError:
        return False
    return True


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, *, n_workers: int | None = None,
                dashboard: bool = True):
    """A Dask Client: connected to `scheduler`, or to a LocalCluster of
    `n_workers` processes (default one per core), one thread each, that is
    shut down on exit."""
    import logging

    import dask
    from distributed import Client, LocalCluster
    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as e:
            message = " ".join(str(e).split())
            raise SweepError(f"--scheduler {scheduler}: cannot connect ({message})") from None
        try:
            yield client
        finally:
            client.close()
        return
    if n_workers is None:
        n_workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") \
            else (os.cpu_count() or 1)
    # One task per worker thread at a time (Dask's default queues a second
    # one): a worker that dies takes no innocent point with it.
    with dask.config.set({"distributed.scheduler.allowed-failures": LOCAL_ALLOWED_FAILURES,
                          "distributed.scheduler.worker-saturation": 1.0}):
        cluster = LocalCluster(
            n_workers=n_workers, threads_per_worker=1, processes=True,
            dashboard_address=":0",  # a free port: no clash with another cluster
            silence_logs=logging.ERROR)
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def dashboard_link(client, *, local: bool) -> str | None:
    """The Dask dashboard's address where the scheduler serves one (the
    HTTP server is always there; the dashboard only where Bokeh is)."""
    if local and not _has_bokeh():
        return None
    try:
        services = client.scheduler_info().get("services", {})
        if not local and "dashboard" in services:
            services = services if client.run_on_scheduler(_has_bokeh) else {}
    except Exception:
        return None
    return client.dashboard_link if "dashboard" in services else None


# ---------------------------------------------------------------------------
# The sweep


@dataclasses.dataclass
class SweepSummary:
    """What a sweep did: points in the grid, already complete (skipped), run
    now, and counts by status; `pictures` the PNGs written."""

    out_dir: Path
    total: int
    skipped: int
    ran: int
    statuses: dict
    csv_path: Path
    pictures: list
    interrupted: bool = False


def run_sweep(scenario_path: str | Path, axes: list[Axis], out_dir: str | Path, *,
              scheduler: str | None = None, client=None, n_workers: int | None = None,
              restart_after: int = DEFAULT_RESTART_AFTER, keep_results: bool = False,
              plots: bool = True, margin: bool = True, progress: bool = True,
              echo: Callable[[str], None] = print) -> SweepSummary:
    """Validates the grid, runs the points not yet complete on Dask, writes
    the files (module doc) and returns a summary.  `client`: an existing
    Dask Client (then `scheduler` and `n_workers` are ignored).  `margin`:
    draw the exact delay margin over the picture (computed on the client,
    seconds per value, cached in DIR/margins.json)."""
    if restart_after < 1:
        raise SweepError(f"--restart-after {restart_after}: must be at least 1")
    if n_workers is not None and n_workers < 1:
        raise SweepError(f"--workers {n_workers}: must be at least 1")
    faults = _parse_faults(os.environ.get(FAULT_ENV))
    notes: list[str] = []
    points = make_grid(scenario_path, axes, notes=notes)
    for note in notes:
        echo(f"note: {note}")
    out_dir = Path(out_dir)
    runs = out_dir / RUNS_DIR
    docs: dict[int, dict] = {}
    for point in points:
        doc = completed_metrics(runs / point.name, point, keep_results=keep_results)
        if doc is not None:
            docs[point.index] = doc
    todo = [p for p in points if p.index not in docs]
    skipped = len(docs)
    echo(f"sweep: {len(points)} points, {skipped} already complete, {len(todo)} to run")
    interrupted = finished = False
    try:
        if todo:
            with contextlib.ExitStack() as stack:
                local = client is None and not scheduler
                if client is None:
                    where = scheduler or "a local Dask cluster"
                    client = stack.enter_context(dask_client(scheduler, n_workers=n_workers))
                else:
                    where = "the given Dask client"
                link = dashboard_link(client, local=local)
                workers = len(client.scheduler_info().get("workers", {}))
                echo(f"running on {where} ({workers} workers)"
                     + (f"; dashboard: {link}" if link else ""))
                if not workers:
                    echo("note: the scheduler has no workers yet; the points wait for them")
                _run_points(client, todo, docs, runs, keep_results=keep_results,
                            restart_after=restart_after, faults=faults, progress=progress,
                            local=local)
        finished = True
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        rows = [_row(p, docs[p.index], axes) for p in points if p.index in docs]
        csv_path = out_dir / CSV_NAME
        if finished or rows:      # not for a sweep that could not start at all
            write_csv(csv_path, rows, axes)
        if interrupted:
            echo(f"interrupted: {len(rows)} of {len(points)} points recorded in {csv_path};"
                 " run the same command again to continue")
    statuses: dict[str, int] = {}
    for row in rows:
        statuses[row["status"]] = statuses.get(row["status"], 0) + 1
    pictures = []
    if plots:
        pictures = plot_sweep(points, docs, axes, out_dir, margin=margin, echo=echo)
    return SweepSummary(out_dir=out_dir, total=len(points), skipped=skipped, ran=len(todo),
                        statuses=statuses, csv_path=csv_path, pictures=pictures)


def _run_points(client, todo: list[Point], docs: dict, runs: Path, *, keep_results: bool,
                restart_after: int, faults: list, progress: bool, local: bool) -> None:
    """Submits `todo`, records each point as it completes (in `docs` and
    its folder)."""
    from distributed import as_completed
    from tqdm import tqdm
    n_workers = len(client.scheduler_info().get("workers", {}))
    restarting = n_workers > 0 and len(todo) > n_workers
    if restarting:
        client.register_plugin(RestartAfterRuns(restart_after), name=RestartAfterRuns.name)
    token = uuid.uuid4().hex[:8]
    futures = {}
    try:
        for point in todo:
            task = {"scenario": point.scenario, "values": point.values, "name": point.name,
                    "digest": point.digest, "keep_arrays": keep_results, "faults": faults}
            future = client.submit(run_point, task, key=f"{KEY_PREFIX}{token}-{point.name}",
                                   pure=False, retries=0)
            futures[future] = point
        bar = tqdm(total=len(todo), unit="point", desc="sweep", disable=None if progress else True,
                   file=sys.stderr)
        try:
            for future in as_completed(list(futures)):
                point = futures.pop(future)
                run_dir = runs / point.name
                try:
                    out = future.result()
                except Exception as e:
                    docs[point.index] = _record_failure(run_dir, point, _failure_reason(e))
                else:
                    if "error" in out:
                        docs[point.index] = _record_failure(run_dir, point, out["error"],
                                                            out.get("traceback", ""))
                    else:
                        docs[point.index] = _record_result(run_dir, out["result"],
                                                           keep_results=keep_results)
                if restarting and len(futures) < n_workers:
                    # The last points are running: a restart now gains nothing.
                    _unregister(client)
                    restarting = False
                future.release()
                bar.update(1)
        finally:
            bar.close()
    finally:
        if futures:
            client.cancel(list(futures))
        if restarting:
            _unregister(client)
        if local:
            # Let a worker that is restarting come back before the cluster
            # closes (else its nanny logs a spurious death).
            with contextlib.suppress(Exception):
                client.wait_for_workers(n_workers, timeout=60)


def _unregister(client) -> None:
    with contextlib.suppress(Exception):
        client.unregister_worker_plugin(RestartAfterRuns.name)


def _failure_reason(error: BaseException) -> str:
    from distributed import KilledWorker
    message = " ".join(str(error).split())
    if isinstance(error, KilledWorker):
        return ("the worker running this point died (the point was retried and its worker"
                f" died again): {message}")
    return f"{type(error).__name__}: {message}"


# ---------------------------------------------------------------------------
# Pictures


# Units of the swept keys that have one (axis labels).
_UNITS = {"communication.delay": "s", "communication.period": "s", "gains.lambda": "1/s",
          "gains.kp": "1/s²", "gains.kd": "1/s", "simulation.duration": "s",
          "trajectory.amplitude": "rad", "trajectory.frequency": "rad/s"}


def _axis_label(path: str) -> str:
    return f"{path} ({_UNITS[path]})" if path in _UNITS else path


def _numeric(values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _cell_edges(values: list[float]) -> np.ndarray:
    import numpy as np
    v = np.asarray(values, dtype=float)
    if len(v) == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def exact_margin(scenario) -> float | None:
    """The exact delay margin τ* (s) of the linearised closed loop (the
    analysis package), None where it is stable for every delay.  Raises
    ImportError where the analysis package is not installed."""
    from drakesync.analysis.linear_model import distinct_joints, joint_systems
    from drakesync.analysis.spectral import margin_by_crossings
    from drakesync.network import Network
    systems = joint_systems(Network.from_scenario(scenario))
    margins = [margin_by_crossings(systems[g[0]]).tau for g in distinct_joints(systems)]
    finite = [float(m) for m in margins if m is not None]
    return min(finite) if finite else None


class _MarginCache:
    """Exact delay margins by scenario (digest of the scenario with its delay
    set to 0: the margin does not depend on the delay), kept in a JSON file
    so that a rerun does not recompute them."""

    def __init__(self, path: Path, echo):
        self._path = path
        self._echo = echo
        try:
            self._known = json.loads(path.read_text())
        except (OSError, ValueError):
            self._known = {}

    def __call__(self, points: list[Point], other: str | None) -> dict | None:
        """τ* per value of the `other` axis (keys: canonical value as JSON;
        one entry keyed None without other axis); None when unavailable."""
        if any(p.scenario.communication.link_delays is not None for p in points):
            self._echo("note: no delay margin curve (per-link delays are set)")
            return None
        result, changed = {}, False
        try:
            for point in points:
                key = None if other is None else json.dumps(_canonical(point.values[other]))
                if key in result:
                    continue
                base = dataclasses.replace(point.scenario, communication=dataclasses.replace(
                    point.scenario.communication, delay=0.0))
                digest = _scenario_digest(base)
                if digest not in self._known:
                    self._known[digest] = exact_margin(base)
                    changed = True
                result[key] = self._known[digest]
        except ImportError:
            self._echo("note: no delay margin curve (drakesync.analysis is not available)")
            return None
        except Exception as e:
            self._echo(f"note: no delay margin curve ({type(e).__name__}:"
                       f" {' '.join(str(e).split())})")
            return None
        finally:
            if changed:
                atomic_write_text(self._path, json.dumps(self._known, indent=2) + "\n")
        return result


def _status_arrays(points, docs):
    import numpy as np
    sync = np.array([float(docs[p.index].get("final_sync_error") or np.nan)
                     if p.index in docs and docs[p.index].get("status") != "failed" else np.nan
                     for p in points])
    status = [docs.get(p.index, {}).get("status", "missing") for p in points]
    return sync, status


def plot_sweep(points: list[Point], docs: dict, axes: list[Axis], out_dir: Path, *,
               margin: bool = True, echo: Callable[[str], None] = print) -> list[Path]:
    """A heat map (two swept axes) or a line plot (one) of the final
    synchronisation error; nothing for more axes."""
    swept = [a for a in axes if len(a.values) > 1]
    if len(swept) not in (1, 2):
        if len(swept) > 2:
            echo(f"note: no picture for a {len(swept)}-parameter sweep (one or two only)")
        return []
    import matplotlib
    matplotlib.use("Agg")
    margins = _MarginCache(out_dir / "margins.json", echo) if margin else None
    if len(swept) == 2:
        path = _plot_heatmap(points, docs, swept, out_dir / "sync_error_heatmap.png", margins)
    else:
        path = _plot_line(points, docs, swept[0], out_dir / "sync_error.png", margins)
    echo(f"wrote {path}")
    return [path]


def _positions(axis: Axis):
    """Plot coordinates of an axis's values (numeric: the values; else the
    indices), cell edges and tick labels."""
    import numpy as np
    if _numeric(axis.values):
        order = np.argsort([float(v) for v in axis.values])
        values = [float(axis.values[k]) for k in order]
        return order, values, _cell_edges(values), None
    order = np.arange(len(axis.values))
    return order, list(map(float, order)), _cell_edges(list(map(float, order))), \
        [format_value(v) for v in axis.values]


def _plot_heatmap(points, docs, swept, path: Path, margins) -> Path:
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import LogNorm

    from drakesync.plots import save_figure
    ax_x, ax_y = swept
    ox, xs, xe, xlabels = _positions(ax_x)
    oy, ys, ye, ylabels = _positions(ax_y)
    col = {json.dumps(_canonical(ax_x.values[k])): c for c, k in enumerate(ox)}
    row = {json.dumps(_canonical(ax_y.values[k])): r for r, k in enumerate(oy)}
    z = np.full((len(ys), len(xs)), np.nan)
    marks = {"diverged": [], "failed": [], "missing": []}
    sync, status = _status_arrays(points, docs)
    for p, value, st in zip(points, sync, status):
        r = row[json.dumps(_canonical(p.values[ax_y.path]))]
        c = col[json.dumps(_canonical(p.values[ax_x.path]))]
        if st in marks:
            marks[st].append((xs[c], ys[r]))
        if st not in ("diverged", "failed", "missing") and np.isfinite(value):
            z[r, c] = value if np.isnan(z[r, c]) else max(z[r, c], value)
    fig, ax = plt.subplots(figsize=(8.0, 5.5))
    positive = z[np.isfinite(z) & (z > 0)]
    if positive.size:
        lo, hi = positive.min(), positive.max()
        hi = hi if hi > lo else lo * 10
        masked = np.ma.masked_invalid(np.where(np.isfinite(z) & (z <= 0), lo, z))
        cmap = plt.get_cmap("viridis").copy()
        cmap.set_bad("0.85")
        mesh = ax.pcolormesh(xe, ye, masked, norm=LogNorm(lo, hi), cmap=cmap, shading="flat")
        fig.colorbar(mesh, ax=ax, label="final synchronisation error (rad, log scale)")
    else:
        ax.pcolormesh(xe, ye, np.ma.masked_all(z.shape), shading="flat")
    for st, style in (("diverged", dict(marker="x", color="red", s=60, label="diverged")),
                      ("failed", dict(marker="s", facecolors="none", edgecolors="black", s=60,
                                      label="failed")),
                      ("missing", dict(marker=".", color="black", s=20, label="not run"))):
        if marks[st]:
            ax.scatter(*zip(*marks[st]), zorder=3, **style)
    ax.set_xlim(xe[0], xe[-1])
    ax.set_ylim(ye[0], ye[-1])
    delay = "communication.delay"
    if margins and delay in (ax_x.path, ax_y.path) and _numeric(
            ax_x.values if ax_x.path == delay else ax_y.values):
        other = ax_y if ax_x.path == delay else ax_x
        margins = margins(points, other.path)
        if margins:
            o_order, o_pos, o_edges, _ = _positions(other)
            curve_o, curve_t = [], []
            for k, idx in enumerate(o_order):
                tau = margins.get(json.dumps(_canonical(other.values[idx])))
                if tau is not None:
                    curve_o.append(o_pos[k])
                    curve_t.append(tau)
            if curve_t:
                label = "exact delay margin τ* (linearised)"
                if _numeric(other.values):
                    xy = (curve_t, curve_o) if ax_x.path == delay else (curve_o, curve_t)
                    ax.plot(*xy, "w--", lw=2, marker="o", ms=4, label=label, zorder=4)
                else:
                    for k, (o, t) in enumerate(zip(curve_o, curve_t)):
                        seg = ([t, t], [o - 0.5, o + 0.5])
                        xy = seg if ax_x.path == delay else seg[::-1]
                        ax.plot(*xy, "w--", lw=2, label=label if k == 0 else None, zorder=4)
    for axis, labels, positions, setter, ticks in (
            (ax_x, xlabels, xs, ax.set_xlabel, ax.set_xticks),
            (ax_y, ylabels, ys, ax.set_ylabel, ax.set_yticks)):
        setter(_axis_label(axis.path))
        if labels is not None:
            ticks(positions, labels)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize="small", framealpha=0.8)
    ax.set_title("final synchronisation error over the sweep")
    fig.tight_layout()
    return save_figure(fig, path)


def _plot_line(points, docs, axis: Axis, path: Path, margins) -> Path:
    import matplotlib.pyplot as plt
    import numpy as np

    from drakesync.plots import save_figure
    order, xs, _, labels = _positions(axis)
    by_value = {}
    for p in points:
        by_value.setdefault(json.dumps(_canonical(p.values[axis.path])), []).append(p)
    fig, ax = plt.subplots(figsize=(8.0, 4.5))
    sync, track, status = [], [], []
    for idx in order:
        p = by_value[json.dumps(_canonical(axis.values[idx]))][0]
        doc = docs.get(p.index, {})
        st = doc.get("status", "missing")
        status.append(st)
        ok = st not in ("failed", "missing")
        sync.append(float(doc.get("final_sync_error") or np.nan) if ok else np.nan)
        track.append(float(doc.get("final_tracking_error") or np.nan) if ok else np.nan)
    sync, track = np.asarray(sync), np.asarray(track)
    ax.plot(xs, np.where(sync > 0, sync, np.nan), "o-", label="final synchronisation error")
    ax.plot(xs, np.where(track > 0, track, np.nan), "s--", alpha=0.7,
            label="final tracking error")
    div = [k for k, st in enumerate(status) if st == "diverged"]
    if div:
        ax.scatter([xs[k] for k in div], [sync[k] if np.isfinite(sync[k]) and sync[k] > 0
                                          else np.nanmax(sync) for k in div],
                   marker="x", color="red", s=80, zorder=3, label="diverged")
    failed = [k for k, st in enumerate(status) if st == "failed"]
    for k in failed:
        ax.axvline(xs[k], color="black", ls=":", lw=1)
    if failed:
        ax.plot([], [], "k:", label="failed")
    if np.any(np.isfinite(sync) & (sync > 0)):
        ax.set_yscale("log")
    if margins and axis.path == "communication.delay" and _numeric(axis.values):
        found = margins(points[:1], None)
        tau = found.get(None) if found else None
        if tau is not None:
            ax.axvline(tau, color="red", ls="--", label=f"exact delay margin τ* = {tau:.3g} s")
    ax.set_xlabel(_axis_label(axis.path))
    ax.set_ylabel("error (rad)")
    if labels is not None:
        ax.set_xticks(xs, labels)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    ax.set_title("final errors over the sweep")
    fig.tight_layout()
    return save_figure(fig, path)


__all__ = ["Axis", "Point", "SweepError", "SweepSummary", "parse_axis", "parse_axes",
           "make_grid", "run_point", "run_sweep", "dask_client", "read_csv", "plot_sweep",
           "exact_margin", "RestartAfterRuns", "FAULT_ENV", "CSV_NAME"]
