"""Size limits of a run, checked on its plan before anything is built.

`Plan.estimate` (`drakesync.plan.estimate_memory`) counts what a Diagram run
holds for its whole length:

- delay lines: every `DiscreteTimeDelay` (one per directed link, and for the
  `paper` model one per distinct delay of a robot's incoming links, its own
  history) keeps (steps + 1)·2n doubles (`drakesync.diagram`), every
  `NetworkLink` of a lossy or jittery link (and its like-aged own-history
  line) its ring: depth·2n doubles, the depth its arrival schedule needs
  (`drakesync.schedule.ring_depth`, from the plan's schedule); none when every delay is zero (direct wiring);
- logs: samples × (4nN + n) doubles, samples = floor(duration / log_period) + 1
  (`NetworkDiagram.log`: q, v, e2, τ per robot, then q_d).

A run's memory peaks above these: `peak_bytes` multiplies them by factors
measured on diagrams/paper.yaml (RSS growth of the process): 6 for the delay
lines (delay 4000 s: 115 MB of state, 709 MB more RSS; Drake keeps copies of
the discrete state for its updates) and 2 for the logs (log_period 1e-5 s for
1 s: 21 MB of samples, 31 MB more RSS; the sink grows by doubling and the
result arrays are a copy).

`check_memory(plan)` raises `RunRefused` when `peak_bytes` passes the
memory limit:
DEFAULT_MEMORY_LIMIT_BYTES (4 GiB), or the environment variable
`DRAKESYNC_MEMORY_LIMIT` (bytes, or a number with kB, MB, GB, KiB, MiB, GiB,
e.g. `16GiB`).  `check_run_length(plan)` raises `RunRefused` past
DEFAULT_MAX_STEPS integrator steps (1e7, hours of run time), or the
environment variable `DRAKESYNC_MAX_STEPS`: a run takes at least
duration / max_step steps, one per logged sample and, for a delayed network,
one per communication period (each publish or delay-line update ends a
step; a logged sample cost about 0.7 ms on paper.yaml).
`check_limits` does both, the step count first (it needs no schedule), and
warns (`warn_if_long`) when a Diagram run will take more than LONG_RUN_S of
wall time by the costs measured on paper.yaml: DIAGRAM_SAMPLE_S per logged
sample, DIAGRAM_STEP_S per integrator step and robot.  The loader does not
call them (analysis commands
need no memory for a run): every caller that is about to run a scenario does.
"""

from __future__ import annotations

import math
import os
import re
import warnings

from drakesync.errors import RunRefused, UsageError
from drakesync.plan import MemoryEstimate, Plan, as_plan, least_steps
from drakesync.scenario import Engine as EngineName
from drakesync.scenario import Scenario

DEFAULT_MEMORY_LIMIT_BYTES = 4 * 2**30
DEFAULT_MAX_STEPS = 10_000_000
MEMORY_LIMIT_ENV = "DRAKESYNC_MEMORY_LIMIT"
MAX_STEPS_ENV = "DRAKESYNC_MAX_STEPS"
LONG_RUN_S = 60.0               # warn before a Diagram run expected to take longer
DIAGRAM_SAMPLE_S = 0.7e-3       # a logged sample (paper.yaml, measured)
DIAGRAM_STEP_S = 25e-6          # an integrator step, per robot (paper.yaml, RK3: about 75 µs for 3)

_UNITS = {"": 1, "b": 1, "kb": 10**3, "mb": 10**6, "gb": 10**9, "tb": 10**12,
          "kib": 2**10, "mib": 2**20, "gib": 2**30, "tib": 2**40}


def parse_limit(name: str, text: str, *, units: dict[str, int], expected: str) -> int:
    """The limit that environment variable `name` sets to `text`: a number,
    then optionally a unit of `units` (lower-case name -> factor), worth a
    finite amount of at least 1 (truncated to a whole number).  UsageError
    (one line naming the variable; `expected` says what a value looks like)
    otherwise: `inf`, `1e400`, `-5` and `0.5` are no limits."""
    match = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([a-zA-Z]*)\s*", text)
    if not match or match.group(2).lower() not in units:
        raise UsageError(f"{name}={text}: expected {expected}")
    value = float(match.group(1)) * units[match.group(2).lower()]
    if not 1 <= value < math.inf:
        problem = "not a finite number" if value == math.inf else "less than 1"
        raise UsageError(f"{name}={text}: {problem}; expected {expected}")
    return int(value)


def parse_size(text: str) -> int:
    """Bytes from `4294967296`, `4GiB`, `4.5 GB` (UsageError otherwise)."""
    return parse_limit(MEMORY_LIMIT_ENV, text, units=_UNITS, expected="bytes or a size such as 16GiB")


def format_size(n_bytes: float) -> str:
    """`1.5 GiB`, `320 MiB`, `12 KiB`, `800 B`."""
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n_bytes >= size:
            return f"{n_bytes / size:.3g} {unit}"
    return f"{n_bytes:.0f} B"


def memory_limit() -> int:
    """The memory limit in bytes (`DRAKESYNC_MEMORY_LIMIT` or the default)."""
    text = os.environ.get(MEMORY_LIMIT_ENV)
    return DEFAULT_MEMORY_LIMIT_BYTES if text is None else parse_size(text)


def max_steps() -> int:
    """The run-length limit in integrator steps (`DRAKESYNC_MAX_STEPS` or the
    default)."""
    text = os.environ.get(MAX_STEPS_ENV)
    if text is None:
        return DEFAULT_MAX_STEPS
    return parse_limit(MAX_STEPS_ENV, text, units={"": 1}, expected="a number of steps such as 1e8")


def check_memory(run: Plan | Scenario, *, limit_bytes: int | None = None) -> MemoryEstimate:
    """Raises RunRefused (one line, with the estimate and how to allow it)
    when the estimated peak passes `limit_bytes` (default
    `memory_limit()`); returns the estimate.  (Every check here takes a
    Plan, or a Scenario that it prepares.)"""
    plan = as_plan(run)
    estimate = plan.estimate
    limit = memory_limit() if limit_bytes is None else limit_bytes
    if estimate.peak_bytes > limit:
        raise RunRefused(
            f"{plan.where}: the run would need about {format_size(estimate.peak_bytes)} of"
            f" memory (delay lines {format_size(estimate.delay_line_bytes)} of state, logs"
            f" {format_size(estimate.log_bytes)} for {estimate.samples} samples), past the limit"
            f" of {format_size(limit)}; shorten the delays or the run, raise simulation.log_period,"
            f" or set {MEMORY_LIMIT_ENV} (e.g. 16GiB) to allow it")
    return estimate


def check_run_length(run: Plan | Scenario, *, limit_steps: int | None = None) -> int:
    """Raises RunRefused (one line) when the run needs more than
    `limit_steps` integrator steps (default `max_steps()`), before anything
    large (the arrival schedule) is drawn; returns the step count."""
    plan = as_plan(run)
    steps = least_steps(plan)
    limit = max_steps() if limit_steps is None else limit_steps
    if steps > limit:
        raise RunRefused(
            f"{plan.where}: the run takes at least {steps:.3g} integrator steps"
            f" (simulation.duration over the communication period, the log period or max_step),"
            f" past the limit of {limit:.3g}; shorten the run, lengthen the period or the step,"
            f" or set {MAX_STEPS_ENV} to allow it")
    return steps


def warn_if_long(plan: Plan) -> float:
    """The expected wall time (s) of a Diagram run of the plan; a warning
    (one line, the scenario file first) where it passes LONG_RUN_S."""
    expected = (plan.grid.n_samples * DIAGRAM_SAMPLE_S
                + least_steps(plan) * plan.network.n_robots * DIAGRAM_STEP_S)
    if plan.scenario.simulation.engine == EngineName.DIAGRAM and expected > LONG_RUN_S:
        warnings.warn(f"{plan.where}: this Diagram run takes at least {least_steps(plan):.3g} integrator"
                      f" steps and logs {plan.grid.n_samples:.3g} samples: expect about"
                      f" {expected / 60:.0f} minutes (a longer simulation.log_period, or engine: exact"
                      " or native, is faster)", stacklevel=2)
    return expected


def check_limits(run: Plan | Scenario) -> MemoryEstimate:
    """`check_run_length`, then `check_memory`, with the default limits (or
    the environment's); then `warn_if_long`."""
    plan = as_plan(run)
    check_run_length(plan)
    warn_if_long(plan)
    return check_memory(plan)
