"""Where a sweep runs: a Dask Client on a LocalCluster of worker processes,
or on an existing scheduler.

The local cluster runs one point per worker process at a time (one thread
each, worker saturation 1.0), so that a worker that dies takes no other
point with it, and retries a point whose worker died once
(LOCAL_ALLOWED_FAILURES).  Its worker processes are spawned: each imports
the caller's main script again, which must therefore keep the sweep under
`if __name__ == "__main__":` (checked before the cluster starts).

Its shutdown says nothing: the worker processes' own logs are silenced
(WORKER_LOG_LEVEL; a point's error is the point's result, a worker's death
the runner's record), and from the moment the cluster starts closing so are
Dask's and asyncio's loggers here (workers stopped in the middle of a point
make the scheduler log every message it could no longer send,
`CommClosedError`).  Ctrl-C in the middle of a call to the cluster makes
distributed's event loop log an error of its own (`_SyncCancelNoise`):
dropped too, with a local cluster or a remote scheduler.
"""

from __future__ import annotations

import ast
import asyncio
import contextlib
import gc
import logging
import os
import sys
from pathlib import Path

import dask
from distributed import Client, LocalCluster

from drakesync.errors import UsageError

LOCAL_ALLOWED_FAILURES = 1      # a point whose worker dies runs at most twice
CONNECT_TIMEOUT = "20s"
DASK_LOG_LEVEL = logging.ERROR  # of Dask's own loggers while a local cluster runs here
WORKER_LOG_LEVEL = logging.CRITICAL     # of the local cluster's worker processes' own logs
SHUTDOWN_LOGGERS = ("distributed", "asyncio", "tornado")    # silenced while the cluster closes
INTERRUPT_CLOSE_S = 0.5         # a worker's time to stop after Ctrl-C before it is killed


def _is_main_test(test: ast.expr) -> bool:
    """`__name__ == "__main__"` (either way round)."""
    if not (isinstance(test, ast.Compare) and len(test.ops) == 1
            and isinstance(test.ops[0], ast.Eq)):
        return False
    sides = {ast.dump(test.left), ast.dump(test.comparators[0])}
    return sides == {ast.dump(ast.Name(id="__name__", ctx=ast.Load())),
                     ast.dump(ast.Constant(value="__main__"))}


def _guarded(body: list[ast.stmt], line: int) -> bool:
    """Whether `line` lies in the body of an `if __name__ == "__main__":`
    among the statements `body` (at any depth)."""
    for stmt in body:
        if not stmt.lineno <= line <= stmt.end_lineno:
            continue
        if isinstance(stmt, ast.If) and _is_main_test(stmt.test) \
                and any(s.lineno <= line <= s.end_lineno for s in stmt.body):
            return True
        children = [s for field in ("body", "orelse", "finalbody") for s in getattr(stmt, field, [])]
        children += [s for handler in getattr(stmt, "handlers", []) for s in handler.body]
        return _guarded(children, line)
    return False


def check_main_guarded() -> None:
    """UsageError where the main script is running a sweep from its top level
    outside `if __name__ == "__main__":`: every spawned worker process would
    import the script and start the sweep again."""
    if dask.config.get("distributed.worker.multiprocessing-method") == "fork":
        return
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if not path:        # interactive, python -c: nothing for a worker to re-import
        return
    frame = sys._getframe(1)
    while frame is not None and not (frame.f_globals is vars(main)
                                     and frame.f_code.co_name == "<module>"):
        frame = frame.f_back
    if frame is None:
        return
    try:
        tree = ast.parse(Path(path).read_text(), filename=path)
    except (OSError, SyntaxError, ValueError):
        return
    if not _guarded(tree.body, frame.f_lineno):
        raise UsageError(
            f"{Path(path).name}, line {frame.f_lineno}: a sweep on a local cluster must run under"
            ' `if __name__ == "__main__":` (its worker processes import this script again'
            " and would start the sweep once more each)")


def _has_bokeh() -> bool:
    try:
        import bokeh  # noqa: F401
    except ImportError:
        return False
    return True


def default_workers() -> int:
    """One worker process per core this process may use."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


@contextlib.contextmanager
def _quiet_dask():
    """Dask's scheduler and nannies run in this process: their chatter
    (workers starting, restarting, closing) stays out of the user's log,
    their errors do not."""
    dask_logger = logging.getLogger("distributed")
    previous = dask_logger.level
    dask_logger.setLevel(max(previous, DASK_LOG_LEVEL))
    try:
        yield
    finally:
        dask_logger.setLevel(previous)


class _SyncCancelNoise(logging.Filter):
    """Drops the error that distributed's `sync` logs when Ctrl-C comes
    before the call it waits for has started: its `cancel` callback reads
    a future not made yet (NameError, "Exception in callback
    functools.partial(<function sync.<locals>.cancel ...>)")."""

    LOGGERS = ("tornado.application", "asyncio")    # the callback runs on tornado's loop over asyncio's

    def filter(self, record: logging.LogRecord) -> bool:
        return "sync.<locals>.cancel" not in record.getMessage()


@contextlib.contextmanager
def _no_sync_cancel_noise():
    noise = _SyncCancelNoise()
    for name in _SyncCancelNoise.LOGGERS:
        logging.getLogger(name).addFilter(noise)
    try:
        yield
    finally:
        for name in _SyncCancelNoise.LOGGERS:
            logging.getLogger(name).removeFilter(noise)


class _QuietShutdown:
    """`SHUTDOWN_LOGGERS` here silenced (CRITICAL only) from `begin()`, the
    start of a local cluster's shutdown, to the exit of this context."""

    def __init__(self):
        self._levels: dict[str, int] = {}

    def begin(self) -> None:
        for name in SHUTDOWN_LOGGERS:
            logger = logging.getLogger(name)
            self._levels.setdefault(name, logger.level)
            logger.setLevel(max(logger.level, logging.CRITICAL))

    def __enter__(self) -> _QuietShutdown:
        return self

    def __exit__(self, *exc) -> None:
        gc.collect()        # asyncio logs a future's unretrieved error when it is collected
        for name, level in self._levels.items():
            logging.getLogger(name).setLevel(level)


async def _close_workers_now(cluster: LocalCluster) -> None:
    await asyncio.gather(*(nanny.close(timeout=INTERRUPT_CLOSE_S)
                           for nanny in list(cluster.workers.values())), return_exceptions=True)


def _remote_client(scheduler: str):
    """A Client of the existing scheduler at `scheduler` (a generator for
    `dask_client`); UsageError (one line) where it cannot connect."""
    try:
        client = Client(scheduler, timeout=CONNECT_TIMEOUT)
    except (OSError, TimeoutError, ValueError) as e:
        message = " ".join(str(e).split())
        raise UsageError(f"--scheduler {scheduler}: cannot connect ({message})") from None
    try:
        yield client
    finally:
        client.close()


# The option multiprocessing passes to its resource tracker process: the
# tracker, not this process, warns at shutdown about the semaphores of worker
# processes that Ctrl-C ended ("There appear to be 1 leaked semaphore
# objects"); it cleans them up either way, and the one line stays one line.
RESOURCE_TRACKER_WARNING = "ignore:resource_tracker:UserWarning"


def _quiet_resource_tracker() -> None:
    """Has the resource tracker that the local cluster starts ignore its
    leaked-objects warning (it takes this interpreter's -W options)."""
    if RESOURCE_TRACKER_WARNING not in sys.warnoptions:
        sys.warnoptions.append(RESOURCE_TRACKER_WARNING)


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, *, n_workers: int | None = None,
                dashboard: bool = True):
    """A Dask Client: connected to `scheduler`, or to a LocalCluster of
    `n_workers` processes (default one per core), one thread each, that is
    shut down on exit, quietly (see the module doc).  `dashboard`: serve
    the local cluster's dashboard (on a free port)."""
    if scheduler:
        with _no_sync_cancel_noise():
            yield from _remote_client(scheduler)
        return
    check_main_guarded()
    _quiet_resource_tracker()
    with contextlib.ExitStack() as stack:
        stack.enter_context(_no_sync_cancel_noise())
        stack.enter_context(_quiet_dask())
        quiet = stack.enter_context(_QuietShutdown())
        with dask.config.set({"distributed.scheduler.allowed-failures": LOCAL_ALLOWED_FAILURES,
                              "distributed.scheduler.worker-saturation": 1.0}):
            cluster = stack.enter_context(LocalCluster(
                n_workers=n_workers or default_workers(), threads_per_worker=1, processes=True,
                dashboard_address=":0" if dashboard else None,  # a free port: no clash
                silence_logs=WORKER_LOG_LEVEL))
        client = stack.enter_context(Client(cluster))
        stack.callback(quiet.begin)         # the first thing of the shutdown
        try:
            yield client
        except KeyboardInterrupt:
            # A worker in the middle of a point would finish it first (Drake
            # does not stop mid-run): stop every worker now.
            quiet.begin()
            cluster.sync(_close_workers_now, cluster)
            raise


def dashboard_link(client: Client, *, local: bool) -> str | None:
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
