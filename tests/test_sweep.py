"""Sweeps on Dask (issue 6): the grid, the local cluster against an external
scheduler, resume after Ctrl-C, statuses, bad --set.

Points use the exact engine where it applies (fast) and short durations;
clusters, schedulers and workers started here are always shut down.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from paths import PAPER, REPO_ROOT

from drakesync import cli
from drakesync.errors import UsageError
from drakesync.sweep import (
    RESTART_EVENT,
    Fault,
    cell_edges,
    dask_client,
    make_grid,
    parse_axes,
    parse_axis,
    pictures,
    plot_sweep,
    read_csv,
    run_sweep,
)

RING5 = REPO_ROOT / "diagrams" / "ring5.yaml"
BIN = Path(sys.executable).parent
PHYSICS = ("status", "final_tracking_error", "final_sync_error", "settling_time_s",
           "diverged_at_s")


@pytest.fixture(scope="module")
def client():
    """One LocalCluster (two worker processes) shared by the tests."""
    with dask_client(n_workers=2, dashboard=False) as c:
        yield c


def _by_point(rows):
    return {row["point"]: row for row in rows}


def _same_physics(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for point in a:
        ra, rb = a[point], b[point]
        assert ra["engine"] == rb["engine"], point
        for column in PHYSICS:
            if column == "status" or ra[column] == "" or rb[column] == "":
                assert ra[column] == rb[column], (point, column)
            else:
                assert math.isclose(float(ra[column]), float(rb[column]), rel_tol=0,
                                    abs_tol=1e-12), (point, column, ra[column], rb[column])


# ---------------------------------------------------------------------------
# --set parsing and validation (nothing starts)


def test_axis_values():
    assert parse_axis("communication.delay=0:2:0.1").values == tuple(
        round(0.1 * k, 12) for k in range(21))
    assert parse_axis("communication.delay=0:1:0.25").values == (0.0, 0.25, 0.5, 0.75, 1.0)
    assert parse_axis("gains.lambda=0.5,1,2").values == (0.5, 1, 2)
    assert parse_axis("communication.model=paper,local").values == ("paper", "local")
    weights = parse_axis("network.weights=[[0,1],[1,0]],[[0,2],[2,0]]").values
    assert weights == ([[0, 1], [1, 0]], [[0, 2], [2, 0]])
    with pytest.raises(UsageError, match="given twice"):
        parse_axes(["gains.lambda=1", "gains.lambda=2"])


@pytest.mark.parametrize("item, expected", [
    ("communication.delai=0,0.5", "communication.delai: unknown key path"),
    ("gains.lambda=1,abc", "gains.lambda: expected a number"),
    ("communication.delay=1:0:0.5", "is empty"),
    ("communication.delay=0:1:0", "is empty"),
    ("communication.delay=0:x:0.5", "not start:stop:step with numbers"),
    ("communication.delay=0,,1", "empty value"),
    ("communication.delay", "expected PATH=VALUES"),
    ("communication.delay=0.005", "not a whole number of communication periods"),
])
def test_bad_set_is_one_line_exit_2(tmp_path, capsys, item, expected):
    out = tmp_path / "sweep"
    rc = cli.main(["sweep", str(PAPER), "--set", "simulation.duration=1", "--set", item,
                   "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("drakesync: error: "), err
    assert expected in err
    assert not out.exists()


# ---------------------------------------------------------------------------
# The local cluster and an external scheduler give the same rows


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def _external_cluster():
    """`dask scheduler` and `dask worker` (two processes) on loopback;
    yields the scheduler's address, stops both on exit."""
    from distributed import Client
    address = f"tcp://127.0.0.1:{_free_port()}"
    port = address.rsplit(":", 1)[1]
    # The scheduler settings the README recommends for sweeps.
    env = {**os.environ, "DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION": "1.0",
           "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "1"}
    procs = [subprocess.Popen(
        [str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", port,
         "--no-dashboard", "--idle-timeout", "300s"], env=env,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)]
    try:
        procs.append(subprocess.Popen(
            [str(BIN / "dask"), "worker", address, "--nworkers", "2", "--nthreads", "1",
             "--host", "127.0.0.1", "--no-dashboard", "--death-timeout", "60s"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
        with Client(address, timeout="60s") as c:
            c.wait_for_workers(2, timeout=90)
        yield address
    finally:
        for proc in reversed(procs):          # workers first, then the scheduler
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)


@pytest.fixture
def external_scheduler():
    with _external_cluster() as address:
        yield address


@pytest.mark.slow
def test_local_cluster_and_scheduler_agree(tmp_path, client, external_scheduler, capsys):
    """The same Monte Carlo sweep (seeds in chunks, each chunk one engine
    call) on a LocalCluster (the one `dask_client` makes without
    --scheduler) and, through the command line, on a `dask scheduler` with
    two `dask worker` processes started here: the same rows.  Then Diagram
    points with --restart-after 1 replace the worker processes."""
    grid = ["communication.loss=0,0.5", "communication.jitter=0,3", "communication.seed=1:8:1",
            "simulation.duration=3"]
    local, remote = tmp_path / "local", tmp_path / "remote"
    run_sweep(PAPER, parse_axes(grid), local, client=client, plots=False)
    command = ["sweep", str(PAPER), "--out", str(remote), "--no-margin",
               "--scheduler", external_scheduler]
    for item in grid:
        command += ["--set", item]
    assert cli.main(command) == 0
    out, err = capsys.readouterr()
    assert f"running on {external_scheduler} (2 workers)" in err
    assert "25 points" in out           # loss 0 without jitter: one run, not 8
    a, b = _by_point(read_csv(local / "sweep.csv")), _by_point(read_csv(remote / "sweep.csv"))
    assert len(a) == 25
    _same_physics(a, b)
    assert {r["engine"] for r in a.values()} == {"exact"}
    assert len({r["final_sync_error"] for r in a.values()}) == 25
    assert 2 <= len(list(remote.glob("runs/chunk-*.parquet"))) < 25
    assert not [p for p in remote.glob("runs/*") if p.is_dir()]     # no folder per point
    assert (remote / "fraction_converged_heatmap.png").stat().st_size > 0

    # --restart-after 1: worker processes were replaced after a Diagram point.
    command = ["sweep", str(PAPER), "--out", str(tmp_path / "diagram"), "--no-plots",
               "--scheduler", external_scheduler, "--restart-after", "1",
               "--set", "simulation.engine=diagram", "--set", "simulation.duration=0.5",
               "--set", "gains.lambda=1,2,3"]
    assert cli.main(command) == 0
    from distributed import Client
    with Client(external_scheduler, timeout="30s") as c:
        restarts = c.get_events(RESTART_EVENT)
    assert len(restarts) >= 1
    assert all(event["runs"] >= 1 for _, event in restarts)


# ---------------------------------------------------------------------------
# Resume after Ctrl-C


def test_resume_runs_only_missing_points(tmp_path, client):
    out = tmp_path / "resume"
    # 3 s points: long enough that the interrupt lands while points remain.
    grid = ["simulation.engine=diagram", "simulation.duration=3",
            "communication.delay=0,0.5,1", "gains.lambda=1,2"]
    address = client.scheduler.address
    command = [str(BIN / "drakesync"), "sweep", str(PAPER), "--out", str(out),
               "--scheduler", address, "--no-plots"]
    for item in grid:
        command += ["--set", item]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        deadline = time.monotonic() + 120
        while not list(out.glob("runs/chunk-*.parquet")):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no point completed"
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    assert "interrupted" in stdout + stderr
    done = {row["point"] for row in read_csv(out / "sweep.csv")}
    tables = {p: p.stat().st_mtime_ns for p in out.glob("runs/chunk-*.parquet")}
    assert 1 <= len(done) < 6 and len(tables) == len(done)      # a Diagram point per chunk

    summary = run_sweep(PAPER, parse_axes(grid), out, client=client, plots=False)
    assert (summary.total, summary.skipped, summary.ran) == (6, len(done), 6 - len(done))
    for path, mtime in tables.items():                  # written once, never again
        assert path.stat().st_mtime_ns == mtime
    assert len(list(out.glob("runs/chunk-*.parquet"))) == 6
    rows = read_csv(out / "sweep.csv")
    assert len(rows) == 6 and all(r["engine"] == "diagram" for r in rows)
    # A third run has nothing left to do and starts no cluster.
    again = run_sweep(PAPER, parse_axes(grid), out, plots=False)
    assert (again.skipped, again.ran) == (6, 0)
    _same_physics(_by_point(rows), _by_point(read_csv(out / "sweep.csv")))


# ---------------------------------------------------------------------------
# Statuses: diverged is a result; a raising run and a dying worker are failures


def test_diverged_and_failed_points(tmp_path, client):
    # τ = 1.5 s with Λ = 0.5 is past the exact delay margin (about 0.91 s):
    # the network diverges within the 30 s.
    faults = [Fault("raise", "communication.delay", 1), Fault("exit", "communication.delay", 0.25)]
    axes = parse_axes(["communication.delay=0.25,0.5,1,1.5", "gains.lambda=0.5"])
    summary = run_sweep(PAPER, axes, tmp_path / "s", client=client, plots=True, faults=faults)
    rows = {float(r["communication.delay"]): r for r in read_csv(tmp_path / "s" / "sweep.csv")}
    assert len(rows) == 4
    assert rows[0.5]["status"] in ("converged", "bounded") and rows[0.5]["error"] == ""
    assert rows[1.5]["status"] == "diverged" and rows[1.5]["error"] == ""
    assert float(rows[1.5]["diverged_at_s"]) > 0
    assert rows[1.0]["status"] == "failed"
    assert "RuntimeError: injected fault" in rows[1.0]["error"]
    assert rows[0.25]["status"] == "failed"
    assert "worker running this point died" in rows[0.25]["error"]
    assert summary.statuses["failed"] == 2
    failed = json.loads((tmp_path / "s" / "runs" / rows[1.0]["point"] / "failed.json")
                        .read_text())
    assert failed["status"] == "failed" and "Traceback" in failed["detail"]
    assert (tmp_path / "s" / "sync_error.png").stat().st_size > 0

    # A failed point is not complete: the next run retries it (and only it).
    again = run_sweep(PAPER, axes, tmp_path / "s", client=client, plots=False)
    assert (again.skipped, again.ran) == (2, 2)
    assert "failed" not in again.statuses


def test_model_that_fails_to_build_is_failed(tmp_path, capsys):
    """A legit run-time error: the model file exists (so the scenario is
    valid) but Drake cannot parse it.  Through the command line on its own
    local cluster (one worker), with --keep-results."""
    (tmp_path / "broken.urdf").write_text("<robot name='arm'><link name='a'>\n")
    text = PAPER.read_text()
    for k, q0 in enumerate(("[2.5, 2.5]", "[-2.0, -2.0]", "[1.5, 1.5]")):
        text = text.replace(f"{{name: robot{k + 1}, q0: {q0}}}",
                            f"{{name: robot{k + 1}, q0: {q0}, model: broken.urdf}}")
    assert text.count("broken.urdf") == 3
    (tmp_path / "broken.yaml").write_text(text)
    out = tmp_path / "s"
    assert cli.main(["sweep", str(tmp_path / "broken.yaml"), "--set", "communication.delay=0.5",
                     "--out", str(out), "--workers", "1", "--keep-results"]) == 0
    assert "running on a local Dask cluster (1 workers)" in capsys.readouterr().err
    (row,) = read_csv(out / "sweep.csv")
    assert row["status"] == "failed" and row["engine"] == "diagram"
    assert row["error"] and "\n" not in row["error"]
    assert (out / "runs" / row["point"] / "failed.json").is_file()
    assert not (out / "runs" / row["point"] / "metrics.json").exists()


# ---------------------------------------------------------------------------
# Hardening (issue 12): refused before anything runs; Ctrl-C and SIGTERM


def _one_error_line(err: str) -> str:
    assert err.count("\n") == 1 and err.startswith("drakesync: error: "), err
    return err


def test_uniform_delay_sweep_of_link_delays_is_refused(tmp_path, capsys, client):
    """ring5 sets every link's delay: a delay sweep over it would give
    identical runs under different labels.  The fix the line names (drop
    link_delays with an explicit null) runs the sweep."""
    out = tmp_path / "ring"
    delays = "communication.delay=0.1,1.5"
    assert cli.main(["sweep", str(RING5), "--set", delays, "--out", str(out)]) == 2
    err = _one_error_line(capsys.readouterr().err)
    assert "link_delays" in err and "communication.delay" in err
    assert not out.exists()
    fix = err.rsplit("--set ", 1)[1].strip()
    assert fix == "communication.link_delays=null"
    grid = [fix, delays, "simulation.duration=4"]
    run_sweep(RING5, parse_axes(grid), out, client=client, plots=False)
    rows = {float(r["communication.delay"]): r for r in read_csv(out / "sweep.csv")}
    assert set(rows) == {0.1, 1.5} and all(r["communication.link_delays"] == "null" for r in rows.values())
    # Each row ran its own uniform delay: 1.5 s on every link ends far less synchronised.
    assert float(rows[1.5]["final_sync_error"]) > 10 * float(rows[0.1]["final_sync_error"])


@pytest.mark.parametrize("where", ["inside a file", "/proc"])
def test_output_place_that_cannot_be_written(tmp_path, capsys, where):
    (tmp_path / "file").write_text("")
    out = tmp_path / "file" / "sweep" if where == "inside a file" else Path("/proc/drakesync-sweep")
    assert cli.main(["sweep", str(PAPER), "--set", "communication.delay=0,0.5",
                     "--out", str(out)]) == 2
    assert str(out) in _one_error_line(capsys.readouterr().err)
    # From Python too, before a cluster starts.
    with pytest.raises(UsageError, match="cannot (write|create)"):
        run_sweep(PAPER, parse_axes(["communication.delay=0,0.5"]), out)


def test_heatmap_delay_axis_starts_at_zero(tmp_path, monkeypatch):
    assert list(cell_edges([0.0, 0.5, 1.0], floor=0.0)) == [0.0, 0.25, 0.75, 1.25]
    assert list(cell_edges([-1.0, 1.0])) == [-2.0, 0.0, 2.0]
    axes = parse_axes(["communication.delay=0,0.25,0.5", "gains.lambda=1,2"])
    points = make_grid(PAPER, axes)
    docs = {p.index: {"status": "converged", "final_sync_error": 1e-4 * (1 + p.index)}
            for p in points}
    figures = []
    monkeypatch.setattr(pictures, "save_figure", lambda fig, path: figures.append(fig) or path)
    plot_sweep(points, docs, axes, tmp_path, margin=False)
    (fig,) = figures
    assert fig.axes[0].get_xlim() == (0.0, 0.625)
    assert fig.axes[0].get_ylim() == (0.5, 2.5)


README_SNIPPET = """\
from drakesync.sweep import parse_axes, run_sweep
summary = run_sweep({scenario!r},
                    parse_axes(["communication.delay=0:1.5:0.25", "gains.lambda=1,2"]),
                    "sweeps/paper", n_workers=4)   # or scheduler=..., or client=...
print(summary.statuses, summary.csv_path)
"""


def test_unguarded_sweep_script_is_refused(tmp_path):
    """The README's snippet saved as a script without the __main__ guard:
    one error saying what to do, before any cluster (whose spawned workers
    would run the script again) starts."""
    script = tmp_path / "sweep_script.py"
    script.write_text(README_SNIPPET.format(scenario=str(PAPER)))
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 1
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("drakesync.errors.UsageError: sweep_script.py, line 2:")
    assert 'if __name__ == "__main__":' in last
    assert proc.stderr.count("drakesync.errors.UsageError:") == 1 and proc.stdout == ""
    assert not (tmp_path / "sweeps").exists()


def test_guarded_sweep_script_passes_the_check(tmp_path):
    script = tmp_path / "guarded.py"
    script.write_text("from drakesync.sweep.cluster import check_main_guarded\n\n\n"
                      "def main():\n    check_main_guarded()\n    print('ok')\n\n\n"
                      "if __name__ == '__main__':\n    main()\n")
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=120)
    assert (proc.returncode, proc.stdout) == (0, "ok\n"), proc.stderr


@pytest.mark.parametrize("signum, group", [
    (signal.SIGINT, True),      # Ctrl-C on a terminal: every process of the group
    (signal.SIGTERM, False),
])
def test_interrupt_ends_the_sweep_at_once(tmp_path, signum, group):
    """A local cluster sweep stopped after its first point: exit within 5 s
    with 128 + the signal (130 for Ctrl-C, 143 for SIGTERM, as the README
    says), one line (points done, rerunning resumes), no traceback."""
    out = tmp_path / "s"
    command = [str(BIN / "drakesync"), *([] if group else ["-q"]), "sweep", str(PAPER),
               "--out", str(out), "--workers", "1", "--no-plots",
               "--set", "simulation.engine=diagram", "--set", "simulation.duration=3",
               "--set", "communication.delay=0,0.5,1"]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 180
        while not list(out.glob("runs/chunk-*.parquet")):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no point completed"
            time.sleep(0.05)
        sent = time.monotonic()
        os.killpg(proc.pid, signum) if group else proc.send_signal(signum)
        stdout, stderr = proc.communicate(timeout=60)
        elapsed = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 128 + signum, stderr
    assert elapsed < 5.0
    assert "Traceback" not in stderr and stdout == ""
    lines = stderr.splitlines()
    assert all(line.startswith("drakesync: ") for line in lines), stderr
    if not group:
        assert len(lines) == 1, stderr      # -q: that line only
    assert lines[-1].startswith("drakesync: interrupted: " if signum == signal.SIGINT
                                else "drakesync: terminated: ")
    assert "of 3 points done" in lines[-1] and "again to resume" in lines[-1]
    assert len(read_csv(out / "sweep.csv")) >= 1


@pytest.mark.slow
def test_more_workers_than_cores_start_and_shut_down_quietly(tmp_path):
    """Issue 23: `--workers 10` on 2 cores printed distributed's
    CommClosedError tracebacks as the workers stopped (not reproduced since
    the workers' logs are silenced; this holds it)."""
    run = subprocess.run([str(BIN / "drakesync"), "sweep", str(PAPER), "--workers", "10", "--no-plots",
                          "--out", str(tmp_path / "s"), "--set", "simulation.engine=exact",
                          "--set", "simulation.duration=1", "--set", "communication.delay=0:0.7:0.1"],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "Traceback" not in run.stderr and "CommClosedError" not in run.stderr, run.stderr[-3000:]
    assert len(read_csv(tmp_path / "s" / "sweep.csv")) == 8
