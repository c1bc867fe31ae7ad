"""`run_sweep`: validate the grid, check the output folder, run the points
not yet complete on Dask and record each as it completes.  A sweep over
`communication.seed` also writes its Monte Carlo summary.csv
(`drakesync.sweep.summary`) and the fraction-converged picture.

A worker that dies mid-run has its point rescheduled by Dask up to
`distributed.scheduler.allowed-failures` times (1 on the local cluster; an
external scheduler uses its own setting, default 3), then the point is
recorded as `failed` with the reason.  Ctrl-C or SIGTERM stops the sweep at
once with `SweepInterrupted`: every point completed so far is recorded, and
running the sweep again resumes it.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import logging
import math
import signal
import sys
import threading
import uuid
from collections.abc import Iterable
from pathlib import Path

from distributed import Client, KilledWorker, as_completed
from tqdm import tqdm

from drakesync.errors import UsageError
from drakesync.results import check_output_place
from drakesync.scenario import Engine as EngineName
from drakesync.sweep.cluster import check_main_guarded, dashboard_link, dask_client
from drakesync.sweep.grid import SEED, Axis, Point, make_grid, value_key
from drakesync.sweep.pictures import plot_monte_carlo, plot_sweep
from drakesync.sweep.store import (
    CSV_NAME,
    RUNS_DIR,
    completed,
    csv_row,
    keep_result,
    metrics_record,
    record_failure,
    sweep_lock,
    write_chunk,
    write_csv,
)
from drakesync.sweep.summary import SUMMARY_NAME, is_monte_carlo, summarize, write_summary
from drakesync.sweep.worker import Chunk, Fault, IgnoreInterrupts, RestartAfterRuns, chunk_key, run_chunk

logger = logging.getLogger(__name__)

DEFAULT_RESTART_AFTER = 20
MAX_CHUNK_RUNS = 256    # points in one task at most (about 1 s of the exact engine's runs)
CHUNKS_PER_WORKER = 4   # tasks per worker at least, where there are points enough
RESTART_WAIT_S = 60     # a restarting local worker's time to come back at the end


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM stopped a sweep; the message (one line) says how
    many points are recorded and that running the sweep again resumes it."""


@dataclasses.dataclass
class SweepSummary:
    """What a sweep did: points in the grid, already complete (skipped), run
    now, and counts by status; `pictures` the PNGs written; `summary_path`
    the Monte Carlo summary.csv (None: the seed is not swept)."""

    out_dir: Path
    total: int
    skipped: int
    ran: int
    statuses: dict
    csv_path: Path
    pictures: list
    summary_path: Path | None = None


@contextlib.contextmanager
def _terminate_as_interrupt():
    """SIGTERM raises KeyboardInterrupt while the sweep runs, where nothing
    else handles SIGTERM (the command line does) and in the main thread
    (elsewhere signals cannot be handled)."""
    if threading.current_thread() is not threading.main_thread() \
            or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_sweep(scenario_path: str | Path, axes: list[Axis], out_dir: str | Path, *,
              scheduler: str | None = None, client: Client | None = None,
              n_workers: int | None = None, restart_after: int = DEFAULT_RESTART_AFTER,
              keep_results: bool = False, plots: bool = True, margin: bool = True,
              progress: bool = True, faults: Iterable[Fault] = ()) -> SweepSummary:
    """Validates the grid and the output folder, runs the points not yet
    complete on Dask, writes the files (`drakesync.sweep.store`) and the
    pictures, and returns a summary.  `client`: an existing Dask Client
    (then `scheduler` and `n_workers` are ignored).  `margin`: draw the exact
    delay margin over the picture (computed on the client, seconds per
    value, cached in DIR/margins.json).  `progress`: a tqdm bar over the
    points (on a terminal).  `faults`: errors to inject (tests).  Raises
    SweepInterrupted on Ctrl-C or SIGTERM."""
    if restart_after < 1:
        raise UsageError(f"--restart-after {restart_after}: must be at least 1")
    if n_workers is not None and n_workers < 1:
        raise UsageError(f"--workers {n_workers}: must be at least 1")
    if client is None and not scheduler:
        check_main_guarded()
    points = make_grid(scenario_path, axes)
    out_dir = Path(out_dir)
    check_output_place(out_dir, folder=True)
    with sweep_lock(out_dir):
        return _sweep(points, axes, out_dir, scheduler=scheduler, client=client, n_workers=n_workers,
                      restart_after=restart_after, keep_results=keep_results, plots=plots,
                      margin=margin, progress=progress, faults=tuple(faults))


def _sweep(points: list[Point], axes: list[Axis], out_dir: Path, *, plots: bool, margin: bool,
           **options) -> SweepSummary:
    """`run_sweep` on a validated grid, its folder locked."""
    runs = out_dir / RUNS_DIR
    docs = completed(points, runs, keep_results=options["keep_results"])
    todo = [p for p in points if p.index not in docs]
    skipped = len(docs)
    logger.info("sweep: %d points, %d already complete, %d to run", len(points), skipped, len(todo))
    csv_path = out_dir / CSV_NAME
    summary_path = out_dir / SUMMARY_NAME if is_monte_carlo(axes) else None
    finished = interrupted = False
    try:
        with _terminate_as_interrupt():
            if todo:
                _run_on_dask(todo, docs, runs, **options)
        finished = True
    except KeyboardInterrupt:
        interrupted = True
    finally:
        rows = [csv_row(p, docs[p.index], axes) for p in points if p.index in docs]
        if finished or rows:      # not for a sweep that could not start at all
            write_csv(csv_path, rows, axes)
            if summary_path is not None:
                write_summary(summary_path, summarize(points, docs, axes), axes)
                logger.info("wrote %s", summary_path)
    if interrupted:
        raise SweepInterrupted(f"interrupted: {len(rows)} of {len(points)} points done"
                               f" (in {csv_path}); run the same sweep again to resume")
    statuses = dict(collections.Counter(row["status"] for row in rows))
    pictures = _pictures(points, docs, axes, out_dir, margin=margin) if plots else []
    return SweepSummary(out_dir=out_dir, total=len(points), skipped=skipped, ran=len(todo),
                        statuses=statuses, csv_path=csv_path, pictures=pictures,
                        summary_path=summary_path)


def _pictures(points: list[Point], docs: dict, axes: list[Axis], out_dir: Path, *,
              margin: bool) -> list[Path]:
    """The fraction converged of a Monte Carlo sweep, else the final errors."""
    if is_monte_carlo(axes):
        late = {i: doc["extra_periods"] for i, doc in docs.items() if doc.get("extra_periods") is not None}
        return plot_monte_carlo(points, summarize(points, docs, axes), axes, out_dir, margin=margin,
                                certificate=margin, late=late)
    return plot_sweep(points, docs, axes, out_dir, margin=margin)


def _run_on_dask(todo: list[Point], docs: dict, runs: Path, *, scheduler: str | None,
                 client: Client | None, n_workers: int | None, **options) -> None:
    """Runs `todo` on `client`, or on a client of `scheduler` or of a local
    cluster started (and shut down) here."""
    with contextlib.ExitStack() as stack:
        local = client is None and not scheduler
        if client is None:
            where = scheduler or "a local Dask cluster"
            client = stack.enter_context(dask_client(scheduler, n_workers=n_workers))
        else:
            where = "the given Dask client"
        if local:
            client.register_plugin(IgnoreInterrupts(), name=IgnoreInterrupts.name)
        link = dashboard_link(client, local=local)
        workers = len(client.scheduler_info().get("workers", {}))
        logger.info("running on %s (%d workers)%s", where, workers,
                    f"; dashboard: {link}" if link else "")
        if not workers:
            logger.info("note: the scheduler has no workers yet; the points wait for them")
        _run_points(client, todo, docs, runs, local=local, **options)


def _chunks(todo: list[Point], *, n_workers: int, keep_results: bool,
            faults: tuple[Fault, ...]) -> list[Chunk]:
    """`todo` in chunks: the seeds of one value of the other keys together
    (one engine call), other points of an engine without Python systems
    several to a task, Diagram points (and, for the tests, any with faults)
    one each; at most MAX_CHUNK_RUNS, and CHUNKS_PER_WORKER a worker at
    least where there are points enough."""
    size = max(1, min(MAX_CHUNK_RUNS, math.ceil(len(todo) / (max(n_workers, 1) * CHUNKS_PER_WORKER))))
    groups: dict[str, list[Point]] = {}
    for point in todo:
        groups.setdefault(_batch_key(point, faults=bool(faults)), []).append(point)
    chunks = []
    for key, members in groups.items():
        step = 1 if key.startswith(_ALONE) else size
        chunks += [Chunk(points=tuple(members[k:k + step]), keep_arrays=keep_results, faults=faults,
                         seeds=key.startswith(_SEEDS))
                   for k in range(0, len(members), step)]
    return chunks


_ALONE, _SEEDS, _SHARED = "alone:", "seeds:", "shared:"


def _batch_key(point: Point, *, faults: bool) -> str:
    """Which points may share a chunk: the seeds of one value of the other
    keys (`_SEEDS`), other points of an engine that builds no Python
    systems (`_SHARED`), each Diagram point alone (`_ALONE`)."""
    engine = point.scenario.simulation.engine
    if faults or engine == EngineName.DIAGRAM:
        return f"{_ALONE}{point.index}"
    if SEED in point.values:
        return _SEEDS + value_key({p: v for p, v in point.values.items() if p != SEED})
    return f"{_SHARED}{engine}"


def _run_points(client: Client, todo: list[Point], docs: dict, runs: Path, *,
                keep_results: bool, restart_after: int, faults: tuple[Fault, ...],
                progress: bool, local: bool) -> None:
    """Submits `todo` in chunks, records each chunk as it completes (in
    `docs` and a chunk table); the bar counts runs."""
    n_workers = len(client.scheduler_info().get("workers", {}))
    chunks = _chunks(todo, n_workers=n_workers, keep_results=keep_results, faults=faults)
    restarting = n_workers > 0 and len(chunks) > n_workers
    if restarting:
        client.register_plugin(RestartAfterRuns(restart_after), name=RestartAfterRuns.name)
    token = uuid.uuid4().hex[:8]
    futures = {}
    finished = False
    try:
        for number, chunk in enumerate(chunks):
            future = client.submit(run_chunk, chunk, key=chunk_key(token, number, chunk),
                                   pure=False, retries=0)
            futures[future] = chunk
        with tqdm(total=len(todo), unit="run", desc="sweep", file=sys.stderr, smoothing=0.1,
                  disable=None if progress else True) as bar:
            for future in as_completed(list(futures)):
                chunk = futures.pop(future)
                docs.update(_record(future, chunk, runs))
                if restarting and len(futures) < n_workers:
                    # The last chunks are running: a restart now gains nothing.
                    _unregister(client)
                    restarting = False
                future.release()
                bar.update(len(chunk.points))
        finished = True
    finally:
        if futures:
            client.cancel(list(futures))
        if restarting:
            _unregister(client)
        if local and finished:
            # Let a worker that is restarting come back before the cluster
            # closes (else its nanny logs a spurious death).  Not after an
            # interrupt: then the cluster closes at once.
            with contextlib.suppress(Exception):
                client.wait_for_workers(n_workers, timeout=RESTART_WAIT_S)


def _record(future, chunk: Chunk, runs: Path) -> dict[int, dict]:
    """Writes a completed chunk's table (and failed.json, kept results);
    its records by point index."""
    try:
        outcomes = future.result()
    except Exception as e:
        outcomes = [{"error": _failure_reason(e)}] * len(chunk.points)
    records = {}
    for point, out in zip(chunk.points, outcomes):
        run_dir = runs / point.name
        if "error" in out:
            records[point.index] = record_failure(run_dir, point, out["error"], out.get("traceback", ""))
            continue
        if "result" in out:
            sweep = {"point": point.name, "values": point.values, "digest": point.digest,
                     "host": out["host"], "pid": out["pid"]}
            keep_result(run_dir, out["result"], sweep=sweep)
        metrics = out["result"].metrics if "result" in out else out["metrics"]
        records[point.index] = metrics_record(point, metrics, host=out["host"], pid=out["pid"],
                                              extra_periods=out.get("extra_periods"))
    write_chunk(runs, list(records.values()))
    return records


def _unregister(client: Client) -> None:
    with contextlib.suppress(Exception):
        client.unregister_worker_plugin(RestartAfterRuns.name)


def _failure_reason(error: BaseException) -> str:
    message = " ".join(str(error).split())
    if isinstance(error, KilledWorker):
        return ("the worker running this point died (the point was retried and its worker"
                f" died again): {message}")
    return f"{type(error).__name__}: {message}"
