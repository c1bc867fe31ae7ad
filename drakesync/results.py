"""What every engine returns: `Result`, its metrics, and result files.

A `Result` holds a run's samples as arrays shaped (time, robot, joint) and its
metrics (`compute_metrics`).  `write_result` writes `result.npz`,
`metrics.json` and, for a run with lost or late messages, the arrival
schedule `schedule.npz` (`drakesync.schedule`) under temporary names and renames them, so a result file is
either complete or absent.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import json
import math
import os
import shutil
import tempfile
import uuid
from pathlib import Path

import numpy as np

from drakesync.errors import SignalNotLogged, UsageError
from drakesync.scenario import Scenario, scenario_to_dict
from drakesync.schedule import SCHEDULE_FILE, Schedule

DIVERGENCE_RAD = 1e3      # a joint beyond this (or NaN) means diverged
CONVERGED_RAD = 1e-3      # both final errors below: converged
SETTLED_RAD = 0.01        # settling time: both errors stay below this
FINAL_WINDOW_S = 1.0      # final errors: max over the last second

# The per-robot signals a run can log, in the one order of the signal vector
# (`drakesync.diagram.SignalLayout`), the result files and the FMUs.
SIGNALS = ("q", "v", "e2", "tau")


class RunStatus(enum.StrEnum):
    """How a run ended (docs/specification.md, results and metrics)."""

    CONVERGED = "converged"     # both final errors below CONVERGED_RAD
    BOUNDED = "bounded"         # ran to the end without converging
    DIVERGED = "diverged"       # a joint passed DIVERGENCE_RAD (or NaN)
    FAILED = "failed"           # the run raised (a sweep point's record)


@dataclasses.dataclass
class Metrics:
    """What metrics.json holds besides the scenario (docs/specification.md,
    results and metrics).  Errors in rad, times in s; fields left None are
    not written where they are an engine's own (`ENGINE_FIELDS`)."""

    status: RunStatus
    final_tracking_error: float
    final_sync_error: float
    converged: bool
    settling_time_s: float | None
    diverged_at_s: float | None
    sim_time_s: float
    engine: str = ""              # a `scenario.Engine` value
    wall_time_s: float = 0.0      # advancing the run
    build_time_s: float = 0.0     # building the Diagram, kernels or library
    output_time_s: float | None = None      # exact, native: torques after the run
    generate_time_s: float | None = None    # native: code generation
    compile_time_s: float | None = None     # native: the compiler after it
    tables_time_s: float | None = None      # native: tables and ds_create
    cache_hit: bool | None = None           # native: library from the cache
    integrator: str | None = None           # native: method and steps per period

    ENGINE_FIELDS = ("output_time_s", "generate_time_s", "compile_time_s", "tables_time_s",
                     "cache_hit", "integrator")

    def to_dict(self) -> dict:
        """The JSON form (the status as its text)."""
        doc = dataclasses.asdict(self)
        doc["status"] = str(self.status)
        return {k: v for k, v in doc.items() if v is not None or k not in self.ENGINE_FIELDS}


@dataclasses.dataclass(frozen=True, eq=False)
class Result:
    """A run's samples and metrics.

    `arrays` holds what the run logged: t (T,) s and q_d (T, n) rad, and of
    the per-robot signals (T, N, n) the ones in `logged` (q rad, v rad/s, e2
    rad, tau N·m; a native run logs what `signals=` asks for, a sweep keeps
    none unless asked).  Reading a signal that was not logged raises
    `SignalNotLogged`.  `schedule` is the arrival schedule the run followed
    (None: no link scheduled).
    """

    scenario: Scenario
    metrics: Metrics
    arrays: dict[str, np.ndarray]
    schedule: Schedule | None = None

    @property
    def logged(self) -> tuple[str, ...]:
        """The per-robot signals this result holds, in SIGNALS order."""
        return tuple(k for k in SIGNALS if k in self.arrays)

    def _array(self, name: str) -> np.ndarray:
        try:
            return self.arrays[name]
        except KeyError:
            raise SignalNotLogged(f"{self.scenario.name}: this run did not log {name} (it logged"
                                  f" {', '.join(self.logged) or 'no samples'})") from None

    t = property(lambda self: self._array("t"), doc="(T,) s")
    q_d = property(lambda self: self._array("q_d"), doc="(T, n) rad")
    q = property(lambda self: self._array("q"), doc="(T, N, n) rad")
    v = property(lambda self: self._array("v"), doc="(T, N, n) rad/s")
    e2 = property(lambda self: self._array("e2"), doc="(T, N, n) rad (5)/(28)")
    tau = property(lambda self: self._array("tau"), doc="(T, N, n) N·m (7)")

    @property
    def status(self) -> RunStatus:
        return self.metrics.status


def make_result(*, scenario: Scenario, metrics: Metrics, t: np.ndarray, q_d: np.ndarray,
                signals: dict[str, np.ndarray | None], schedule: Schedule | None) -> Result:
    """A Result from an engine's arrays (a signal given as None was not
    logged)."""
    arrays = {"t": t, "q_d": q_d, **{k: a for k, a in signals.items() if a is not None}}
    return Result(scenario=scenario, metrics=metrics, arrays=arrays, schedule=schedule)


def tracking_error(q: np.ndarray, q_d: np.ndarray) -> np.ndarray:
    """max over robots and joints of |q_i − q_d|, (T,)."""
    return np.max(np.abs(q - q_d[:, None, :]), axis=(1, 2))


def sync_error(q: np.ndarray) -> np.ndarray:
    """max over pairs and joints of |q_i − q_j|, (T,)."""
    return np.max(q.max(axis=1) - q.min(axis=1), axis=1)


def compute_metrics(
    *, t: np.ndarray, q: np.ndarray, q_d: np.ndarray, diverged_at: float | None,
    sim_time: float | None = None, engine: str,
) -> Metrics:
    """The metrics of a run from its samples (timings 0 until the engine
    sets them).  `sim_time` (s): the time the engine simulated to, where it
    ran past the last logged sample (default: that sample's time)."""
    return metrics_from_errors(t=t, track=tracking_error(q, q_d), sync=sync_error(q),
                               diverged_at=diverged_at, sim_time=sim_time, engine=engine)


def metrics_from_errors(
    *, t: np.ndarray, track: np.ndarray, sync: np.ndarray, diverged_at: float | None,
    sim_time: float | None = None, engine: str,
) -> Metrics:
    """`compute_metrics` from the run's error curves (T,) rad: `track`
    (`tracking_error`) and `sync` (`sync_error`), as a batched engine
    computes them."""
    finite = np.isfinite(track) & np.isfinite(sync)
    window = t >= t[-1] - FINAL_WINDOW_S
    final_track = float(np.max(track[window])) if finite[window].all() else float("inf")
    final_sync = float(np.max(sync[window])) if finite[window].all() else float("inf")
    converged = diverged_at is None and final_track < CONVERGED_RAD and final_sync < CONVERGED_RAD
    above = np.flatnonzero(~finite | (track >= SETTLED_RAD) | (sync >= SETTLED_RAD))
    if diverged_at is not None or (len(above) and above[-1] == len(t) - 1):
        settling = None
    else:
        settling = float(t[above[-1] + 1]) if len(above) else float(t[0])
    if diverged_at is not None:
        status = RunStatus.DIVERGED
    else:
        status = RunStatus.CONVERGED if converged else RunStatus.BOUNDED
    return Metrics(
        status=status, final_tracking_error=final_track, final_sync_error=final_sync,
        converged=bool(converged), settling_time_s=as_written(settling),
        diverged_at_s=as_written(diverged_at),
        sim_time_s=as_written(t[-1] if sim_time is None or diverged_at is not None else sim_time),
        engine=str(engine))


def as_written(t: float | None) -> float | None:
    """A time on the run's grid (k·h, k·p: 706 × 0.01 = 7.0600000000000005)
    as a user writes it (7.06): rounded to 12 significant digits (None and
    non-finite times as they are)."""
    return t if t is None or not math.isfinite(t) else float(f"{float(t):.12g}")


def atomic_write(path: Path, write) -> None:
    """Calls write(tmp_path) then renames tmp_path to path."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; a result file is a normal file
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_output_place(path: str | Path, *, folder: bool, label: str = "") -> Path:
    """Raises UsageError (one line naming `label` (an option), the path and
    the reason) unless `path` can be written: a folder (`folder=True`) or a
    file, whose missing parents can be created.  Call it before any work
    starts."""
    path = Path(path)
    where = f"{label} {path}" if label else str(path)
    if folder and path.exists() and not path.is_dir():
        raise UsageError(f"{where}: is a file, not a folder")
    if not folder and path.is_dir():
        raise UsageError(f"{where}: is a folder; give a file name")
    probe = (path if folder else path.parent).absolute()
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise UsageError(f"{where}: cannot create it: {probe} is a file, not a folder")
    try:
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as e:
        raise UsageError(f"{where}: cannot write in {probe}: {e.strerror.lower()}") from None
    return path


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


# What a result folder may hold: the files drakesync writes there.
_RESULT_FILES = ("result.npz", "metrics.json", "*.png", "delay_*", "analysis")


def _is_result_folder(folder: Path) -> bool:
    return all(any(entry.match(pattern) for pattern in _RESULT_FILES) for entry in folder.iterdir())


@contextlib.contextmanager
def replaced_folder(out_dir: str | Path):
    """Yields a new empty folder beside `out_dir`; when the block completes
    it takes the place of `out_dir` as a whole (an earlier run's files do not
    survive beside the new ones, and two runs writing to the same place
    never mix: the last to finish wins).  On any failure or interrupt the new
    folder is removed and `out_dir` is left as it was.  An existing
    `out_dir` that holds other files than a run's is refused (UsageError)."""
    out_dir = Path(out_dir)
    if out_dir.is_dir() and not _is_result_folder(out_dir):
        raise UsageError(f"{out_dir}: holds files that are not a drakesync run's; give a new or"
                         " empty folder (or a result folder to replace)")
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(dir=out_dir.parent, prefix=f".{out_dir.name}."))
    try:
        yield staging
        os.chmod(staging, 0o777 & ~_umask())    # mkdtemp makes 0700
        _swap_into_place(staging, out_dir)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise


def _swap_into_place(staging: Path, out_dir: Path) -> None:
    """Renames `staging` to `out_dir`, moving an existing `out_dir` aside
    first and removing it after (retried where another run swaps too)."""
    for _ in range(10):
        old = out_dir.with_name(f".{out_dir.name}.old-{uuid.uuid4().hex[:8]}")
        with contextlib.suppress(FileNotFoundError):
            os.rename(out_dir, old)
        try:
            os.rename(staging, out_dir)
        except OSError:                 # another run put its folder there first
            shutil.rmtree(old, ignore_errors=True)
            continue
        if (old / "analysis").is_dir() and not (out_dir / "analysis").exists():
            os.rename(old / "analysis", out_dir / "analysis")   # `analyze` writes there
        shutil.rmtree(old, ignore_errors=True)
        return
    raise OSError(f"{out_dir}: could not put the new results in place")


def atomic_write_text(path: Path, text: str) -> None:
    """Writes a text file complete or not at all."""
    atomic_write(Path(path), lambda tmp: Path(tmp).write_text(text))


def metrics_document(result: Result, *, sweep: dict | None = None) -> dict:
    """metrics.json's content: the metrics and the scenario as run (and a
    sweep point's `sweep` section)."""
    doc = {**result.metrics.to_dict(), "scenario": scenario_to_dict(result.scenario)}
    return doc if sweep is None else {**doc, "sweep": sweep}


def write_result(result: Result, out_dir: str | Path, *, arrays: bool = True,
                 sweep: dict | None = None) -> None:
    """Writes DIR/result.npz (the logged arrays; not with arrays=False or
    none logged), DIR/metrics.json (with a sweep point's `sweep` section)
    and, where the run followed one, DIR/schedule.npz."""
    out_dir = Path(out_dir)
    if result.schedule is not None:
        atomic_write(out_dir / SCHEDULE_FILE, result.schedule.save)
    if arrays and result.arrays:
        def write_npz(tmp):
            with open(tmp, "wb") as f:
                np.savez(f, **result.arrays)
        atomic_write(out_dir / "result.npz", write_npz)
    document = metrics_document(result, sweep=sweep)
    atomic_write_text(out_dir / "metrics.json", json.dumps(document, indent=2) + "\n")


def summary_line(result: Result) -> str:
    m = result.metrics
    rtf = m.sim_time_s / m.wall_time_s if m.wall_time_s > 0 else float("inf")
    where = f" at t = {m.diverged_at_s:.2f} s" if m.diverged_at_s is not None else ""
    return (f"{result.scenario.name}: {m.status}{where}; final tracking error"
            f" {m.final_tracking_error:.3g} rad, sync error {m.final_sync_error:.3g} rad;"
            f" wall {m.wall_time_s:.2f} s, real-time factor {rtf:.1f}")


