"""What the example scripts of this folder share: the command line, the FMU's
joint-angle outputs, the CSV they print, and the direct run they are
compared with (`results_table.py`)."""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import sys
from pathlib import Path

import numpy as np


def parse_arguments(description: str, *, start_values: bool = True) -> argparse.Namespace:
    """fmu, --stop-time (s), --step (communication step, s) and, where the
    master takes them, --set NAME=VALUE start values."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("fmu", help="an FMU from `drakesync export-fmu`")
    parser.add_argument("--stop-time", type=float, default=2.0, help="s (default 2)")
    parser.add_argument("--step", type=float, default=0.01, help="communication step, s (default 0.01)")
    if start_values:
        parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                            help="a parameter's start value, e.g. communication.delay=0.3")
    args = parser.parse_args()
    args.start_values = {}
    for item in getattr(args, "set", []):
        name, _, value = item.partition("=")
        args.start_values[name] = float(value)
    return args


def q_names(fmu: str | Path) -> list[str]:
    """The FMU's joint-angle outputs `robotK.q[j]`, robot by robot."""
    from fmpy import read_model_description
    names = [v.name for v in read_model_description(str(fmu)).modelVariables
             if re.fullmatch(r"robot\d+\.q\[\d+\]", v.name)]
    return sorted(names, key=lambda n: [int(x) for x in re.findall(r"\d+", n)])


@contextlib.contextmanager
def c_output_to_stderr():
    """What C code loaded in this process writes to stdout (file
    descriptor 1) goes to stderr meanwhile, so the CSV on stdout stays
    the CSV alone (fmucontainer's runtime prints its notes there)."""
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def print_csv(t: np.ndarray, q: np.ndarray, names: list[str]) -> None:
    """time and q (T, len(names)) as CSV on stdout, full precision."""
    print(",".join(["time", *names]))
    for time, row in zip(t, q):
        print(",".join(repr(float(x)) for x in (time, *row)))


def direct_q(scenario_file: str | Path, *, stop_time: float, step: float,
             overrides: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The direct Diagram run of a scenario file advanced to every
    communication point k·step (snapped onto the period grid as the FMU
    does), k = 1..stop_time/step: (t (K,), q (K, N·n)), robot by robot."""
    from drakesync.diagram import build_network
    from drakesync.engines.diagram import make_simulator
    from drakesync.scenario import load_scenario
    from drakesync.timegrid import snap as on_period_grid
    scenario = load_scenario(scenario_file, overrides=overrides)
    net = build_network(scenario, logging=False)
    simulator = make_simulator(net)
    context = simulator.get_mutable_context()
    simulator.Initialize()
    steps = int(round(stop_time / step))
    t, q = np.arange(1, steps + 1) * step, []
    for time in t:
        simulator.AdvanceTo(on_period_grid(float(time), scenario.communication.period))
        q.append(np.concatenate([p.GetPositions(p.GetMyContextFromRoot(context)) for p in net.plants]))
    return t, np.array(q)


def fail(message: str) -> None:
    """One line on stderr, exit 1."""
    print(f"{Path(sys.argv[0]).name}: {message}", file=sys.stderr)
    raise SystemExit(1)
