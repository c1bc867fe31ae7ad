"""Running a scenario: `simulate(scenario) -> Result` picks the engine the
scenario names; this module is also the Diagram engine.

A Diagram run builds the Diagram once, advances Drake's `Simulator` to
`simulation.duration` and reads the `VectorLogSink`s.  The joints are checked
every CHECK_PERIOD_S of simulated time: a run where a joint passes 1e3 rad
or a state is not finite stops there and is cut at the first logged sample
past the bound (`status: diverged`, with that time).
"""

from __future__ import annotations

import sys
import time

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig

from drakesync.diagram import NetworkDiagram, build_network
from drakesync.errors import ScenarioError
from drakesync.limits import check_limits
from drakesync.native import check_native_assumptions, simulate_native
from drakesync.results import DIVERGENCE_RAD, Result, compute_metrics
from drakesync.scenario import Scenario

CHECK_PERIOD_S = 0.1      # simulated time between divergence checks
# The exact engine (`drakesync.exact`, numba) is imported where it runs: the
# Diagram FMU runs this module's Diagram engine on hosts that have only drake,
# numpy and scipy.


def _simulator_config(scenario: Scenario) -> SimulatorConfig:
    config = scenario.simulation.integrator
    return SimulatorConfig(
        integration_scheme=config.scheme, max_step_size=config.max_step,
        accuracy=config.accuracy, use_error_control=config.error_control,
        publish_every_time_step=False)


def make_simulator(net: NetworkDiagram) -> Simulator:
    """A Simulator of the Diagram with the scenario's integrator, initial
    conditions set and zero external torques; not yet initialised."""
    simulator = Simulator(net.diagram)
    ApplySimulatorConfig(_simulator_config(net.scenario), simulator)
    context = simulator.get_mutable_context()
    net.set_initial_conditions(context)
    net.fix_unconnected_inputs(context)
    return simulator


class _Progress:
    """A tqdm bar over simulated seconds, shown only on a terminal and only
    for runs that take more than a couple of seconds of wall time."""

    def __init__(self, duration: float, *, enabled: bool):
        self._duration = duration
        self._enabled = enabled and sys.stderr.isatty()
        self._bar = None
        self._start = time.perf_counter()
        self._shown = 0.0

    def update(self, t: float) -> None:
        if not self._enabled:
            return
        if self._bar is None:
            if time.perf_counter() - self._start < 2.0:
                return
            from tqdm import tqdm
            self._bar = tqdm(total=self._duration, unit="sim s", desc="simulating",
                             bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]")
        if t - self._shown >= 0.05 * self._duration or t >= self._duration:
            self._bar.update(t - self._shown)
            self._shown = t

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def on_period_grid(t: float, period: float) -> float:
    """`t` (s), moved onto the communication grid k·period where it is within
    rounding of it.  The delay lines update at k·period exactly; a time that
    misses by rounding (3 × 0.1 = 0.30000000000000004 ≠ 30 × 0.01) makes
    AdvanceTo stop a hair off the event and then take an extra integrator
    step of 1e-17 s: a whole step (3 derivative evaluations) wasted at
    every such AdvanceTo."""
    k = round(t / period)
    return k * period if abs(t - k * period) <= 1e-9 * period else t


def simulate(scenario: Scenario, *, progress: bool = False) -> Result:
    """Runs a scenario on the engine it names and returns its Result
    (`progress`: a tqdm bar on a terminal for runs longer than 2 s).
    Refuses (RunRefused) a run past the size limits before building it."""
    check_limits(scenario)
    if scenario.simulation.engine == "exact":
        from drakesync.exact import simulate_exact
        return simulate_exact(scenario)
    if scenario.simulation.engine == "native":
        check_native_assumptions(scenario)
        return simulate_native(scenario)
    start = time.perf_counter()
    net = build_network(scenario)
    simulator = make_simulator(net)
    build_time = time.perf_counter() - start
    duration = scenario.simulation.duration
    bar = _Progress(duration, enabled=progress)
    diverged_at = None
    start = time.perf_counter()
    try:
        simulator.Initialize()
        # Advancing in chunks keeps Python off the integrator's steps (a
        # monitor called every step cost 15 % of a run).
        chunks = int(np.ceil(duration / CHECK_PERIOD_S - 1e-9))
        for k in range(1, chunks + 1):
            simulator.AdvanceTo(on_period_grid(min(duration, k * CHECK_PERIOD_S),
                                               scenario.communication.period))
            bar.update(simulator.get_context().get_time())
            if _joints_diverged(net, simulator.get_context()):
                diverged_at = simulator.get_context().get_time()
                break
    except RuntimeError:
        # The integrator gives up on a state that has blown up.
        if not _joints_diverged(net, simulator.get_context(), relaxed=True):
            raise
        diverged_at = simulator.get_context().get_time()
    finally:
        bar.close()
    wall = time.perf_counter() - start
    return _collect(net, simulator, diverged_at, wall_time=wall, build_time=build_time)


def _joints_diverged(net: NetworkDiagram, context, *, relaxed: bool = False) -> bool:
    for plant in net.plants:
        q = plant.GetPositions(plant.GetMyContextFromRoot(context))
        if not np.all(np.isfinite(q)) or np.max(np.abs(q)) > DIVERGENCE_RAD:
            return True
        if relaxed and np.max(np.abs(q)) > 0.1 * DIVERGENCE_RAD:
            return True
    return False


def _collect(net: NetworkDiagram, simulator: Simulator, diverged_at, *, wall_time, build_time):
    log = net.log.FindLog(simulator.get_context())
    t = log.sample_times()
    x = net.layout.split(log.data().T)          # (T, N, n) per signal, q_d (T, n)
    if diverged_at is not None:
        # Cut the run at the first sample past the bound (checks are
        # CHECK_PERIOD_S apart; the logs say when it happened).
        q = x["q"]
        beyond = np.flatnonzero(~np.all(np.isfinite(q), axis=(1, 2))
                                | (np.max(np.abs(q), axis=(1, 2)) > DIVERGENCE_RAD))
        if len(beyond):
            end = beyond[0] + 1
            t, x = t[:end], {key: value[:end] for key, value in x.items()}
            diverged_at = float(t[-1])
    q, q_d = x["q"], x["q_d"]
    metrics = compute_metrics(t=t, q=q, q_d=q_d, diverged_at=diverged_at,
                              sim_time=simulator.get_context().get_time())
    metrics["wall_time_s"] = wall_time
    metrics["build_time_s"] = build_time
    metrics["engine"] = "diagram"
    return Result(scenario=net.scenario, t=t, q=q, v=x["v"], e2=x["e2"], tau=x["tau"],
                  q_d=q_d, metrics=metrics, schedule=net.schedule)


def check_engine_assumptions(scenario: Scenario) -> None:
    """Raises RunRefused (one line) where the engine the scenario names
    cannot run it faithfully."""
    if scenario.simulation.engine == "exact":
        from drakesync.exact import check_exact_assumptions
        check_exact_assumptions(scenario)
    elif scenario.simulation.engine == "native":
        check_native_assumptions(scenario)


def check_runnable(scenario: Scenario) -> None:
    """Everything to check before running `scenario` (RunRefused, one
    line): the size limits (`drakesync.limits`) and the named engine's
    assumptions.  `simulate` checks the limits itself; callers with several
    runs ahead (compare-delays, sweeps) check every run first."""
    check_limits(scenario)
    check_engine_assumptions(scenario)


def choose_engine(scenario: Scenario) -> str:
    """The fastest engine that runs `scenario` faithfully: exact where its
    assumptions hold, else native where a C compiler exists, else the
    Diagram."""
    from drakesync.exact import check_exact_assumptions
    for engine, check in (("exact", check_exact_assumptions), ("native", check_native_assumptions)):
        try:
            check(scenario)
        except ScenarioError:
            continue
        return engine
    return "diagram"


__all__ = ["simulate", "make_simulator", "check_engine_assumptions", "check_runnable", "choose_engine",
           "on_period_grid"]
