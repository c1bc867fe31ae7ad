"""The command line's promises: one-line errors with exit 2 for places that
cannot be written (checked before any work), options of another command,
bad values; a run's folder holds one run; SIGTERM and Ctrl-C leave nothing
half-written."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from paths import PAPER as PAPER_YAML
from paths import REPO_ROOT

from drakesync.cli import main
from drakesync.results import compute_metrics

PAPER = str(PAPER_YAML)
SHORT = ["--duration", "1"]


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.fixture
def a_file(tmp_path) -> Path:
    path = tmp_path / "plain.txt"
    path.write_text("not a folder\n")
    return path


OUTPUT_OPTIONS = {
    "simulate --out": lambda place: ["simulate", PAPER, *SHORT, "--out", place],
    "simulate --animate": lambda place: ["simulate", PAPER, *SHORT, "--animate", place + "/a.html"],
    "diagram --out": lambda place: ["diagram", PAPER, "--out", place],
    "analyze --out": lambda place: ["analyze", PAPER, "--out", place],
    "figures --out": lambda place: ["figures", PAPER, "--quick", "--out", place],
    "sweep --out": lambda place: ["sweep", PAPER, "--set", "communication.delay=0,0.5", "--out", place],
    "export-fmu -o": lambda place: ["export-fmu", PAPER, "-o", place + "/x.fmu"],
}


@pytest.mark.parametrize("command", list(OUTPUT_OPTIONS))
@pytest.mark.parametrize("where", ["inside a file", "/proc"])
def test_unwritable_output_place_is_one_line_before_any_work(command, where, a_file, capsys):
    place = str(a_file / "sub") if where == "inside a file" else "/proc/drakesync-test"
    start = time.perf_counter()
    assert main(OUTPUT_OPTIONS[command](place)) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("drakesync: error:") and command.split()[1] in line
    assert (str(a_file) if where == "inside a file" else "/proc") in line
    assert time.perf_counter() - start < 10            # refused before the work


@pytest.mark.parametrize("argv, words", [
    (["analyze", PAPER, "--delay", "1"], "drakesync analyze: error: unrecognized arguments: --delay"),
    (["diagram", PAPER, "--duration", "1"], "drakesync diagram: error: unrecognized arguments"),
    (["diagram", PAPER, "--depth", "-1"], "--depth -1: give a nesting depth of 0 or more"),
    (["simulate", PAPER, "--compare-delays", "a,b"], "--compare-delays a,b: expected numbers"),
    (["simulate", PAPER, "--compare-delays", "0,1", "--animate", "x.html"], "--animate records one run"),
])
def test_bad_options_are_one_line(argv, words, capsys):
    try:
        status = main(argv)
    except SystemExit as e:              # argparse's own errors
        status = e.code
    assert status == 2
    assert words in _one_line(capsys.readouterr().err)


def test_version(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.startswith("drakesync ")


def test_result_folder_holds_one_run(tmp_path, capsys):
    """--compare-delays into a folder that held a single run: the earlier
    run's files are gone, only the new delay_* folders remain."""
    out = tmp_path / "run"
    assert main(["simulate", PAPER, *SHORT, "--out", str(out), "--no-plots"]) == 0
    assert (out / "result.npz").is_file()
    assert main(["simulate", PAPER, *SHORT, "--compare-delays", "0,0.5", "--out", str(out),
                 "--no-plots"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["delay_0", "delay_0.5"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_folder_with_other_files_is_refused(tmp_path, capsys):
    (tmp_path / "thesis.tex").write_text("mine\n")
    assert main(["simulate", PAPER, *SHORT, "--out", str(tmp_path), "--no-plots"]) == 2
    assert "holds files that are not a drakesync run's" in _one_line(capsys.readouterr().err)
    assert (tmp_path / "thesis.tex").read_text() == "mine\n"


def _cli(*argv) -> list[str]:
    return [sys.executable, "-m", "drakesync.cli", *argv]


def test_two_runs_into_one_folder_never_mix(tmp_path):
    """Two simulate processes writing to the same --out: the folder holds
    one of the runs whole (its metrics are those of its samples)."""
    out = tmp_path / "run"
    procs = [subprocess.Popen(_cli("simulate", PAPER, "--duration", "1", "--delay", delay,
                                   "--out", str(out)), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for delay in ("0", "0.5")]
    for proc in procs:
        assert proc.wait(timeout=300) == 0, proc.stderr.read()
    doc = json.loads((out / "metrics.json").read_text())
    with np.load(out / "result.npz") as data:
        again = compute_metrics(t=data["t"], q=data["q"], q_d=data["q_d"], diverged_at=None, engine="diagram")
    assert again.final_sync_error == doc["final_sync_error"]
    assert {p.name for p in out.iterdir()} == {"result.npz", "metrics.json", "joints.png",
                                               "tracking_errors.png", "sync_errors.png"}
    assert not [p for p in tmp_path.iterdir() if p.name != "run"]


@pytest.mark.parametrize("signum, status, word", [(signal.SIGTERM, 143, "terminated"),
                                                  (signal.SIGINT, 130, "interrupted")])
def test_signal_mid_run_leaves_nothing_half_written(tmp_path, signum, status, word):
    out = tmp_path / "run"
    proc = subprocess.Popen(_cli("simulate", PAPER, "--duration", "200", "--out", str(out)),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(6)                     # past start-up, inside the run
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == status, err
    assert _one_line(err) == f"drakesync: {word}"
    assert list(tmp_path.iterdir()) == []           # no folder, no hidden temporary file


@pytest.mark.parametrize("name, value", [
    ("DRAKESYNC_MAX_STEPS", "inf"), ("DRAKESYNC_MAX_STEPS", "1e400"), ("DRAKESYNC_MAX_STEPS", "-5"),
    ("DRAKESYNC_MAX_STEPS", "0.5"), ("DRAKESYNC_MEMORY_LIMIT", "1e400"), ("DRAKESYNC_MEMORY_LIMIT", "-5"),
    ("DRAKESYNC_MEMORY_LIMIT", "0.5"),
])
def test_limit_variable_that_is_no_limit_is_refused_naming_it(name, value, paper_yaml, tmp_path,
                                                               monkeypatch, capsys):
    """The variable itself is refused (it was an OverflowError, or every run
    refused "past the limit of -5")."""
    monkeypatch.setenv(name, value)
    assert main(["simulate", str(paper_yaml), *SHORT, "--out", str(tmp_path / "run")]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith(f"drakesync: error: {name}={value}: ") and "expected" in line
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("value, words", [('gcc "', "No closing quotation"), ("true", "wrote no")])
def test_cc_that_is_no_compiler_is_one_line_naming_it(value, words, paper_yaml, tmp_path, monkeypatch,
                                                       capsys):
    monkeypatch.setenv("CC", value)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    assert main(["simulate", str(paper_yaml), *SHORT, "--engine", "native", "--out",
                 str(tmp_path / "run")]) == 2
    line = _one_line(capsys.readouterr().err)
    assert f"CC={value}" in line and words in line


def test_figures_skip_the_scene_when_chromium_crashes(paper_yaml, tmp_path, monkeypatch, capsys):
    """A Chromium killed by a signal (SIGTRAP, exit -5, as under a memory
    cap) is as no Chromium: scene.png skipped with a note."""
    fake = tmp_path / "bin" / "chromium"
    fake.parent.mkdir()
    fake.write_text("#!/bin/sh\necho 'Received signal 5' >&2\nkill -TRAP $$\n")
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", f"{fake.parent}:{os.environ['PATH']}")
    out = tmp_path / "figures"
    assert main(["figures", str(paper_yaml), "--duration", "0.3", "--out", str(out)]) == 0
    (note,) = [line for line in capsys.readouterr().err.splitlines() if "scene.png" in line]
    assert note.startswith("drakesync: warning: skipped scene.png:") and "SIGTRAP (exit -5)" in note
    assert (out / "fig04_joints.png").is_file() and not (out / "scene.png").exists()


def test_native_source_writes_one_unit_that_compiles(tmp_path):
    """`native-source` writes the generated arms' code and the core (core.c
    then driver.c) as one translation unit, with no path of this machine."""
    import shutil
    assert main(["native-source", PAPER, "-o", str(tmp_path)]) == 0
    source = tmp_path / "paper_native.c"
    text = source.read_text()
    assert "ds_create" in text and "arm_terms" in text and str(REPO_ROOT) not in text
    if shutil.which("cc"):
        run = subprocess.run(["cc", "-fsyntax-only", "-Wall", str(source)], capture_output=True, text=True)
        assert run.returncode == 0, run.stderr[:2000]
