"""A prepared run: `prepare(scenario) -> Plan`, everything a scenario implies,
derived once and read by every engine, FMU, sweep worker and analysis.

    Scenario ──prepare──▶ Plan ──engine.run──▶ Result

A `Plan` holds the scenario's `Network` (with its link arrays,
`Network.table`), its `TimeGrid` (periods, logging instants), the arms'
controller models (`ArmModel`: each distinct model file parsed once, with
its masses scaled by `controller_model.mass_scale`), the arrival `Schedule`
of lost and late messages and the run's size estimate (`MemoryEstimate`).
The arms, the schedule and the estimate are derived on first use and kept:
an analysis that needs no arm model parses none, a run past the step limit
is refused before its schedule is drawn.  `plan.robot(i)` is one robot's
part of the plan (its arm, gains and incoming links), for what is built
robot by robot.

docs/specification.md defines what each part means.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np

from drakesync import arm, dynamics, timegrid
from drakesync.errors import RunRefused
from drakesync.network import Link, Network, OwnHistory, robot_name
from drakesync.scenario import DelayModel, Scenario
from drakesync.schedule import Schedule, make_schedule, ring_depth


@dataclasses.dataclass(frozen=True)
class TimeGrid:
    """The run's clocks: `duration` (s), the communication period `period`
    h (s) and the log period (s)."""

    duration: float
    period: float
    log_period: float

    @property
    def n_periods(self) -> int:
        """Periods k = 0 … floor(duration / h): every update of a run."""
        return timegrid.instants(self.duration, self.period)

    @property
    def n_steps(self) -> int:
        """Whole periods a run advances (n_periods − 1)."""
        return self.n_periods - 1

    @functools.cached_property
    def log_times(self) -> np.ndarray:
        """(T,) s: the logging instants 0, p, 2p, … ≤ duration, on the
        communication grid where within rounding of it."""
        return timegrid.sample_times(self.duration, self.log_period, period=self.period)

    @property
    def n_samples(self) -> int:
        return len(self.log_times)

    @property
    def log_every(self) -> int | None:
        """The log period in whole communication periods (None where it is
        not a whole number of them)."""
        if not timegrid.is_multiple(self.log_period, self.period):
            return None
        return int(timegrid.whole_periods(self.log_period, self.period))

    @property
    def torque_periods(self) -> int:
        """Periods whose external torques a run holds: (t_k, t_k+1] covering
        the run."""
        return timegrid.covering_steps(self.duration, self.period)

    def substeps(self, max_step: float) -> int:
        """Integrator steps per period so that none is longer than
        `max_step` (s)."""
        return max(1, timegrid.covering_steps(self.period, max_step))


@dataclasses.dataclass(frozen=True, eq=False)
class ArmModel:
    """One distinct arm model file of a scenario, parsed once: the robots
    that load it (0-based), and the controller's model of it, a finalized
    free-standing `MultibodyPlant` with a context whose masses are scaled by
    `controller_model.mass_scale` (`arm.make_controller_model`)."""

    file: Path
    robots: tuple[int, ...]
    plant: object                   # pydrake MultibodyPlant
    context: object                 # its Context, masses scaled

    def damped_joint(self) -> str | None:
        """The name of the first joint with damping, or None."""
        from pydrake.multibody.tree import JointIndex

        for k in range(self.plant.num_joints()):
            joint = self.plant.get_joint(JointIndex(k))
            if np.any(joint.default_damping_vector() != 0):
                return joint.name()
        return None


@dataclasses.dataclass(frozen=True, eq=False)
class RobotPlan:
    """Robot `index`'s part of a plan (0-based; `name` `robot1` …): its arm,
    its gains (n,), its initial state (n,), its incoming links and, for the
    `paper` delay model, its own-history lines."""

    index: int
    arm: ArmModel
    kp: np.ndarray
    kd: np.ndarray
    lam: np.ndarray
    q0: np.ndarray
    v0: np.ndarray
    incoming: tuple[Link, ...]
    own_history: tuple[OwnHistory, ...]

    @property
    def name(self) -> str:
        return robot_name(self.index)


@dataclasses.dataclass(frozen=True, eq=False)
class Plan:
    """A scenario prepared for running (module doc).  Build it with
    `prepare`; every field and property is derived from `scenario` once."""

    scenario: Scenario
    network: Network
    grid: TimeGrid

    @property
    def where(self) -> str:
        """What a message about this run starts with: the scenario file (or
        the scenario's name)."""
        return self.scenario.source or self.scenario.name

    @functools.cached_property
    def arms(self) -> tuple[ArmModel, ...]:
        """The distinct arm models, in the order their first robot appears;
        ScenarioError (one line) where a model file does not load."""
        models = []
        for robots in arm.robots_by_model(self.scenario).values():
            plant, context = arm.make_controller_model(scenario=self.scenario, robot_index=robots[0])
            models.append(ArmModel(file=arm.arm_model_file(self.scenario, robots[0]),
                                   robots=tuple(robots), plant=plant, context=context))
        return tuple(models)

    @functools.cached_property
    def robot_model(self) -> np.ndarray:
        """(N,) int32: the index into `arms` of each robot's arm model."""
        index = np.zeros(self.network.n_robots, dtype=np.int32)
        for k, model in enumerate(self.arms):
            index[list(model.robots)] = k
        return index

    def model_key(self, model: ArmModel) -> str:
        """`<scenario file>: robots[i].model` of the first robot that loads
        `model`: what a message about the model starts with."""
        return f"{self.where}: robots[{model.robots[0]}].model"

    def unsupported_joints(self, *, engine: str) -> list[str]:
        """One line per arm model with a joint that the recursive dynamics
        of the native and exact engines (`drakesync.dynamics`:
        revolute and fixed joints) does not take; `engine` names who
        refuses."""
        reasons = []
        for model in self.arms:
            try:
                dynamics.arm_tables(model.plant, context=model.context, where=self.model_key(model),
                                    engine=engine)
            except RunRefused as e:
                reasons.append(str(e))
        return reasons

    def arm_of(self, i: int) -> ArmModel:
        """Robot i's arm model."""
        return self.arms[int(self.robot_model[i])]

    @functools.cached_property
    def schedule(self) -> Schedule | None:
        """The arrival schedule over the run's periods (drawn, or replayed
        from `communication.schedule`); None when no link is scheduled."""
        return make_schedule(self.scenario, self.network, n_periods=self.grid.n_periods)

    @property
    def held(self) -> np.ndarray:
        """(n_periods, L) int64 held send periods, (0, L) without a
        schedule (the engines' form of `schedule`)."""
        if self.schedule is None:
            return np.zeros((0, len(self.network.links)), dtype=np.int64)
        return self.schedule.held

    @functools.cached_property
    def estimate(self) -> MemoryEstimate:
        """The run's size (`estimate_memory`)."""
        return estimate_memory(self)

    def robot(self, i: int) -> RobotPlan:
        """Robot i's part of the plan."""
        net = self.network
        own = tuple(net.own_history(i)) if not net.direct else ()
        return RobotPlan(index=i, arm=self.arm_of(i), kp=net.kp[i], kd=net.kd[i], lam=net.lam[i],
                         q0=net.q0[i], v0=net.v0[i], incoming=tuple(net.incoming(i)), own_history=own)


# --- the size of a run (drakesync.limits checks it against the limits) ------

BYTES_PER_DOUBLE = 8
# Peak RSS growth over the data, measured on diagrams/paper.yaml: 6 for the
# delay lines (Drake keeps copies of the discrete state for its updates), 2
# for the logs (the sink grows by doubling; the result arrays are a copy).
DELAY_LINE_PEAK_FACTOR = 6
LOG_PEAK_FACTOR = 2


@dataclasses.dataclass(frozen=True)
class MemoryEstimate:
    """What a Diagram run of a scenario holds (bytes) and how long it is."""

    delay_line_bytes: int      # every DiscreteTimeDelay's state
    log_bytes: int             # the logged samples
    samples: int               # logged samples (t = 0 included)
    min_steps: int             # integrator steps at least

    @property
    def peak_bytes(self) -> int:
        """What the run's process grows by, about (measured factors)."""
        return DELAY_LINE_PEAK_FACTOR * self.delay_line_bytes + LOG_PEAK_FACTOR * self.log_bytes


def estimate_memory(run: Plan | Scenario) -> MemoryEstimate:
    """The memory and least number of integrator steps of a Diagram run of
    the plan (a Scenario is prepared; `drakesync.limits` explains the
    counts; a plan keeps it as `plan.estimate`)."""
    plan = as_plan(run)
    network, grid = plan.network, plan.grid
    n, n_robots = network.n_joints, network.n_robots
    schedule = plan.schedule

    def slots(steps: int, follows: tuple) -> int:
        """Messages a line keeps: steps + 1, or its schedule's ring depth."""
        return ring_depth(schedule.column(follows)) if follows else steps + 1

    lines = []                                   # messages kept by every delay line
    if not network.direct:
        lines = [slots(link.steps, (link,) if link.scheduled else ()) for link in network.links]
        if network.model == DelayModel.PAPER:
            lines += [slots(line.steps, line.follows)
                      for i in range(n_robots) for line in network.own_history(i)]
    return MemoryEstimate(
        delay_line_bytes=sum(slots * 2 * n for slots in lines) * BYTES_PER_DOUBLE,
        log_bytes=grid.n_samples * (4 * n * n_robots + n) * BYTES_PER_DOUBLE,
        samples=grid.n_samples,
        min_steps=least_steps(plan))


def least_steps(plan: Plan) -> int:
    """The fewest integrator steps of a Diagram run: duration / max_step,
    one per logged sample and, for a delayed network, one per period."""
    grid = plan.grid
    steps = max(timegrid.covering_steps(grid.duration, plan.scenario.simulation.integrator.max_step),
                grid.n_samples - 1)
    return steps if plan.network.direct else max(steps, grid.torque_periods)



def prepare(scenario: Scenario) -> Plan:
    """The scenario's `Plan` (a validated Scenario: `load_scenario` and
    `scenario_from_dict` validate)."""
    sim = scenario.simulation
    grid = TimeGrid(duration=float(sim.duration), period=float(scenario.communication.period),
                    log_period=float(sim.log_period))
    return Plan(scenario=scenario, network=Network.from_scenario(scenario), grid=grid)


def as_plan(run: Scenario | Plan) -> Plan:
    """`run` prepared (a Plan is returned as it is)."""
    return run if isinstance(run, Plan) else prepare(run)
