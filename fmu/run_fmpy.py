"""Runs a drakesync FMU (FMI 2 or 3) in fmpy, in this Python process.

    python fmu/run_fmpy.py paper.fmu [--stop-time 2] [--step 0.01] [--set communication.delay=0.3]

Prints time and every `robotK.q[j]` at each communication point k·step,
k = 1..stop-time/step, as CSV.  fmpy uses `output_interval` as the
co-simulation communication step.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from common import parse_arguments, print_csv, q_names


def run(fmu: str | Path, *, stop_time: float, step: float,
        start_values: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(t (K,), q (K, N·n)) at t = k·step, k = 1..K (s, rad)."""
    import fmpy
    names = q_names(fmu)
    result = fmpy.simulate_fmu(str(fmu), stop_time=stop_time, output_interval=step,
                               start_values=start_values or {}, output=names)
    later = result["time"] > 0.0
    return result["time"][later], np.column_stack([result[name][later] for name in names])


if __name__ == "__main__":
    args = parse_arguments(__doc__.splitlines()[0])
    print_csv(*run(args.fmu, stop_time=args.stop_time, step=args.step, start_values=args.start_values),
              q_names(args.fmu))
