"""The example scripts of fmu/ (run_fmpy.py, run_libcosim.py, run_ecos.py,
results_table.py): each master's script prints the direct run's q at every
communication point, and the README's results table is made by one command.

FMUs of diagrams/paper.yaml at accuracy 1e-4, built once per module; runs
are 0.3 s long except the table's (3 s)."""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from paths import PAPER, REPO_ROOT

pytest.importorskip("fmpy")
pytest.importorskip("pythonfmu")
pytest.importorskip("pythonfmu3")


EXAMPLES = REPO_ROOT / "fmu"
EXPORT = {"simulation.integrator.accuracy": 1e-4}   # as the `fmus` fixture (conftest.py)


@pytest.fixture(scope="module")
def examples():
    """fmu/'s modules (common, run_*, results_table), imported from there."""
    sys.path.insert(0, str(EXAMPLES))
    try:
        yield {name: importlib.import_module(name)
               for name in ("common", "run_fmpy", "run_libcosim", "run_ecos", "results_table")}
    finally:
        sys.path.remove(str(EXAMPLES))




def _script(name: str, *args: str, cwd: Path) -> tuple[np.ndarray, np.ndarray]:
    """Runs fmu/<name> from another folder; its CSV as (t (K,), q (K, 6))."""
    run = subprocess.run([sys.executable, str(EXAMPLES / name), *args], capture_output=True, text=True,
                         cwd=cwd, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    lines = run.stdout.strip().splitlines()
    assert lines[0].split(",") == ["time"] + [f"robot{i}.q[{j}]" for i in (1, 2, 3) for j in (1, 2)]
    data = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
    return data[:, 0], data[:, 1:]


@pytest.mark.parametrize("script, fmi, step, bound", [
    ("run_fmpy.py", 2, 0.01, 0.0), ("run_fmpy.py", 3, 0.015, 0.0),
    ("run_libcosim.py", 2, 0.015, 1e-14),          # integer-nanosecond communication points
    ("run_ecos.py", 2, 0.01, 5e-7), ("run_ecos.py", 3, 0.01, 5e-7)])   # ecos's CSV: 6 decimals
def test_each_master_script_gives_the_direct_run(examples, fmus, tmp_path, script, fmi, step, bound):
    if script == "run_ecos.py":
        try:
            examples["run_ecos"].ecos_program()
        except RuntimeError as e:
            pytest.skip(str(e))
    t, q = _script(script, str(fmus[fmi]), "--stop-time", "0.3", "--step", str(step), cwd=tmp_path)
    t_ref, q_ref = examples["common"].direct_q(PAPER, stop_time=0.3, step=step, overrides=EXPORT)
    assert np.allclose(t, t_ref, rtol=0, atol=1e-12)
    assert np.max(np.abs(q - q_ref)) <= bound


def test_start_values_reach_the_fmu(examples, fmus, tmp_path):
    _, q = _script("run_fmpy.py", str(fmus[2]), "--stop-time", "0.3", "--set", "gains.lambda=1.5",
                   cwd=tmp_path)
    _, q_ref = examples["common"].direct_q(PAPER, stop_time=0.3, step=0.01,
                                           overrides={**EXPORT, "gains.lambda": 1.5})
    _, q_default = examples["common"].direct_q(PAPER, stop_time=0.3, step=0.01, overrides=EXPORT)
    assert np.max(np.abs(q - q_ref)) == 0.0 and np.max(np.abs(q - q_default)) > 1e-6


def test_ecos_script_refuses_fewer_than_ten_steps_in_one_line(examples, fmus, tmp_path):
    run = subprocess.run([sys.executable, str(EXAMPLES / "run_ecos.py"), str(fmus[2]), "--stop-time", "0.05"],
                         capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert run.returncode == 1
    assert run.stderr.strip().splitlines() == [
        "run_ecos.py: ecos needs at least 10 steps (ecospy 0.7.2's progress report divides by steps // 10:"
        " a floating-point exception)"]


@pytest.mark.slow
def test_results_table_is_one_command(examples, tmp_path):
    """results_table.table: every master × FMI row, fmpy exact, ecos to its
    CSV's 6 decimals, the cells a master cannot run say why."""
    text = examples["results_table"].table(PAPER, stop_time=3.0, folder=tmp_path)
    rows = [[cell.strip() for cell in line.strip("|").split("|")] for line in text.splitlines()[2:]]
    assert [row[:2] for row in rows] == [[m, f] for m in ("fmpy", "libcosim", "ecos") for f in ("2", "3")]
    assert rows[0][2:] == rows[1][2:] == ["0.0e+00"] * 3
    assert rows[3][2:] == ["n/a: libcosimpy 0.0.6 runs FMI 2 only"] * 3
    assert float(rows[2][2]) < 1e-14
    assert [float(x) < 6e-7 for x in rows[4][2:4] + rows[5][2:4]] == [True] * 4
    assert rows[4][4].startswith("failed: ecos needs at least 10 steps")      # 6 steps of 0.5 s
