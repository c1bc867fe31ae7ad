"""The native FMU against the Diagram FMU in one master (issue 15's targets).

    .venv/bin/python benchmarks/bench_fmu_native.py [scenario.yaml] [--duration 30]
        [--fmi 2|3] [--step 0.01] [--repeat 3]

Both FMUs of the scenario (the Diagram FMU at integrator accuracy 1e-4, the
FMU tests' setting) are exported beforehand (not timed) and run by
`fmpy.simulate_fmu` with an output every step, in one process, repeats
interleaved; medians are printed.

- inside doStep: wall time of each doStep call as fmpy makes it (its ctypes
  call included), median over the run's steps, in µs;
- whole run: CPU seconds of `fmpy.simulate_fmu` (unzip, instantiate,
  initialise, one doStep per step, every output read each step);
- the C call alone (FMI 2): each FMU stepped over the same steps by calling
  its `fmi2DoStep` through ctypes directly, without fmpy's wrapper around
  it, median in µs: the time inside doStep;
- fmpy's floor: the native FMU's run with doStep replaced by a Python no-op
  that returns OK (fmpy's loop, the input and output calls, instantiation):
  what no FMU can go below in this master.

The issue asks for doStep ≥ 100× less than the Diagram FMU's and a whole
run ≥ 5× faster.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _slave_class(fmi: int):
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave
    return FMU2Slave if fmi == 2 else FMU3Slave


def c_call_median(fmu: Path, *, duration: float, step: float) -> float:
    """Median µs of fmi2DoStep called through ctypes alone (an FMI 2 FMU)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(str(fmu))
    instance = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                         modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    instance.instantiate()
    instance.setupExperiment(startTime=0.0, stopTime=duration)
    instance.enterInitializationMode()
    instance.exitInitializationMode()
    raw, component, times = instance._functions["fmi2DoStep"], instance.component, []
    for k in range(round(duration / step)):
        start = time.perf_counter()
        raw(component, k * step, step, 1)
        times.append(time.perf_counter() - start)
    instance.terminate()
    instance.freeInstance()
    return statistics.median(times) * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default=str(ROOT / "diagrams" / "paper.yaml"))
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--fmi", type=int, choices=[2, 3], default=2)
    parser.add_argument("--step", type=float, default=0.01, help="communication step (s)")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    import fmpy

    from drakesync.fmu.export import export_fmu

    slave = _slave_class(args.fmi)
    real_do_step = slave.doStep
    step_s: list[float] = []

    def timed_do_step(self, *a, **k):
        start = time.perf_counter()
        try:
            return real_do_step(self, *a, **k)
        finally:
            step_s.append(time.perf_counter() - start)

    def no_op_do_step(self, *a, **k):
        return 0

    def run(fmu: Path, do_step) -> tuple[float, float]:
        """(CPU s of the whole run, median doStep µs)."""
        step_s.clear()
        slave.doStep = do_step
        try:
            start = time.process_time()
            fmpy.simulate_fmu(str(fmu), stop_time=args.duration, step_size=args.step,
                              output_interval=args.step, fmi_type="CoSimulation")
            cpu = time.process_time() - start
        finally:
            slave.doStep = real_do_step
        return cpu, statistics.median(step_s) * 1e6 if step_s else float("nan")

    accuracy = {"simulation.integrator.accuracy": 1e-4}
    with tempfile.TemporaryDirectory() as tmp:
        fmus = {"Diagram FMU": export_fmu(args.scenario, Path(tmp) / "diagram.fmu", fmi=args.fmi,
                                          overrides=accuracy),
                "native FMU": export_fmu(args.scenario, Path(tmp) / "native.fmu", fmi=args.fmi,
                                         native=True)}
        cases = {"Diagram FMU": (fmus["Diagram FMU"], timed_do_step),
                 "native FMU": (fmus["native FMU"], timed_do_step),
                 "fmpy's floor": (fmus["native FMU"], no_op_do_step)}
        for fmu, _ in cases.values():
            run(fmu, real_do_step)                                   # warm imports and caches
        runs: dict[str, list[tuple[float, float]]] = {name: [] for name in cases}
        c_call: dict[str, list[float]] = {name: [] for name in fmus}
        for _ in range(args.repeat):
            for name, (fmu, do_step) in cases.items():
                runs[name].append(run(fmu, do_step))
            if args.fmi == 2:
                for name, fmu in fmus.items():
                    c_call[name].append(c_call_median(fmu, duration=args.duration, step=args.step))
    _print_table(args, runs, c_call, fmpy_version=fmpy.__version__)


def _print_table(args, runs: dict, c_call: dict, *, fmpy_version: str) -> None:
    """The README's table from the runs' (CPU s, doStep µs) and the C calls' µs."""
    cases = list(runs)
    whole = {name: statistics.median(r[0] for r in rs) for name, rs in runs.items()}
    floor = whole["fmpy's floor"]
    inside = {name: statistics.median(r[1] for r in rs) for name, rs in runs.items()}
    print(f"{Path(args.scenario).name}, {args.duration:g} s, FMI {args.fmi}, step {args.step:g} s,"
          f" fmpy {fmpy_version}; medians of {args.repeat}")
    print("| | Diagram FMU (accuracy 1e-4) | native FMU | fmpy's floor (no-op doStep) |")
    print("|---|---:|---:|---:|")
    print("| doStep as fmpy calls it, median | " + " | ".join(
        f"{inside[name]:.1f} µs" if name != "fmpy's floor" else "—" for name in cases) + " |")
    if args.fmi == 2:
        inner = {name: statistics.median(values) for name, values in c_call.items()}
        print(f"| doStep, the C call alone, median | {inner['Diagram FMU']:.1f} µs"
              f" | {inner['native FMU']:.2f} µs | — |")
    print(f"| `fmpy.simulate_fmu`, {args.duration:g} s, CPU | "
          + " | ".join(f"{whole[name]:.2f} s" for name in cases) + " |")
    if args.fmi == 2:
        print(f"inside doStep (the C call alone): native {inner['Diagram FMU'] / inner['native FMU']:.0f}×"
              " less than the Diagram FMU's (target ≥ 100×)")
    print(f"doStep as fmpy calls it: native {inside['Diagram FMU'] / inside['native FMU']:.0f}× less;"
          f" whole run {whole['Diagram FMU'] / whole['native FMU']:.1f}×"
          f" faster (target ≥ 5×); fmpy's floor is {floor / whole['native FMU']:.0%}"
          " of the native run")



if __name__ == "__main__":
    main()
