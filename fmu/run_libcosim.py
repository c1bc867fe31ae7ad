"""Runs a drakesync FMU (FMI 2) in libcosim (libcosimpy, in this Python
process).  libcosimpy 0.0.6 runs FMI 2 only: an FMI 3 FMU crashes it.

    python fmu/run_libcosim.py paper.fmu [--stop-time 2] [--step 0.01] [--set communication.delay=0.3]

Prints time and every `robotK.q[j]` at each communication point k·step as
CSV.  libcosim counts time in integer nanoseconds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from common import fail, parse_arguments, print_csv, q_names

NS = 1_000_000_000


def run(fmu: str | Path, *, stop_time: float, step: float,
        start_values: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(t (K,), q (K, N·n)) at t = k·step, k = 1..K (s, rad); RuntimeError
    where a step fails (the FMU's reason is in its log)."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    log_output_level(CosimLogLevel.WARNING)
    names = q_names(fmu)
    execution = CosimExecution.from_step_size(int(round(step * NS)))
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmu), instance_name="net"))
    refs = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
    for name, value in (start_values or {}).items():
        execution.real_initial_value(index, refs[name], float(value))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    t, q = [], []
    for _ in range(int(round(stop_time / step))):
        if not execution.step():
            raise RuntimeError(f"libcosim: the step after t = {t[-1] if t else 0.0:g} s failed")
        t.append(execution.status().current_time / NS)
        q.append(observer.last_real_values(index, [refs[name] for name in names]))
    return np.array(t), np.array(q)


if __name__ == "__main__":
    args = parse_arguments(__doc__.splitlines()[0])
    try:
        result = run(args.fmu, stop_time=args.stop_time, step=args.step, start_values=args.start_values)
    except RuntimeError as e:
        fail(str(e))
    print_csv(*result, q_names(args.fmu))
