"""The worker side of a sweep: `run_chunk` (a chunk of grid points, in a
Dask worker process: the scenario prepared once and the seeds run in one
engine call where the engine allows) and the plugin that restarts worker
processes.

Python LeafSystems are never freed in Drake 1.51, so points run in worker
processes and `RestartAfterRuns` restarts each one after a number of
Diagram runs.

Faults for the tests come in the task (`Fault`, given to `run_sweep(...,
faults=...)`): a point whose grid value at `path` equals `value` raises a
RuntimeError in its run (`raise`) or ends its worker process as a crash
would (`exit`).
"""

from __future__ import annotations

import dataclasses
import os
import signal
import socket
import threading
import time
import traceback
from typing import Any, Literal

import numpy as np
from distributed.core import Status
from distributed.diagnostics.plugin import WorkerPlugin

from drakesync.plan import prepare
from drakesync.scenario import Engine as EngineName
from drakesync.simulate import check_runnable, simulate
from drakesync.sweep.grid import Point, canonical, format_value

KEY_PREFIX = "drakesync-point-"          # Dask keys of the points' tasks
RESTART_EVENT = "drakesync-restart"      # logged on the scheduler (client.get_events)
FAULT_EXIT_STATUS = 17


@dataclasses.dataclass(frozen=True)
class Fault:
    """A fault injected at the grid points whose value at `path` equals
    `value` (1 and 1.0 are one value): `raise` a RuntimeError in the run or
    `exit` the worker process.  For tests."""

    action: Literal["raise", "exit"]
    path: str
    value: Any


@dataclasses.dataclass(frozen=True)
class Chunk:
    """What a worker needs to run a chunk of grid points: the points (with
    their validated scenarios), whether to send each run's arrays back
    (`keep_arrays`), the faults to inject and whether the points differ
    only in `communication.seed` (`seeds`: then an engine that can runs
    them in one call)."""

    points: tuple[Point, ...]
    keep_arrays: bool
    faults: tuple[Fault, ...] = ()
    seeds: bool = False


def _inject_fault(point: Point, faults: tuple[Fault, ...]) -> None:
    for fault in faults:
        if fault.path in point.values \
                and canonical(point.values[fault.path]) == canonical(fault.value):
            if fault.action == "exit":
                os._exit(FAULT_EXIT_STATUS)
            raise RuntimeError(f"injected fault at {fault.path}={format_value(fault.value)}")


def _where() -> dict:
    return {"host": socket.gethostname(), "pid": os.getpid()}


def run_chunk(chunk: Chunk) -> list[dict]:
    """Runs a chunk of grid points in a worker process, in one engine call
    where the points differ only in the seed and the engine batches them
    (`ExactEngine.run_held`, `NativeEngine.run_held`), else one by one.  Returns per point, in
    order, {"metrics": Metrics} (batched: and "extra_periods", the
    largest extra age of its schedule; with keep_arrays {"result": Result})
    or {"error": one line, "traceback": text}; "host" and "pid" with
    each.  A run that diverges is a result, not an error."""
    if chunk.seeds and not chunk.keep_arrays and not chunk.faults and len(chunk.points) > 1:
        batched = _run_seeds(chunk.points)
        if batched is not None:
            return [{"metrics": m, "extra_periods": late, **_where()} for m, late in zip(*batched)]
    return [run_point(point, keep_arrays=chunk.keep_arrays, faults=chunk.faults)
            for point in chunk.points]


def _run_seeds(points: tuple[Point, ...]) -> tuple[list, list[int]] | None:
    """The points' metrics from one batched call (the exact engine's kernel
    over the seeds, or the native engine's library reused) and the largest
    extra age of each one's schedule (`draws.extra_periods`, what the
    certified share reads); None: the engine does not batch this plan, or
    the batch raised (the points then run alone, each with its own error)."""
    from drakesync.exact import EXACT
    from drakesync.exact.draws import draw_held, extra_periods
    from drakesync.native import NATIVE
    plan = prepare(points[0].scenario)
    engine = {EngineName.EXACT: EXACT, EngineName.NATIVE: NATIVE}.get(plan.scenario.simulation.engine)
    if engine is None or not EXACT.batches(plan):
        return None
    try:
        check_runnable(plan)
        start = time.perf_counter()
        held = draw_held(plan, np.array([p.scenario.communication.seed for p in points], dtype=np.uint64))
        draw_time = time.perf_counter() - start
        late = extra_periods(held, plan.network.table.steps).tolist()
        if engine is NATIVE:
            return NATIVE.run_held(plan, held), late
        return EXACT.run_held(plan, held, draw_time=draw_time), late
    except Exception:
        return None


def run_point(point: Point, *, keep_arrays: bool = False, faults: tuple[Fault, ...] = ()) -> dict:
    """Runs one grid point (`run_chunk`'s outcome of one point)."""
    try:
        _inject_fault(point, faults)
        result = simulate(point.scenario)
        outcome = {"result": result} if keep_arrays else {"metrics": result.metrics}
    except Exception as e:
        message = " ".join(str(e).split()) or "(no message)"
        outcome = {"error": f"{type(e).__name__}: {message}", "traceback": traceback.format_exc()}
    return {**outcome, **_where()}


def chunk_key(token: str, number: int, chunk: Chunk) -> str:
    """The Dask key of a chunk: KEY_PREFIX, the sweep's token, the chunk's
    number and how many of its points run on the Diagram (`diagram_runs`)."""
    runs = sum(p.scenario.simulation.engine == EngineName.DIAGRAM for p in chunk.points)
    return f"{KEY_PREFIX}{token}-{number}x{runs}"


def diagram_runs(key: str) -> int:
    """The Diagram runs of a chunk from its key (`chunk_key`)."""
    return int(key.rsplit("x", 1)[1])


class RestartAfterRuns(WorkerPlugin):
    """Restarts a worker process (through its nanny) after the chunk that
    completes its `runs`-th grid point, once that chunk's result has been
    fetched: Python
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
            self._done += diagram_runs(key)
        elif start in ("memory", "error") and finish in ("released", "forgotten") \
                and self._done >= self.runs:
            self._closing = True
            self._worker.loop.add_callback(self._restart)

    async def _restart(self):
        if self._worker.status != Status.running:     # already closing
            return
        self._worker.log_event(RESTART_EVENT, {"worker": self._worker.address,
                                               "runs": self._done, "pid": os.getpid()})
        await self._worker.close_gracefully(
            restart=True, reason=f"drakesync: restart after {self._done} runs")


class IgnoreInterrupts(WorkerPlugin):
    """Makes a local cluster's worker processes ignore SIGINT: Ctrl-C on a
    terminal reaches every process of its group, and the client, not each
    worker, winds the sweep up (its nannies end the workers)."""

    name = "drakesync-ignore-interrupts"

    def setup(self, worker):
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)
