"""The results table of fmu/README.md: each master (fmpy, libcosim, ecos) ×
FMI 2 and 3 × communication steps 0.01, 0.015 and 0.5 s, max |q − direct
run| over every robot, joint and communication point.

    .venv/bin/python fmu/results_table.py [scenario.yaml] [--stop-time 3] [--out FOLDER]

Exports both FMUs of the scenario (default diagrams/paper.yaml as shipped),
runs each master through this folder's example scripts (run_fmpy.py,
run_libcosim.py, run_ecos.py) and compares with the direct Diagram run
advanced to the same communication points (`common.direct_q`).  Prints
the Markdown table; a cell a master cannot run says why.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import run_ecos
import run_fmpy
import run_libcosim
from common import direct_q

ROOT = Path(__file__).resolve().parent.parent
STEPS = (0.01, 0.015, 0.5)
MASTERS = {"fmpy": run_fmpy.run, "libcosim": run_libcosim.run, "ecos": run_ecos.run}
CANNOT = {("libcosim", 3): "n/a: libcosimpy 0.0.6 runs FMI 2 only"}


def cell(master: str, fmi: int, fmu: Path, *, stop_time: float, step: float,
         reference: tuple[np.ndarray, np.ndarray]) -> str:
    """One cell: max |q − direct| (rad), or why the master cannot run it."""
    if (master, fmi) in CANNOT:
        return CANNOT[master, fmi]
    try:
        t, q = MASTERS[master](fmu, stop_time=stop_time, step=step)
    except RuntimeError as e:
        return f"failed: {e}"
    t_ref, q_ref = reference[0][:len(t)], reference[1][:len(t)]
    if len(t) == 0 or t.shape != t_ref.shape or np.max(np.abs(t - t_ref)) > 1e-9:
        return f"failed: communication points {t[:3]}... are not k·{step:g} s"
    short = "" if len(t) == len(reference[0]) else f" ({len(t)} of {len(reference[0])} points)"
    return f"{np.max(np.abs(q - q_ref)):.1e}{short}"


def table(scenario: Path, *, stop_time: float, folder: Path) -> str:
    """The Markdown table (module doc) with FMUs exported into folder."""
    from drakesync.fmu.export import export_fmu
    fmus = {fmi: export_fmu(scenario, folder / f"{scenario.stem}{fmi}.fmu", fmi=fmi) for fmi in (2, 3)}
    references = {step: direct_q(scenario, stop_time=stop_time, step=step) for step in STEPS}
    lines = ["| master | FMI | " + " | ".join(f"step {step:g} s" for step in STEPS) + " |",
             "|---|---|" + "---|" * len(STEPS)]
    for master in MASTERS:
        for fmi, fmu in fmus.items():
            cells = [cell(master, fmi, fmu, stop_time=stop_time, step=step, reference=references[step])
                     for step in STEPS]
            lines.append(f"| {master} | {fmi} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default=str(ROOT / "diagrams" / "paper.yaml"))
    parser.add_argument("--stop-time", type=float, default=6.0,
                        help="s (default 6: a whole number of every step, ecos's 10 steps at 0.5 s)")
    parser.add_argument("--out", help="keep the FMUs in this folder (default: a temporary one)")
    args = parser.parse_args()
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="drakesync_table_") as tmp:
        folder = Path(args.out or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        print(table(Path(args.scenario), stop_time=args.stop_time, folder=folder))
    print(f"\n{Path(args.scenario).name}, {args.stop_time:g} s, max |q − direct run| in rad"
          f" ({time.perf_counter() - start:.0f} s to make)")


if __name__ == "__main__":
    main()
