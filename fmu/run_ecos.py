"""Runs a drakesync FMU (FMI 2 or 3) in ecos, a C++ command-line master (the
`ecos` program inside the ecospy wheel): no Python in the master's process.

    python fmu/run_ecos.py paper.fmu [--stop-time 2] [--step 0.01]

The FMU's binary loads libpython itself and takes drake from the Python
environment named in $DRAKESYNC_FMU_PYTHON (here: this script's, when the
variable is unset); no LD_PRELOAD.  ecos needs Debian's libtbb12, and the
wheel ships its programs without x bits (this script sets them).  It writes
its CSV (6 decimals) into a temporary folder; the script prints time and
every `robotK.q[j]` at each communication point k·step as CSV.  The ecos
command line takes no start values (an SSP parameter set would).
"""

from __future__ import annotations

import csv
import importlib.util
import os
import stat
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from common import fail, parse_arguments, print_csv, q_names

MIN_STEPS = 10


def ecos_program() -> Path:
    """ecospy's `ecos`, made executable; RuntimeError naming what is missing."""
    spec = importlib.util.find_spec("ecospy")
    if spec is None:
        raise RuntimeError("ecospy is not installed (pip install ecospy)")
    ecos = Path(spec.origin).parent / "binaries" / "ecos"
    for program in (ecos, ecos.with_name("proxyfmu")):
        if program.is_file() and not os.access(program, os.X_OK):
            program.chmod(program.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
    libraries = subprocess.run(["ldd", str(ecos)], capture_output=True, text=True).stdout
    missing = [line.split()[0] for line in libraries.splitlines() if "not found" in line]
    if missing:
        raise RuntimeError(f"ecos needs {', '.join(missing)} (Debian: apt-get install libtbb12)")
    return ecos


def ecos_csv(path: str | Path, *, stop_time: float, step: float) -> list[list[str]]:
    """`ecos simulate` of an FMU or an SSP at `path` up to stop_time with a
    step (s): the CSV it writes (6 decimals), as rows of stripped cells,
    the header first; RuntimeError with ecos's last line where it fails."""
    if round(stop_time / step) < MIN_STEPS:
        raise RuntimeError(f"ecos needs at least {MIN_STEPS} steps (ecospy 0.7.2's progress report divides"
                           " by steps // 10: a floating-point exception)")
    # ecos adds up its steps and stops once the sum passes stopTime: at
    # stopTime itself it would drop the last point where rounding puts the sum
    # a hair past it (30 × 0.01 s = 0.30000000000000004), hence half a step more.
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    env.setdefault("DRAKESYNC_FMU_PYTHON", sys.prefix)
    with tempfile.TemporaryDirectory(prefix="drakesync_ecos_") as folder:
        done = subprocess.run([str(ecos_program()), "simulate", "--path", str(Path(path).absolute()),
                               "--stopTime", repr(stop_time + step / 2), "--stepSize", repr(step)],
                              capture_output=True, text=True, cwd=folder, env=env)
        tables = list(Path(folder).glob("*.csv"))
        if done.returncode != 0 or len(tables) != 1:
            last = (done.stderr.strip() or done.stdout.strip() or "no output").splitlines()[-1]
            raise RuntimeError(f"ecos exited {done.returncode}: {last}")
        with tables[0].open() as f:
            return [[cell.strip() for cell in row] for row in csv.reader(f)]


def run(fmu: str | Path, *, stop_time: float, step: float) -> tuple[np.ndarray, np.ndarray]:
    """(t (K,), q (K, N·n)) at t = k·step, k = 1..K (s, rad; 6 decimals);
    RuntimeError with ecos's last line where it fails."""
    names = q_names(fmu)
    rows = ecos_csv(fmu, stop_time=stop_time, step=step)
    header = rows[0]
    columns = [header.index("time")] + [next(k for k, h in enumerate(header) if h.endswith(f"::{name}[REAL]"))
                                        for name in names]
    data = np.array([[float(row[k]) for k in columns] for row in rows[1:]])
    later = data[:, 0] > 0.0
    return data[later, 0], data[later, 1:]


if __name__ == "__main__":
    args = parse_arguments(__doc__.splitlines()[0], start_values=False)
    try:
        result = run(args.fmu, stop_time=args.stop_time, step=args.step)
    except RuntimeError as e:
        fail(str(e))
    print_csv(*result, q_names(args.fmu))
