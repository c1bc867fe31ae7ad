"""FMU overhead: the scenario's FMU under fmpy (10 ms communication step)
against the direct Diagram run of the same scenario, and where the
difference goes.

    .venv/bin/python benchmarks/bench_fmu.py [scenario.yaml] [--duration 10]
        [--fmi 2|3] [--set simulation.integrator.accuracy=0.0001] [--repeat 5]

Times are CPU seconds of this process (`time.process_time`: fmpy loads the
FMU into this process and everything runs on one thread), so other jobs on
a shared machine do not blur them; the median of `--repeat` interleaved runs.

- direct: `simulate(scenario)` whole (build, initialise, run, read the log);
- FMU: `fmpy.simulate_fmu` whole (unzip, instantiate, build the Diagram at
  exit-initialisation, one doStep per step, read every output each step);
  the FMU is exported beforehand (not timed).  Issue 3 asks for a ratio of
  at most 1.2.

The breakdown runs the FMU twice more:
- inside doStep: CPU time spent in `NetworkRuntime.step` (AdvanceTo plus
  reading the outputs) during the FMU run;
- master floor: the same FMU with `NetworkRuntime.step` replaced by a no-op,
  i.e. fmpy + pythonfmu + instantiation alone;
- the same steps outside a master: `NetworkRuntime.step` called in a plain
  loop, to show what the master's work between steps costs the Drake step
  (caches it evicts).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import zipfile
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
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()

    import fmpy
    from pydrake.common.yaml import yaml_load

    from drakesync.fmu import runtime as fmu_runtime
    from drakesync.fmu.export import export_fmu
    from drakesync.scenario import load_scenario
    from drakesync.simulate import simulate

    overrides = {"simulation.integrator.accuracy": 1e-4}
    for item in args.set:
        path, _, value = item.partition("=")
        overrides[path] = yaml_load(data=f"v: {value}")["v"]
    overrides["simulation.duration"] = args.duration
    scenario = load_scenario(args.scenario, overrides=overrides)
    real_step = fmu_runtime.NetworkRuntime.step
    inside = [0.0]

    def timed_step(self, current_time, step_size):
        start = time.process_time()
        try:
            return real_step(self, current_time, step_size)
        finally:
            inside[0] += time.process_time() - start

    def cpu(call) -> float:
        start = time.process_time()
        call()
        return time.process_time() - start

    with tempfile.TemporaryDirectory() as tmp:
        fmu = export_fmu(args.scenario, Path(tmp) / "bench.fmu", fmi=args.fmi, overrides=overrides)

        def run_fmu():
            fmpy.simulate_fmu(str(fmu), stop_time=args.duration, step_size=args.step,
                              output_interval=args.step)

        runs = {"direct": [], "fmu": [], "inside": [], "floor": [], "loop": []}
        zipfile.ZipFile(fmu).extractall(Path(tmp) / "unzipped")
        resources = Path(tmp) / "unzipped" / "resources"
        run_fmu()                                                        # warm imports
        for _ in range(args.repeat):
            runs["direct"].append(cpu(lambda: simulate(scenario)))
            fmu_runtime.NetworkRuntime.step = real_step
            runs["fmu"].append(cpu(run_fmu))
            inside[0] = 0.0
            fmu_runtime.NetworkRuntime.step = timed_step
            run_fmu()
            runs["inside"].append(inside[0])
            fmu_runtime.NetworkRuntime.step = lambda self, current_time, step_size: True
            runs["floor"].append(cpu(run_fmu))
            fmu_runtime.NetworkRuntime.step = real_step
            runtime = fmu_runtime.NetworkRuntime(resources, lambda message, level: None)
            runtime.initialize()
            steps = round(args.duration / args.step)
            runs["loop"].append(cpu(lambda runtime=runtime, steps=steps: [
                runtime.step(k * args.step, args.step) for k in range(steps)]))
    m = {key: statistics.median(values) for key, values in runs.items()}
    print(f"scenario {scenario.name}, {args.duration:g} s, controller"
          f" {scenario.simulation.controller}, accuracy {scenario.simulation.integrator.accuracy:g},"
          f" FMI {args.fmi}, step {args.step:g} s; CPU s, median of {args.repeat}")
    print(f"direct Diagram run:   {m['direct']:.3f} s")
    print(f"FMU under fmpy:       {m['fmu']:.3f} s")
    print(f"ratio FMU / direct:   {m['fmu'] / m['direct']:.2f}")
    print(f"  inside doStep:      {m['inside']:.3f} s (the same steps in a plain loop,"
          f" no master: {m['loop']:.3f} s)")
    print(f"  master floor:       {m['floor']:.3f} s (fmpy + pythonfmu + instantiation,"
          f" doStep a no-op)")
    print(f"  floor / direct:     {m['floor'] / m['direct']:.2f}")


if __name__ == "__main__":
    main()
