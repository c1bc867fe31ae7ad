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
import json
import os
import shutil
import tempfile
import uuid
from pathlib import Path

import numpy as np

from drakesync.errors import UsageError
from drakesync.scenario import Scenario, scenario_to_dict
from drakesync.schedule import SCHEDULE_FILE, Schedule

DIVERGENCE_RAD = 1e3      # a joint beyond this (or NaN) means diverged
CONVERGED_RAD = 1e-3      # both final errors below: converged
SETTLED_RAD = 0.01        # settling time: both errors stay below this
FINAL_WINDOW_S = 1.0      # final errors: max over the last second


@dataclasses.dataclass
class Result:
    """A run's samples (arrays are (time, robot, joint)) and metrics.

    t (T,) s; q (T, N, n) rad; v (T, N, n) rad/s; e2 (T, N, n) rad;
    tau (T, N, n) N·m; q_d (T, n) rad; `schedule` the arrival schedule
    the run followed (None: no link scheduled).
    """

    scenario: Scenario
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    e2: np.ndarray
    tau: np.ndarray
    q_d: np.ndarray
    metrics: dict
    schedule: Schedule | None = None

    @property
    def status(self) -> str:
        return self.metrics["status"]


def tracking_error(q: np.ndarray, q_d: np.ndarray) -> np.ndarray:
    """max over robots and joints of |q_i − q_d|, (T,)."""
    return np.max(np.abs(q - q_d[:, None, :]), axis=(1, 2))


def sync_error(q: np.ndarray) -> np.ndarray:
    """max over pairs and joints of |q_i − q_j|, (T,)."""
    return np.max(q.max(axis=1) - q.min(axis=1), axis=1)


def compute_metrics(
    *, t: np.ndarray, q: np.ndarray, q_d: np.ndarray, diverged_at: float | None,
    sim_time: float | None = None,
) -> dict:
    """The metrics of metrics.json (without timings and scenario).
    `sim_time` (s): the time the engine simulated to, where it ran past the
    last logged sample (default: that sample's time)."""
    track, sync = tracking_error(q, q_d), sync_error(q)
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
        status = "diverged"
    else:
        status = "converged" if converged else "bounded"
    return {
        "status": status,
        "final_tracking_error": final_track,
        "final_sync_error": final_sync,
        "converged": bool(converged),
        "settling_time_s": settling,
        "diverged_at_s": diverged_at,
        "sim_time_s": float(t[-1] if sim_time is None or diverged_at is not None else sim_time),
    }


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


def metrics_document(result: Result) -> dict:
    """metrics.json's content: the metrics and the scenario as run."""
    return {**result.metrics, "scenario": scenario_to_dict(result.scenario)}


def write_result(result: Result, out_dir: str | Path, *, arrays: bool = True) -> None:
    """Writes DIR/result.npz (unless arrays=False), DIR/metrics.json and,
    where the run followed one, DIR/schedule.npz."""
    out_dir = Path(out_dir)
    if result.schedule is not None:
        atomic_write(out_dir / SCHEDULE_FILE, result.schedule.save)
    if arrays:
        def write_npz(tmp):
            with open(tmp, "wb") as f:
                np.savez(f, t=result.t, q=result.q, v=result.v, e2=result.e2,
                         tau=result.tau, q_d=result.q_d)
        atomic_write(out_dir / "result.npz", write_npz)

    atomic_write_text(out_dir / "metrics.json", json.dumps(metrics_document(result), indent=2) + "\n")


def summary_line(result: Result) -> str:
    m = result.metrics
    rtf = m["sim_time_s"] / m["wall_time_s"] if m["wall_time_s"] > 0 else float("inf")
    where = f" at t = {m['diverged_at_s']:.2f} s" if m.get("diverged_at_s") is not None else ""
    return (f"{result.scenario.name}: {m['status']}{where}; final tracking error"
            f" {m['final_tracking_error']:.3g} rad, sync error {m['final_sync_error']:.3g} rad;"
            f" wall {m['wall_time_s']:.2f} s, real-time factor {rtf:.1f}")


