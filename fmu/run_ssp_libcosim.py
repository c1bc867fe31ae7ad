"""Runs an SSP from `drakesync export-ssp` in libcosim (libcosimpy,
`CosimExecution.from_ssp_file`; FMI 2) and prints time and every
`robotK.q[j]` at each communication point t_k = k h as CSV.

    python fmu/run_ssp_libcosim.py paper.ssp [--stop-time 30]

libcosim reads the step h from the SSD's osp:FixedStepAlgorithm annotation,
applies the parameter sets bound to each component, passes the outputs to
the inputs once at initialization and after each step (all components
stepped first).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from ssp_common import parse_arguments, print_csv, q_names, step_of


def run(ssp: str | Path, *, stop_time: float) -> tuple[np.ndarray, np.ndarray]:
    """(t (K,), q (K, N·n)) at t_k, k = 1 .. K (s, rad)."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)   # its debug lines go to stdout, between the CSV's
    h = step_of(ssp)
    execution = CosimExecution.from_ssp_file(ssp_path=str(ssp), step_size=round(h * 1e9))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    slaves = {s.name.decode(): s.index for s in execution.slave_infos()}
    reference = {(name, v.name.decode()): v.reference for name, index in slaves.items()
                 for v in execution.slave_variables(index) if v.type == CosimVariableType.REAL.value}
    wanted = [name.split(".", 1) for name in q_names(ssp)]
    steps = round(stop_time / h)
    q = np.zeros((steps, len(wanted)))
    for k in range(steps):
        if not execution.step():
            raise RuntimeError(f"libcosim failed at step {k + 1}")
        q[k] = [observer.last_real_values(slaves[robot], [reference[(robot, name)]])[0]
                for robot, name in wanted]
    return h * np.arange(1, steps + 1), q


if __name__ == "__main__":
    args = parse_arguments(__doc__.splitlines()[0])
    t, q = run(args.ssp, stop_time=args.stop_time)
    print_csv(t, q, q_names(args.ssp))
