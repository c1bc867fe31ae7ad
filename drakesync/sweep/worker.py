"""The worker side of a sweep: `run_point` (one grid point, in a Dask worker
process) and the plugin that restarts worker processes.

Python LeafSystems are never freed in Drake 1.51, so points run in worker
processes and `RestartAfterRuns` restarts each one after a number of runs.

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
import traceback
from typing import Any, Literal

from distributed.core import Status
from distributed.diagnostics.plugin import WorkerPlugin

from drakesync.scenario import Scenario
from drakesync.simulate import simulate
from drakesync.sweep.grid import canonical, format_value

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
class Task:
    """What a worker needs to run one grid point."""

    scenario: Scenario
    values: dict[str, Any]
    name: str
    digest: str
    keep_arrays: bool
    faults: tuple[Fault, ...] = ()


def _inject_fault(task: Task) -> None:
    for fault in task.faults:
        if fault.path in task.values \
                and canonical(task.values[fault.path]) == canonical(fault.value):
            if fault.action == "exit":
                os._exit(FAULT_EXIT_STATUS)
            raise RuntimeError(f"injected fault at {fault.path}={format_value(fault.value)}")


def run_point(task: Task) -> dict:
    """Runs one grid point in a worker process.  Returns {"result": Result
    (arrays dropped unless kept), "sweep": the point's sweep section} or
    {"error": one line, "traceback": text} when the run raises; a run that
    diverges is a result, not an error."""
    try:
        _inject_fault(task)
        result = simulate(task.scenario)
        sweep = {"point": task.name, "values": task.values, "digest": task.digest,
                 "host": socket.gethostname(), "pid": os.getpid()}
        return {"result": result if task.keep_arrays else result.without_arrays(), "sweep": sweep}
    except Exception as e:
        message = " ".join(str(e).split()) or "(no message)"
        return {"error": f"{type(e).__name__}: {message}", "traceback": traceback.format_exc()}


class RestartAfterRuns(WorkerPlugin):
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
