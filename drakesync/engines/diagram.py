"""The Diagram engine: Drake's `Simulator` on the plan's Diagram
(`drakesync.diagram.build_network`).

A run builds the Diagram once, advances the Simulator to
`simulation.duration` and reads the `VectorLogSink`.  The joints are checked
every CHECK_PERIOD_S of simulated time: a run where a joint passes 1e3 rad or
a state is not finite stops there and is cut at the first logged sample past
the bound (`status: diverged`, with that time).
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

from drakesync import timegrid
from drakesync.diagram import NetworkDiagram, build_network
from drakesync.engines.base import Engine
from drakesync.plan import Plan
from drakesync.results import DIVERGENCE_RAD, Result, compute_metrics, make_result
from drakesync.scenario import Engine as EngineName
from drakesync.scenario import simulator_config

CHECK_PERIOD_S = 0.1      # simulated time between divergence checks
PROGRESS_DELAY_S = 2.0    # a run shorter than this shows no progress bar
NAN_INPUT = "Detected NaN in the actuation input port"    # MultibodyPlant's words


def make_simulator(net: NetworkDiagram) -> Simulator:
    """A Simulator of the Diagram with the scenario's integrator, initial
    conditions set and zero external torques; not yet initialised."""
    simulator = Simulator(net.diagram)
    ApplySimulatorConfig(simulator_config(net.scenario.simulation.integrator), simulator)
    context = simulator.get_mutable_context()
    net.set_initial_conditions(context)
    net.fix_unconnected_inputs(context)
    return simulator


class DiagramEngine(Engine):
    """Drake's Simulator on the Diagram: runs every valid scenario (model
    error, joint damping, any integrator)."""

    name = EngineName.DIAGRAM

    def check(self, plan: Plan) -> list[str]:
        return []

    def _run(self, plan: Plan, *, progress: bool = False) -> Result:
        """`progress`: a tqdm bar over simulated seconds on a terminal, for
        runs longer than PROGRESS_DELAY_S of wall time."""
        start = time.perf_counter()
        net = build_network(plan)
        simulator = make_simulator(net)
        build_time = time.perf_counter() - start
        start = time.perf_counter()
        diverged_at = _advance(net, simulator, progress=progress)
        wall = time.perf_counter() - start
        result = _collect(net, simulator, diverged_at)
        result.metrics.wall_time_s, result.metrics.build_time_s = wall, build_time
        return result


def _advance(net: NetworkDiagram, simulator: Simulator, *, progress: bool) -> float | None:
    """Advances to the end in chunks of CHECK_PERIOD_S (Python stays off the
    integrator's steps: a monitor called every step cost 15 % of a run);
    the time the joints diverged, or None."""
    from tqdm import tqdm  # here: the Diagram FMU imports this module on hosts without tqdm
    grid = net.plan.grid
    context = simulator.get_context()
    with tqdm(total=grid.duration, unit="sim s", desc="simulating", delay=PROGRESS_DELAY_S,
              disable=None if progress else True, leave=False,
              bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]") as bar:
        try:
            simulator.Initialize()
            for k in range(1, timegrid.covering_steps(grid.duration, CHECK_PERIOD_S) + 1):
                simulator.AdvanceTo(timegrid.snap(min(grid.duration, k * CHECK_PERIOD_S), grid.period))
                bar.update(context.get_time() - bar.n)
                if _joints_diverged(net, context):
                    return context.get_time()
        except RuntimeError as e:
            # The integrator gives up on a state that has blown up, or the
            # plant refuses a torque that has (NaN: weights of 1e300).
            if not (_joints_diverged(net, context, relaxed=True) or NAN_INPUT in str(e)):
                raise
            return context.get_time()
    return None


def _joints_diverged(net: NetworkDiagram, context, *, relaxed: bool = False) -> bool:
    for plant in net.plants:
        q = plant.GetPositions(plant.GetMyContextFromRoot(context))
        if not np.all(np.isfinite(q)) or np.max(np.abs(q)) > DIVERGENCE_RAD:
            return True
        if relaxed and np.max(np.abs(q)) > 0.1 * DIVERGENCE_RAD:
            return True
    return False


def _collect(net: NetworkDiagram, simulator: Simulator, diverged_at: float | None) -> Result:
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
    q_d = x.pop("q_d")
    metrics = compute_metrics(t=t, q=x["q"], q_d=q_d, diverged_at=diverged_at,
                              sim_time=simulator.get_context().get_time(), engine=EngineName.DIAGRAM)
    return make_result(scenario=net.scenario, metrics=metrics, t=t, q_d=q_d, signals=x,
                       schedule=net.schedule)


DIAGRAM = DiagramEngine()
