"""Builds one container FMU from an SSP of `drakesync export-ssp` with
fmu-manipulation-toolbox's `fmucontainer -container NAME.ssp:h` and runs it
in fmpy; prints time and every `robotK.q[j]` at each communication point
t_k = k h as CSV.

    python fmu/run_ssp_container.py paper.ssp [--stop-time 30]

The container steps its FMUs in parallel with one exchange per step (its
default mode), as the SSP runners do.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from common import c_output_to_stderr
from ssp_common import parse_arguments, print_csv, q_names, step_of


def fmucontainer() -> Path:
    """The fmucontainer program beside this Python; RuntimeError if missing."""
    program = Path(sys.executable).parent / "fmucontainer"
    if not program.is_file():
        raise RuntimeError("fmucontainer is not installed (pip install fmu-manipulation-toolbox)")
    return program


def build(ssp: str | Path, folder: Path) -> Path:
    """The container FMU of the SSP, built in folder."""
    h = step_of(ssp)
    shutil.copy(ssp, folder / Path(ssp).name)
    done = subprocess.run([str(fmucontainer()), "-container", f"{Path(ssp).name}:{h!r}"], cwd=folder,
                          capture_output=True, text=True)
    fmu = folder / f"{Path(ssp).stem}.fmu"
    if done.returncode != 0 or not fmu.is_file():
        raise RuntimeError(f"fmucontainer exited {done.returncode}: {(done.stderr or done.stdout)[-300:]}")
    return fmu


def run(ssp: str | Path, *, stop_time: float) -> tuple[np.ndarray, np.ndarray]:
    """(t (K,), q (K, N·n)) at t_k, k = 1 .. K (s, rad)."""
    import fmpy

    h, names = step_of(ssp), q_names(ssp)
    with tempfile.TemporaryDirectory(prefix="drakesync_container_") as folder:
        fmu = build(ssp, Path(folder))
        with c_output_to_stderr():
            rows = fmpy.simulate_fmu(str(fmu), stop_time=stop_time, step_size=h, output_interval=h,
                                     output=names)
    later = rows["time"] > h / 2
    return rows["time"][later], np.column_stack([rows[name] for name in names])[later]


if __name__ == "__main__":
    args = parse_arguments(__doc__.splitlines()[0])
    t, q = run(args.ssp, stop_time=args.stop_time)
    print_csv(t, q, q_names(args.ssp))
