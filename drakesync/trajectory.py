"""The desired trajectory shared by every robot.

    q_d,k(t) = offset_k + amplitude_k sin(frequency_k t + phase_k)   (rad)

`add_trajectory_source` adds one Diagram named `trajectory`:

                  ┌────────────┐
                  │            ├──▶ q_d      (n, rad)
                  │ trajectory ├──▶ qd_dot   (n, rad/s)
                  │            ├──▶ qd_ddot  (n, rad/s²)
                  └────────────┘

built from Drake's time-based `Sine` (y0, y1, y2 = value and its first two
derivatives) plus a constant offset; no Python runs per step.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource, Sine

from drakesync.network import DESIRED_SIGNALS
from drakesync.scenario import Scenario, trajectory_vector


def trajectory_parameters(scenario: Scenario) -> dict[str, np.ndarray]:
    """amplitude, frequency (rad/s), phase (rad), offset (rad): (n,) each."""
    traj = scenario.trajectory
    return {key: trajectory_vector(getattr(traj, key), scenario.n_joints)
            for key in ("amplitude", "frequency", "phase", "offset")}


def desired(scenario: Scenario, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """q_d, q̇_d, q̈_d at times t (T,): three (T, n) arrays."""
    p = trajectory_parameters(scenario)
    angle = np.outer(t, p["frequency"]) + p["phase"]
    a, w = p["amplitude"], p["frequency"]
    return p["offset"] + a * np.sin(angle), a * w * np.cos(angle), -a * w**2 * np.sin(angle)


def add_trajectory_source(builder: DiagramBuilder, *, scenario: Scenario) -> Diagram:
    """Adds the `trajectory` Diagram (ports q_d, qd_dot, qd_ddot)."""
    p = trajectory_parameters(scenario)
    inner = DiagramBuilder()
    sine = inner.AddNamedSystem("sine", Sine(
        amplitudes=p["amplitude"], frequencies=p["frequency"], phases=p["phase"],
        is_time_based=True))
    offset = inner.AddNamedSystem("offset", ConstantVectorSource(p["offset"]))
    adder = inner.AddNamedSystem("add_offset", Adder(2, scenario.n_joints))
    inner.Connect(sine.get_output_port(0), adder.get_input_port(0))
    inner.Connect(offset.get_output_port(), adder.get_input_port(1))
    q_d, qd_dot, qd_ddot = DESIRED_SIGNALS
    inner.ExportOutput(adder.get_output_port(), q_d)
    inner.ExportOutput(sine.get_output_port(1), qd_dot)
    inner.ExportOutput(sine.get_output_port(2), qd_ddot)
    source = builder.AddSystem(inner.Build())
    source.set_name("trajectory")
    return source
