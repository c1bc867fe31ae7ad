"""Runs an SSP from `drakesync export-ssp` in ecos (ecospy's
`EcosSimulation(ssp_path=...)`, the C++ master of the ecospy wheel; FMI 2
and 3) and prints time and every `robotK.q[j]` at each communication
point t_k = k h as CSV.

    python fmu/run_ssp_ecos.py paper.ssp [--stop-time 30]

`init(parameter_set="initialValues")` applies the parameter sets bound to
the components (every .ssv of the archive has that name); ecos needs
Debian's libtbb12 (run_ecos.py).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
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


if __name__ == "__main__":
    args = parse_arguments(__doc__.splitlines()[0])
    t, q = run(args.ssp, stop_time=args.stop_time)
    print_csv(t, q, q_names(args.ssp))
