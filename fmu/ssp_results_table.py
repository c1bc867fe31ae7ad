"""The SSP section's table of fmu/README.md in one command: each master
(FMPy's SSP runner, libcosim, ecos, fmucontainer's container FMU in fmpy)
× scenario (paper, ring5, a lossy jittery seeded paper, the paper with
robot 2 as its Drake Diagram FMU at accuracy 1e-8) × max |Δq| (rad)
between the composed run and `drakesync simulate --engine native`, over
every robot, joint and communication point of 30 s.

    python fmu/ssp_results_table.py [--stop-time 30]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import run_ssp_container
import run_ssp_ecos
import run_ssp_fmpy
import run_ssp_libcosim
from ssp_common import native_q, replace_robot, step_of

ROOT = Path(__file__).resolve().parent.parent
DIAGRAM_ROBOT = "paper, robot 2 its Drake Diagram FMU"
SCENARIOS = {
    "paper": ("paper.yaml", {}),
    "ring5": ("ring5.yaml", {}),
    "paper, loss 0.3, J = 2, seed 5": ("paper.yaml", {"communication.loss": 0.3, "communication.jitter": 2,
                                                       "communication.seed": 5}),
    DIAGRAM_ROBOT: ("paper.yaml", {}),
}
MASTERS = {"fmpy.ssp": run_ssp_fmpy.run, "libcosim": run_ssp_libcosim.run, "ecos": run_ssp_ecos.run,
           "fmucontainer → fmpy": run_ssp_container.run}


def cell(run, ssp: Path, native: np.ndarray, stop_time: float) -> str:
    try:
        _, q = run(ssp, stop_time=stop_time)
    except (ImportError, RuntimeError) as why:
        return f"n/a: {str(why)[:60]}"
    return f"{np.abs(q - native).max():.1e}"


def with_diagram_robot(ssp: Path, scenario: Path, folder: Path) -> Path:
    """The archive with resources/robot2.fmu replaced by robot 2's Diagram
    FMU (`drakesync export-fmu --robot 2`, integrator accuracy 1e-8)."""
    from drakesync.fmu.ssp import export_robot_fmu

    robot = export_robot_fmu(scenario, folder / "robot2_diagram.fmu", robot=2, native=False,
                             overrides={"simulation.integrator.accuracy": 1e-8})
    return replace_robot(ssp, robot, folder / "mixed.ssp")


def main() -> None:
    from drakesync.fmu.ssp import export_ssp

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-time", type=float, default=30.0, help="s (default 30)")
    stop_time = parser.parse_args().stop_time
    rows = []
    with tempfile.TemporaryDirectory(prefix="drakesync_ssp_table_") as folder:
        for label, (file, overrides) in SCENARIOS.items():
            scenario = ROOT / "diagrams" / file
            ssp = export_ssp(scenario, Path(folder) / f"{len(rows)}.ssp", overrides=overrides)
            if label == DIAGRAM_ROBOT:
                ssp = with_diagram_robot(ssp, scenario, Path(folder))
            native = native_q(scenario, overrides=overrides, steps=round(stop_time / step_of(ssp)))
            rows.append([label, *(cell(run, ssp, native, stop_time) for run in MASTERS.values())])
    print("| scenario | " + " | ".join(MASTERS) + " |")
    print("|---|" + "---:|" * len(MASTERS))
    for row in rows:
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
