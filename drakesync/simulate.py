"""Running a scenario: `simulate(run) -> Result` on the engine the scenario
names, and the one place where engines are chosen.

    simulate(scenario)            prepare, check the limits, run
    engine_of(Engine.NATIVE)      the engine object of a `simulation.engine`
    choose_engine(plan)           the fastest engine whose `check` passes

The engines (`drakesync.engines.base.Engine`): the Diagram
(`drakesync.engines.diagram`), the exact sampled-data engine
(`drakesync.exact`) and the generated C core (`drakesync.native`).
"""

from __future__ import annotations

from drakesync.engines.base import Engine
from drakesync.engines.diagram import DIAGRAM
from drakesync.errors import ScenarioError
from drakesync.limits import check_limits
from drakesync.native import NATIVE
from drakesync.plan import Plan, as_plan
from drakesync.results import Result
from drakesync.scenario import Engine as EngineName
from drakesync.scenario import Scenario

# The sweep's order of preference: the first engine that runs a plan
# faithfully is the fastest.
FASTEST_FIRST = (EngineName.EXACT, EngineName.NATIVE, EngineName.DIAGRAM)


def engine_of(name: EngineName | str) -> Engine:
    """The engine object that `simulation.engine: name` selects."""
    name = EngineName(name)
    if name == EngineName.EXACT:
        # Imported where it runs (numba): the Diagram FMU runs the Diagram
        # engine on hosts that have only drake, numpy and scipy.
        from drakesync.exact import EXACT
        return EXACT
    return NATIVE if name == EngineName.NATIVE else DIAGRAM


def check_runnable(run: Plan | Scenario) -> Plan:
    """Everything to check before running (RunRefused, one line): the size
    limits (`drakesync.limits`) and the named engine's `check`.  Returns the
    plan, for the run."""
    plan = as_plan(run)
    check_limits(plan)
    engine_of(plan.scenario.simulation.engine).require(plan)
    return plan


def choose_engine(run: Plan | Scenario) -> EngineName:
    """The fastest engine that runs the plan faithfully (FASTEST_FIRST: exact
    where its assumptions hold, else native where a C compiler exists, else
    the Diagram)."""
    plan = as_plan(run)
    return next(name for name in FASTEST_FIRST if _can_run(engine_of(name), plan))


def _can_run(engine: Engine, plan: Plan) -> bool:
    """Whether `engine.check` passes; a model file that does not load is a
    plan no engine but the Diagram tries (the run then says why)."""
    try:
        return not engine.check(plan)
    except ScenarioError:
        return engine is DIAGRAM


def simulate(run: Plan | Scenario, *, progress: bool = False, **options) -> Result:
    """Runs a plan (a Scenario is prepared first) on the engine its scenario
    names and returns its Result.  Refuses (RunRefused) a run past the size
    limits or outside the engine's assumptions before building it.
    `progress`: the Diagram engine's bar on a terminal for runs longer than
    2 s; `options`: the engine's own (`NativeEngine.run`: tau_ext, method,
    substeps, full_dynamics, signals)."""
    plan = as_plan(run)
    check_limits(plan)
    engine = engine_of(plan.scenario.simulation.engine)       # its run checks its assumptions
    if engine is DIAGRAM:
        options["progress"] = progress
    return engine.run(plan, **options)


__all__ = ["simulate", "engine_of", "check_runnable", "choose_engine", "FASTEST_FIRST"]
