"""The compatibility-information files FMI tool vendors exchange for an
exported FMU (`drakesync export-fmu ... --reference DIR`):

    NAME_ref.csv    time and at most ten outputs (quoted exact names,
                    comma-separated, monotone time, ≤ 1 MB)
    NAME_ref.opt    StartTime, StopTime, StepSize, RelTol of the run
    ReadMe.txt      how the results were made

The results are the engine's own run of the exported scenario (the Drake
Diagram for the Diagram FMU, the native C core for `--native`), logged at
multiples of the communication period h, which is the step a master
should use.
"""

from __future__ import annotations

import importlib.metadata
import math
from pathlib import Path

import numpy as np

from drakesync.scenario import Engine, load_scenario
from drakesync.simulate import simulate

MAX_VARIABLES = 10
MAX_BYTES = 1_000_000
BYTES_PER_VALUE = 24                  # a repr'd double and its comma, at most


def reference_names(n_robots: int, n_joints: int) -> list[str]:
    """The outputs the CSV holds: every `robotK.q[j]`, the first ten."""
    return [f"robot{i + 1}.q[{j + 1}]" for i in range(n_robots) for j in range(n_joints)][:MAX_VARIABLES]


def write_reference(scenario_file: str | Path, folder: str | Path, *, name: str, native: bool,
                    overrides: dict | None = None) -> list[Path]:
    """Writes NAME_ref.csv, NAME_ref.opt and ReadMe.txt into folder for the
    FMU of the scenario; returns their paths."""
    engine = Engine.NATIVE if native else Engine.DIAGRAM
    scenario = load_scenario(scenario_file, overrides=overrides)
    h = float(scenario.communication.period)
    rows = math.floor(float(scenario.simulation.duration) / h + 1e-9) + 1
    names = reference_names(scenario.n_robots, scenario.n_joints)
    every = max(1, math.ceil(rows * (len(names) + 1) * BYTES_PER_VALUE / MAX_BYTES))
    run = load_scenario(scenario_file, overrides={**(overrides or {}), "simulation.engine": engine.value,
                                                  "simulation.log_period": every * h})
    result = simulate(run)
    q = result.q.reshape(len(result.t), -1)[:, :len(names)]
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    csv = folder / f"{name}_ref.csv"
    lines = [",".join(f'"{n}"' for n in ["time", *names])]
    lines += [",".join(repr(float(x)) for x in (t, *row)) for t, row in zip(result.t, q)]
    csv.write_text("\n".join(lines) + "\n")
    accuracy = float(scenario.simulation.integrator.accuracy)
    opt = folder / f"{name}_ref.opt"
    opt.write_text(f"StartTime, 0.0\nStopTime, {float(result.t[-1])!r}\nStepSize, {h!r}\n"
                   f"RelTol, {accuracy!r}\n")
    readme = folder / "ReadMe.txt"
    version = importlib.metadata.version("drakesync")
    readme.write_text(
        f"{name}: reference results of the FMU exported by drakesync {version} from scenario"
        f" '{scenario.name}' ({'native C core' if native else 'Drake Diagram'}).\n"
        f"{csv.name}: {', '.join(names)} every {every * h!r} s, from drakesync's own run of the scenario"
        f" (simulation.engine {engine.value}).\n"
        f"{opt.name}: run the FMU from StartTime to StopTime with the communication step StepSize"
        f" (the period h, {h!r} s); RelTol is the Diagram integrator's accuracy.\n"
        "No inputs: every input keeps its start value.\n")
    return [csv, opt, readme]


def read_reference(csv: str | Path) -> tuple[list[str], np.ndarray]:
    """(names, (T, 1 + len(names)) values) of a NAME_ref.csv."""
    lines = Path(csv).read_text().splitlines()
    names = [cell.strip('"') for cell in lines[0].split(",")]
    return names[1:], np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
