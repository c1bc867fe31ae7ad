"""FMU overhead: the scenario's FMU under fmpy (10 ms communication step)
against the direct Diagram run of the same scenario.

    .venv/bin/python benchmarks/bench_fmu.py [scenario.yaml] [--duration 10]
        [--fmi 2|3] [--set simulation.integrator.accuracy=0.0001] [--repeat 2]

Both sides are timed whole: the direct side is `simulate(scenario)` (build,
initialise, run, read the loggers); the FMU side is `fmpy.simulate_fmu`
(unzip, instantiate, build the Diagram at exit-initialisation, one doStep
per 10 ms, read outputs).  The FMU is exported beforehand (not timed).
Prints the best of `--repeat` runs of each and their ratio (issue 3 asks
for at most 1.2).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default=str(ROOT / "diagrams" / "paper.yaml"))
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--fmi", type=int, choices=[2, 3], default=2)
    parser.add_argument("--step", type=float, default=0.01, help="communication step (s)")
    parser.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                        help="scenario override (default simulation.integrator.accuracy=0.0001)")
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()

    import fmpy
    from pydrake.common.yaml import yaml_load

    from drakesync.fmu_export import export_fmu
    from drakesync.scenario import load_scenario
    from drakesync.simulate import simulate

    overrides = {"simulation.integrator.accuracy": 1e-4}
    for item in args.set:
        path, _, value = item.partition("=")
        overrides[path] = yaml_load(data=f"v: {value}")["v"]
    overrides["simulation.duration"] = args.duration
    scenario = load_scenario(args.scenario, overrides=overrides)
    with tempfile.TemporaryDirectory() as tmp:
        fmu = export_fmu(args.scenario, Path(tmp) / "bench.fmu", fmi=args.fmi, overrides=overrides)
        direct, via_fmu = [], []
        for _ in range(args.repeat):
            start = time.perf_counter()
            simulate(scenario)
            direct.append(time.perf_counter() - start)
            start = time.perf_counter()
            fmpy.simulate_fmu(str(fmu), stop_time=args.duration, step_size=args.step,
                              output_interval=args.step)
            via_fmu.append(time.perf_counter() - start)
    d, f = min(direct), min(via_fmu)
    print(f"scenario {scenario.name}, {args.duration:g} s, accuracy"
          f" {scenario.simulation.integrator.accuracy:g}, FMI {args.fmi}, step {args.step:g} s")
    print(f"direct Diagram run: {d:.2f} s (runs: {', '.join(f'{x:.2f}' for x in direct)})")
    print(f"FMU under fmpy:     {f:.2f} s (runs: {', '.join(f'{x:.2f}' for x in via_fmu)})")
    print(f"ratio FMU / direct: {f / d:.2f}")


if __name__ == "__main__":
    main()
