"""What the SSP example scripts of this folder share: the command line, the
joint angles `robotK.q[j]` an SSP's robots output, the run they are
compared with (`drakesync simulate --engine native`) and the CSV they print."""

from __future__ import annotations

import argparse
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
from common import print_csv

SSD = "{http://ssp-standard.org/SSP1/SystemStructureDescription}"

__all__ = ["parse_arguments", "q_names", "native_q", "print_csv", "replace_robot", "step_of"]


def parse_arguments(description: str) -> argparse.Namespace:
    """ssp, --stop-time (s; default: the SSP's default experiment)."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("ssp", help="an SSP from `drakesync export-ssp`")
    parser.add_argument("--stop-time", type=float, help="s (default: the SSP's default experiment)")
    args = parser.parse_args()
    if args.stop_time is None:
        args.stop_time = stop_time_of(args.ssp)
    return args


def _ssd(ssp: str | Path) -> ElementTree.Element:
    with zipfile.ZipFile(ssp) as z:
        return ElementTree.fromstring(z.read("SystemStructure.ssd"))


def q_names(ssp: str | Path) -> list[str]:
    """`robotK.q[j]` of every robot component, robot by robot."""
    names = []
    for component in _ssd(ssp).iter(f"{SSD}Component"):
        robot = component.get("name")
        if robot.startswith("robot"):
            names += [f"{robot}.{c.get('name')}" for c in component.iter(f"{SSD}Connector")
                      if c.get("name").startswith("q[")]
    return names


def replace_robot(ssp: str | Path, robot_fmu: str | Path, out: Path, *, robot: int = 2) -> Path:
    """The archive `ssp` with resources/robotK.fmu (K = `robot`) replaced by
    `robot_fmu` (an FMU with the same variables: another kind, a user's),
    written at `out`."""
    member = f"resources/robot{robot}.fmu"
    with zipfile.ZipFile(ssp) as z, zipfile.ZipFile(out, "w") as w:
        for name in z.namelist():
            if name != member:
                w.writestr(name, z.read(name))
        w.write(robot_fmu, member)
    return out


def stop_time_of(ssp: str | Path) -> float:
    return float(_ssd(ssp).find(f"{SSD}DefaultExperiment").get("stopTime"))


def step_of(ssp: str | Path) -> float:
    """The master step h: the osp:FixedStepAlgorithm annotation's."""
    found = _ssd(ssp).find(".//{http://opensimulationplatform.com/SSP/OSPAnnotations}FixedStepAlgorithm")
    return float(found.get("baseStepSize"))


def native_q(scenario_file: str | Path, *, overrides: dict | None = None, steps: int,
             tau_ext=None) -> np.ndarray:
    """(steps, N·n) q of `simulate --engine native` at t_k, k = 1 .. steps;
    tau_ext: the external torques (`NativeEngine.run`'s: None, (periods, N,
    n) N.m or a function of t_k)."""
    from drakesync.scenario import load_scenario
    from drakesync.simulate import simulate

    scenario = load_scenario(scenario_file, overrides={**(overrides or {}), "simulation.engine": "native"})
    q = simulate(scenario, tau_ext=tau_ext).q
    return q[1:steps + 1].reshape(steps, -1)
