"""Ctrl-C and SIGTERM at any instant of the command line: exit 130 or 143
with one line on stderr, no traceback.

The command runs as a subprocess in a session of its own (a signal to its
process group is what Ctrl-C on a terminal does).  The signal is sent at a
moment the test sees, not after a fixed sleep: a shared library of NumPy or
Drake mapped into the process (its import is running, inside `main`), the
C compiler started by a cold native build, a sweep's cluster up."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

pytestmark = pytest.mark.skipif(not Path("/proc/self/maps").is_file(), reason="needs Linux /proc")

WAIT_S = 180            # for a busy 2-core machine
STATUS = {signal.SIGINT: (130, "interrupted"), signal.SIGTERM: (143, "terminated")}


def _start(argv: list[str], **env) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "drakesync.cli", *argv], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            env={**os.environ, **env})


def _wait_until(proc: subprocess.Popen, seen) -> None:
    deadline = time.monotonic() + WAIT_S
    while not seen():
        assert proc.poll() is None, f"ended before the signal: {proc.stderr.read()}"
        assert time.monotonic() < deadline, "never got there"
        time.sleep(0.005)


def _mapped(proc: subprocess.Popen, library: str):
    def seen() -> bool:
        try:
            return library in Path(f"/proc/{proc.pid}/maps").read_text()
        except OSError:
            return False
    return seen


def _compiling(proc: subprocess.Popen):
    def seen() -> bool:
        try:
            return bool(psutil.Process(proc.pid).children())
        except psutil.Error:
            return False
    return seen


def _stopped_in_one_line(proc: subprocess.Popen, signum: int, *, group: bool = False) -> str:
    (os.killpg if group else os.kill)(proc.pid, signum)
    _, err = proc.communicate(timeout=WAIT_S)
    status, word = STATUS[signum]
    lines = err.strip().splitlines()
    assert proc.returncode == status and len(lines) == 1 and lines[0].startswith(f"drakesync: {word}"), err
    return lines[0]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("library", ["_multiarray_umath", "libdrake.so", "pydrake/multibody/plant"])
def test_signal_during_imports(library, signum, paper_yaml, tmp_path):
    """NumPy and Drake load while the arguments are read, Drake's multibody
    module once the command runs (it was an ImportError, "initialization
    failed")."""
    proc = _start(["simulate", str(paper_yaml), "--duration", "1", "--out", str(tmp_path / "run")])
    _wait_until(proc, _mapped(proc, library))
    _stopped_in_one_line(proc, signum)
    assert not (tmp_path / "run").exists()


def test_ctrl_c_while_a_cold_native_build_compiles(paper_yaml, tmp_path):
    proc = _start(["simulate", str(paper_yaml), "--engine", "native", "--duration", "1",
                   "--out", str(tmp_path / "run")], XDG_CACHE_HOME=str(tmp_path / "cache"))
    _wait_until(proc, _compiling(proc))
    _stopped_in_one_line(proc, signal.SIGINT, group=True)
    assert not (tmp_path / "run").exists()


def _until_line(proc: subprocess.Popen, words: str) -> list[str]:
    """stderr's lines up to the one holding `words`."""
    lines = []
    while not lines or words not in lines[-1]:
        line = proc.stderr.readline()
        assert line, f"ended before '{words}': {''.join(lines)}"
        lines.append(line)
    return lines


@pytest.mark.slow
def test_ctrl_c_to_a_sweep_in_its_first_points_is_one_line(paper_yaml, tmp_path):
    """Ctrl-C to the whole group (the workers too) while the first points
    run: one line, none of Dask's shutdown noise (CommClosedError from the
    workers, the scheduler's failed messages, distributed's sync-cancel
    error: 2 of 4 tries before).  tests/test_sweep.py checks the exit
    statuses after a completed point."""
    proc = _start(["sweep", str(paper_yaml), "--set", "communication.delay=0,0.5,1",
                   "--set", "simulation.duration=60", "--workers", "2", "--no-plots", "--no-margin",
                   "--out", str(tmp_path / "sweep")])
    _until_line(proc, "running on a local Dask cluster")
    line = _stopped_in_one_line(proc, signal.SIGINT, group=True)
    assert "run the same sweep again to resume" in line


@pytest.mark.parametrize("engine, signum", [("native", signal.SIGINT), ("native", signal.SIGTERM),
                                            ("exact", signal.SIGINT)])
def test_a_signal_stops_a_compiled_loop_within_a_second(engine, signum, paper_yaml, tmp_path):
    """Issue 23: a long run in C or Numba (ten days of simulated time,
    logged every second) heard a signal only when the loop returned (32 s
    later); the loop now returns every few thousand periods."""
    proc = _start(["simulate", str(paper_yaml), "--engine", engine, "--duration", "864000",
                   "--set", "simulation.log_period=1", "--no-plots", "--out", str(tmp_path / "run")],
                  DRAKESYNC_MAX_STEPS="1e9")
    _wait_until(proc, _running_a_loop(proc))
    time.sleep(1.0)                                  # well inside the loop (a whole run: a minute or more)
    sent = time.monotonic()
    _stopped_in_one_line(proc, signum)
    assert time.monotonic() - sent < 1.5
    assert not (tmp_path / "run").exists()


LOOP_CPU_S = 6.0        # CPU seconds past the imports, Numba's cache and the C library's load


def _running_a_loop(proc: subprocess.Popen):
    """The process has used LOOP_CPU_S of CPU: it is inside the run."""
    def seen() -> bool:
        try:
            times = psutil.Process(proc.pid).cpu_times()
        except psutil.Error:
            return False
        return times.user + times.system > LOOP_CPU_S
    return seen
