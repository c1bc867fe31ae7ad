"""Runs an SSP from `drakesync export-ssp` in FMPy's SSP runner
(`fmpy.ssp.simulation.simulate_ssp`, FMI 2), with the parameter sets bound
to its components, and prints time and every `robotK.q[j]` at each
communication point t_k = k h as CSV.

    python fmu/run_ssp_fmpy.py paper.ssp [--stop-time 30]

FMPy's runner steps every component, then passes every connection (one
exchange per step), starts its connections at zero (no exchange before the
first step) and reads parameters as `component.name`; it applies no
ParameterBinding of the SSD itself, so this script reads each bound .ssv.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
from ssp_common import SSD, parse_arguments, print_csv, q_names, step_of


def parameters(ssp: str | Path):
    """One fmpy ParameterSet of every component's bound .ssv, names
    prefixed with the component's (as simulate_ssp sets them)."""
    from fmpy.ssp.ssd import ParameterSet, read_ssv

    merged = ParameterSet(name="initialValues")
    merged.parameters = []
    with zipfile.ZipFile(ssp) as z:
        ssd = ElementTree.fromstring(z.read("SystemStructure.ssd"))
        for component in ssd.iter(f"{SSD}Component"):
            for binding in component.iter(f"{SSD}ParameterBinding"):
                for p in read_ssv(str(ssp), resource=binding.get("source")).parameters:
                    p.name = f"{component.get('name')}.{p.name}"
                    merged.parameters.append(p)
    return merged


def run(ssp: str | Path, *, stop_time: float) -> tuple[np.ndarray, np.ndarray]:
    """(t (K,), q (K, N·n)) at t_k, k = 1 .. K (s, rad)."""
    from fmpy.ssp.simulation import simulate_ssp

    h = step_of(ssp)
    # simulate_ssp steps while t < stop_time, adding h each time: half a
    # step less gives exactly round(stop_time / h) steps.
    rows = simulate_ssp(str(ssp), stop_time=stop_time - h / 2, step_size=h, parameter_set=parameters(ssp))
    # Each row holds the step's start time and the outputs after it.
    q = np.column_stack([rows[name] for name in q_names(ssp)])
    return rows["time"] + h, q


if __name__ == "__main__":
    args = parse_arguments(__doc__.splitlines()[0])
    t, q = run(args.ssp, stop_time=args.stop_time)
    print_csv(t, q, q_names(args.ssp))
