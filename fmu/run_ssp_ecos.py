"""Runs an SSP from `drakesync export-ssp` in ecos (ecospy's
`EcosSimulation(ssp_path=...)`, the C++ master of the ecospy wheel; FMI 2
and 3) and prints time and every `robotK.q[j]` at each communication
point t_k = k h as CSV.

    python fmu/run_ssp_ecos.py paper.ssp [--stop-time 30] [--command-line]

`init(parameter_set="initialValues")` applies the parameter sets bound to
the components (every .ssv of the archive has that name); ecos needs
Debian's libtbb12 (run_ecos.py).  `--command-line` runs ecospy's `ecos`
program instead (`ecos simulate --path paper.ssp`: a process without
Python, which a Diagram robot FMU starts itself from $DRAKESYNC_FMU_PYTHON,
this Python's environment by default); it writes 6 decimals.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from run_ecos import ecos_csv
from ssp_common import parse_arguments, print_csv, q_names, step_of


def run(ssp: str | Path, *, stop_time: float) -> tuple[np.ndarray, np.ndarray]:
    """(t (K,), q (K, N·n)) at t_k, k = 1 .. K (s, rad)."""
    from ecospy import EcosSimulation

    h = step_of(ssp)
    names = [name.replace(".", "::", 1) for name in q_names(ssp)]      # ecos: instance::variable
    steps = round(stop_time / h)
    q = np.zeros((steps, len(names)))
    simulation = EcosSimulation(ssp_path=str(Path(ssp).absolute()), step_size=h)
    try:
        simulation.init(parameter_set="initialValues")
        for k in range(steps):
            simulation.step()
            q[k] = [simulation.get_real(name) for name in names]
        simulation.terminate()
    finally:
        simulation.free()
    return h * np.arange(1, steps + 1), q


def run_command_line(ssp: str | Path, *, stop_time: float) -> tuple[np.ndarray, np.ndarray]:
    """The same from `ecos simulate` (`run_ecos.ecos_csv`: 6 decimals, at
    least MIN_STEPS steps); RuntimeError with ecos's last line where it fails."""
    h = step_of(ssp)
    names = [name.replace(".", "::", 1) + "[REAL]" for name in q_names(ssp)]
    rows = ecos_csv(ssp, stop_time=stop_time, step=h)
    columns = [rows[0].index(name) for name in ["time", *names]]
    data = np.array([[float(row[k]) for k in columns] for row in rows[1:]])
    later = data[:, 0] > h / 2            # each row: the values at its time
    return data[later, 0], data[later, 1:]


if __name__ == "__main__":
    import argparse

    extra = argparse.ArgumentParser(add_help=False)
    extra.add_argument("--command-line", action="store_true")
    known, rest = extra.parse_known_args()
    sys.argv[1:] = rest
    args = parse_arguments(__doc__.splitlines()[0])
    t, q = (run_command_line if known.command_line else run)(args.ssp, stop_time=args.stop_time)
    print_csv(t, q, q_names(args.ssp))
