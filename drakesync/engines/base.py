"""What every engine is: `check(plan)` and `run(plan, ...) -> Result`."""

from __future__ import annotations

import abc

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
        `options` are the engine's own (keyword-only)."""
        plan = as_plan(run)
        self.require(plan)
        return self._run(plan, **options)

    @abc.abstractmethod
    def _run(self, plan: Plan, **options) -> Result:
        """The run itself, on a plan that passed `check`."""
