"""What every engine is: `check(plan)` and `run(plan, ...) -> Result`."""

from __future__ import annotations

import abc
import warnings

from drakesync import arm
from drakesync.errors import RunRefused
from drakesync.plan import Plan, as_plan
from drakesync.results import Result
from drakesync.scenario import Engine as EngineName
from drakesync.scenario import Scenario


class Engine(abc.ABC):
    """An engine: `name` the `simulation.engine` value that selects it."""

    name: EngineName

    @abc.abstractmethod
    def check(self, plan: Plan) -> list[str]:
        """Why this engine cannot run `plan` faithfully: one line each,
        naming the scenario file, the key and what to use instead (empty:
        it can).  ScenarioError where an arm model does not load."""

    def require(self, run: Plan | Scenario) -> None:
        """Raises RunRefused with the first reason of `check`, if any (a
        Scenario is prepared first)."""
        reasons = self.check(as_plan(run))
        if reasons:
            raise RunRefused(reasons[0])

    def run(self, run: Plan | Scenario, **options) -> Result:
        """Runs the plan (a Scenario is prepared first) after `require`;
        `options` are the engine's own (keyword-only).  Warns once per arm
        model whose limits the run passed (`warn_passed_limits`: no engine
        applies them, docs/specification.md, Limits)."""
        plan = as_plan(run)
        self.require(plan)
        result = self._run(plan, **options)
        warn_passed_limits(plan, result)
        return result

    @abc.abstractmethod
    def _run(self, plan: Plan, **options) -> Result:
        """The run itself, on a plan that passed `check`."""


def warn_passed_limits(plan: Plan, result: Result) -> None:
    """Warns once per arm model whose robots went past the model's joint
    position or effort limits in `result` (`arm.passed_limits`: no engine
    applies them)."""
    if "q" not in result.logged:
        return
    tau = result.tau if "tau" in result.logged else None
    for line in arm.passed_limits(arms=plan.arms, where=plan.where, t=result.t, q=result.q, tau=tau):
        warnings.warn(line, stacklevel=3)
