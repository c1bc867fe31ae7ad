"""Validation of a typed `Scenario`, one function per section.

Shapes N and n, signs, a spanning tree for a directed graph, probabilities
of loss and jitter, delays that are whole multiples of the communication
period, a `name` that is a plain file name: anything wrong raises
`ScenarioError` naming the key path.  Values that are legal but probably
not meant (a delay or a period longer than the run, a `link_delays` entry
where there is no link, a duration off the log grid) give one-line
`warnings.warn`s that name the scenario's file.
"""

import math
import warnings
from pathlib import Path

import numpy as np

from drakesync.errors import ScenarioError
from drakesync.scenario.schema import (
    CHAIN_HINT,
    INTEGRATORS,
    MAX_JITTER_PERIODS,
    UNUSABLE_SCHEMES,
    Communication,
    ControllerKind,
    ControllerModel,
    DelayModel,
    Engine,
    Gains,
    Integrator,
    LossModel,
    NetworkConfig,
    Scenario,
    Simulation,
    Trajectory,
    choices,
    gain_matrix,
    model_path,
    schedule_path,
    show,
    trajectory_vector,
    varying_links,
    yaml_key,
)
from drakesync.timegrid import instants, is_multiple


def _fail(path: str, what: str):
    raise ScenarioError(f"{path}: {what}")


def _warn(scenario: Scenario, path: str, what: str) -> None:
    warnings.warn(f"{scenario.source}: {path}: {what}", stacklevel=3)


def validate(scenario: Scenario) -> None:
    """Checks values section by section (ScenarioError), then warns about
    legal values that are probably not meant."""
    _check_name(scenario.name)
    _check_robots(scenario)
    n_robots, n_joints = scenario.n_robots, scenario.n_joints
    _check_gains(scenario.gains, n_robots, n_joints)
    _check_network(scenario.network, n_robots)
    _check_communication(scenario.communication, n_robots)
    _check_schedule_file(scenario)
    _check_trajectory(scenario.trajectory, n_joints)
    _check_simulation(scenario.simulation)
    _check_controller_model(scenario.controller_model)
    _warn_timing(scenario)
    _warn_aliased(scenario)


def _warn_aliased(scenario: Scenario) -> None:
    """q_d faster than the messages can carry: a joint frequency ω above the
    Nyquist frequency π/h of the communication period h (the sampled
    messages alias it, and the Diagram's integrator crawls)."""
    omega = trajectory_vector(scenario.trajectory.frequency, scenario.n_joints)
    amplitude = trajectory_vector(scenario.trajectory.amplitude, scenario.n_joints)
    nyquist = math.pi / scenario.communication.period
    fast = np.flatnonzero((omega > nyquist) & (amplitude != 0))
    if len(fast):
        _warn(scenario, "trajectory.frequency", f"{omega[fast[0]]:g} rad/s (joint {fast[0] + 1}) is above"
              f" the Nyquist frequency π/h = {nyquist:.4g} rad/s of communication.period: the sampled"
              " messages cannot follow q_d, and a Diagram run takes minutes")


def _check_name(name: str) -> None:
    """The name becomes a folder and file name (`results/<name>/`)."""
    if not name.strip():
        _fail("name", "must not be empty (it names the result folder)")
    if any(c in name for c in "/\\") or name in (".", "..") or any(ord(c) < 32 for c in name):
        _fail("name", f"{show(name)} must be a plain file name (no '/', '\\', control"
              " characters, '.' or '..'): it names the result folder")


def _is_file(path: Path) -> bool:
    try:
        return path.is_file()
    except (OSError, ValueError):       # a name too long, a NUL character
        return False


def _check_robots(scenario: Scenario) -> None:
    robots = scenario.robots
    if not robots:
        _fail("robots", "at least one robot is needed")
    if not robots[0].q0:
        _fail("robots[0].q0", "needs one initial angle per joint")
    names = set()
    for k, robot in enumerate(robots):
        _check_robot(scenario, k, names)
        names.add(robot.name)


def _check_robot(scenario: Scenario, k: int, names: set[str]) -> None:
    robot, n_joints = scenario.robots[k], scenario.n_joints
    if not robot.name:
        _fail(f"robots[{k}].name", "missing key (a name for the robot)")
    if robot.name in names:
        _fail(f"robots[{k}].name", f"'{robot.name}' is used twice")
    if len(robot.q0) != n_joints:
        _fail(f"robots[{k}].q0", f"has {len(robot.q0)} angles, robot 1 has {n_joints}"
              " (every robot needs the same number of joints)")
    if robot.v0 is not None and len(robot.v0) != n_joints:
        _fail(f"robots[{k}].v0", f"must have {n_joints} numbers")
    if robot.model is not None and not _is_file(model_path(scenario, k)):
        _fail(f"robots[{k}].model", f"no such model file {show(robot.model)}"
              f" (paths are relative to the scenario file)")


def _check_gains(gains: Gains, n_robots: int, n_joints: int) -> None:
    for key, symbol in (("kp", "Kp"), ("kd", "Kd"), ("lam", "Λ")):
        path = f"gains.{yaml_key(Gains, key)}"
        value = getattr(gains, key)
        rows = len(value)
        widths = {len(row) for row in value}
        if rows == 1 and widths == {1}:
            pass
        elif rows != n_robots:
            _fail(path, f"has {rows} entries, expected one number, {n_robots} numbers"
                  f" (one per robot) or {n_robots} lists of {n_joints}")
        elif widths not in ({1}, {n_joints}):
            _fail(path, f"each robot's list must have {n_joints} numbers (one per joint)")
        if np.any(gain_matrix(value, n_robots, n_joints) <= 0):
            _fail(path, f"{symbol} must be positive")


def _check_matrix(path: str, value, n: int) -> np.ndarray:
    if len(value) != n or any(len(row) != n for row in value):
        _fail(path, f"must be a {n}×{n} matrix (one row and column per robot)")
    return np.asarray(value, dtype=float)


def _check_weights(path: str, value, n: int) -> np.ndarray:
    m = _check_matrix(path, value, n)
    if np.any(m < 0):
        _fail(path, "weights must be non-negative")
    if np.any(np.diag(m) != 0):
        _fail(path, "the diagonal must be zero (no robot is linked to itself)")
    return m


def is_directed(weights, beta=None) -> bool:
    """True where K or β ((N, N) arrays or nested lists; β None: β = K) is
    not symmetric: a directed graph (K_ij > 0: robot i listens to robot j)."""
    return any(m is not None and not np.array_equal(np.asarray(m, float), np.asarray(m, float).T)
               for m in (weights, beta))


def _listens(weights, beta=None) -> np.ndarray:
    """(N, N) bool: robot i receives from robot j (K_ij > 0 or β_ij > 0)."""
    listens = np.asarray(weights, float) > 0
    return listens if beta is None else listens | (np.asarray(beta, float) > 0)


def graph_components(weights, beta=None) -> list[list[int]]:
    """The connected components of the graph of K and β, its links taken
    both ways: lists of 0-based robot indices, ascending, ordered by their
    first robot."""
    import scipy.sparse.csgraph

    _, label = scipy.sparse.csgraph.connected_components(_listens(weights, beta), directed=True,
                                                         connection="weak")
    return sorted((np.flatnonzero(label == g).tolist() for g in set(label.tolist())), key=min)


def warn_if_disconnected(scenario: Scenario) -> list[list[int]]:
    """Warns (one line naming the scenario's file) where the graph falls
    apart into groups that never hear from each other; returns the
    components (`graph_components`)."""
    network = scenario.network
    groups = graph_components(network.weights, network.beta)
    if len(groups) > 1:
        names = "; ".join(", ".join(f"robot{i + 1}" for i in group) for group in groups)
        _warn(scenario, "network.weights", f"the network graph is disconnected ({names}): robots in"
              " different components cannot synchronise")
    return groups


def _check_network(network: NetworkConfig, n_robots: int) -> None:
    """Weights ≥ 0 with a zero diagonal; an asymmetric K or β (a directed
    graph: K_ij > 0, robot i listens to robot j) needs a spanning tree, a
    robot whose messages reach every robot (a disconnected undirected graph
    only warns, `warn_if_disconnected`)."""
    K = _check_weights("network.weights", network.weights, n_robots)
    if network.beta is not None:
        _check_weights("network.beta", network.beta, n_robots)
    if not is_directed(K, network.beta):
        return
    roots = _root_groups(_listens(K, network.beta))
    if len(roots) > 1:
        groups = "; ".join("{" + ", ".join(f"robot{i + 1}" for i in g) + "}" for g in roots)
        path = "network.weights" if network.beta is None else "network.weights, network.beta"
        _fail(path, f"the directed graph has no spanning tree (no robot's messages reach every"
              f" robot): the groups {groups} listen to no robot outside themselves, so they"
              " cannot synchronise")


def _root_groups(listens: np.ndarray) -> list[list[int]]:
    """The strongly connected groups of robots that listen to no robot
    outside the group (`listens[i, j]`: robot i receives from robot j); the
    graph has a spanning tree exactly when there is one such group."""
    import scipy.sparse.csgraph

    _, label = scipy.sparse.csgraph.connected_components(listens, directed=True, connection="strong")
    receiver, sender = np.nonzero(listens)
    fed = set(label[receiver[label[receiver] != label[sender]]].tolist())
    return sorted((np.flatnonzero(label == g).tolist() for g in set(label.tolist()) - fed), key=min)


def _check_communication(comm: Communication, n_robots: int) -> None:
    if comm.period <= 0:
        _fail("communication.period", f"must be positive, got {comm.period}")
    if comm.model not in tuple(DelayModel):
        _fail("communication.model", f"unknown delay model {show(comm.model)}"
              f" (use one of: {choices(DelayModel)})")
    if comm.delay < 0:
        _fail("communication.delay", f"must be non-negative, got {comm.delay}")
    if not is_multiple(comm.delay, comm.period):
        _fail("communication.delay", f"{comm.delay} s is not a whole number of"
              f" communication periods h = {comm.period} s")
    if comm.link_delays is not None:
        _check_link_delays(comm, n_robots)
    _check_loss(comm, n_robots)
    _check_jitter(comm.jitter)
    if not 0 <= comm.seed < 2**63:
        _fail("communication.seed", f"must be a whole number in [0, 2^63), got {comm.seed}")


def _check_probability(path: str, value: float) -> None:
    if not 0 <= value <= 1:
        _fail(path, f"must be a probability in [0, 1], got {value}")


def _check_loss(comm: Communication, n_robots: int) -> None:
    if comm.loss_model not in tuple(LossModel):
        _fail("communication.loss_model", f"unknown loss model {show(comm.loss_model)}"
              f" (use one of: {choices(LossModel)})")
    if comm.loss_model == LossModel.GILBERT_ELLIOTT:
        _check_chain(comm)
    elif comm.gilbert_elliott is not None:
        _fail("communication.gilbert_elliott", "is only read with loss_model: gilbert_elliott"
              f" (loss_model is {comm.loss_model})")
    if comm.loss is None:
        return
    loss = np.asarray(comm.loss, dtype=float) if len(comm.loss) == 1 and len(comm.loss[0]) == 1 \
        else _check_matrix("communication.loss", comm.loss, n_robots)
    for i, j in np.argwhere(~((loss >= 0) & (loss <= 1)))[:1]:
        where = "communication.loss" if loss.shape == (1, 1) else f"communication.loss[{i}][{j}]"
        _check_probability(where, loss[i, j])


def _check_chain(comm: Communication) -> None:
    """`loss_model: gilbert_elliott`: the chain given (as a file must give
    its `good_to_bad` and `bad_to_good`), probabilities, a chain that moves."""
    chain = comm.gilbert_elliott
    if chain is None:
        _fail("communication.gilbert_elliott", f"missing key ({CHAIN_HINT})")
    if comm.loss is not None:
        _fail("communication.loss", "loss_model gilbert_elliott draws the losses from"
              " communication.gilbert_elliott: leave out communication.loss")
    for key in ("good_to_bad", "bad_to_good", "loss_good", "loss_bad"):
        _check_probability(f"communication.gilbert_elliott.{key}", getattr(chain, key))
    if chain.good_to_bad + chain.bad_to_good == 0:
        _fail("communication.gilbert_elliott", "good_to_bad and bad_to_good are both 0:"
              " the chain never changes state (give one of them > 0)")


def _check_jitter(jitter: list[float] | None) -> None:
    if jitter is None:
        return
    p = np.asarray(jitter, dtype=float)
    if len(p) == 0 or len(p) > MAX_JITTER_PERIODS + 1:
        _fail("communication.jitter", f"needs 1 to {MAX_JITTER_PERIODS + 1} probabilities"
              " (of 0, 1, ... extra periods)")
    for k in np.flatnonzero(p < 0)[:1]:
        _fail(f"communication.jitter[{k}]", f"{p[k]:g} is negative: the probabilities of 0, 1, ..."
              " extra periods must be ≥ 0 and sum to 1")
    with np.errstate(over="ignore"):
        total = p.sum()
    if abs(total - 1) > 1e-9:
        _fail("communication.jitter", f"the probabilities of 0, 1, ... extra periods must be"
              f" ≥ 0 and sum to 1 (they sum to {total:g})")


def _check_link_delays(comm: Communication, n_robots: int) -> None:
    d = _check_matrix("communication.link_delays", comm.link_delays, n_robots)
    for i, j in np.argwhere(d < 0)[:1]:
        _fail(f"communication.link_delays[{i}][{j}]", f"must be non-negative, got {d[i, j]}")
    for i, j in np.argwhere(~is_multiple(d, comm.period))[:1]:
        _fail(f"communication.link_delays[{i}][{j}]", f"{d[i, j]} s is not a whole"
              f" number of communication periods h = {comm.period} s")


def _check_schedule_file(scenario: Scenario) -> None:
    path = schedule_path(scenario)
    if path is not None and not _is_file(path):
        _fail("communication.schedule", f"no such schedule file {show(scenario.communication.schedule)}"
              " (paths are relative to the scenario file)")


def _check_trajectory(trajectory: Trajectory, n_joints: int) -> None:
    for key in ("amplitude", "frequency", "phase", "offset"):
        if len(getattr(trajectory, key)) not in (1, n_joints):
            _fail(f"trajectory.{key}", f"must be one number or {n_joints} numbers (one per joint)")


def _check_simulation(sim: Simulation) -> None:
    if sim.duration <= 0:
        _fail("simulation.duration", f"must be positive, got {sim.duration}")
    if sim.log_period <= 0:
        _fail("simulation.log_period", f"must be positive, got {sim.log_period}")
    if sim.log_period >= sim.duration:
        _fail("simulation.log_period", f"{sim.log_period:g} s is not shorter than"
              f" simulation.duration = {sim.duration:g} s (a run needs samples after t = 0)")
    if sim.controller not in tuple(ControllerKind):
        _fail("simulation.controller", f"unknown controller {show(sim.controller)}"
              f" (use one of: {choices(ControllerKind)})")
    if sim.engine not in tuple(Engine):
        _fail("simulation.engine", f"unknown engine {show(sim.engine)}"
              f" (use one of: {choices(Engine)})")
    _check_integrator(sim.integrator)


def _check_integrator(integ: Integrator) -> None:
    if integ.scheme in UNUSABLE_SCHEMES:
        _fail("simulation.integrator.scheme", f"{integ.scheme} cannot be used here:"
              f" {UNUSABLE_SCHEMES[integ.scheme]}")
    if integ.scheme not in INTEGRATORS:
        _fail("simulation.integrator.scheme", f"unknown scheme {show(integ.scheme)}"
              f" (use one of: {choices(INTEGRATORS)})")
    if not 0 < integ.accuracy < 1:
        _fail("simulation.integrator.accuracy", f"must be in (0, 1), got {integ.accuracy:g}: the"
              " target relative accuracy of error-controlled schemes (e.g. 1e-4)")
    if integ.max_step <= 0:
        _fail("simulation.integrator.max_step", "must be positive")


def _check_controller_model(model: ControllerModel) -> None:
    if model.mass_scale <= 0:
        _fail("controller_model.mass_scale", "must be positive")


def _warn_unlinked(scenario: Scenario, key: str, value: np.ndarray) -> None:
    """A per-link `communication.<key>` entry (row sender, column receiver)
    set where no link is."""
    unit = " s" if key == "link_delays" else ""
    if scenario.n_robots == 1:
        for i, j in np.argwhere(value != 0)[:1]:
            _warn(scenario, f"communication.{key}", f"{value[i, j]:g}{unit} is ignored: a network of"
                  " one robot has no links")
        return
    listens = _listens(scenario.network.weights, scenario.network.beta)
    for i, j in np.argwhere((value != 0) & ~listens.T)[:1]:
        why = ("it is on the diagonal" if i == j else f"robots {i + 1} and {j + 1} are not linked"
               if not listens[i, j] else f"robot {j + 1} does not listen to robot {i + 1}")
        _warn(scenario, f"communication.{key}[{i}][{j}]", f"{value[i, j]:g}{unit} is ignored: {why}")


def _warn_timing(scenario: Scenario) -> None:
    """Warnings for a valid scenario: delays and periods past the end of the
    run, per-link entries where no link is, keys that are not read, a
    duration off the log grid."""
    comm, sim = scenario.communication, scenario.simulation
    delays = np.asarray(comm.link_delays if comm.link_delays is not None else comm.delay, float)
    if np.max(delays) > sim.duration:
        path = "communication.link_delays" if comm.link_delays is not None else "communication.delay"
        _warn(scenario, path, f"a delay of {np.max(delays):g} s is longer than the run"
              f" (simulation.duration = {sim.duration:g} s): that message never arrives")
    if comm.period > sim.duration:
        _warn(scenario, "communication.period", f"{comm.period:g} s is longer than the run"
              f" (simulation.duration = {sim.duration:g} s): no message is sent after t = 0")
    for key in ("link_delays", "loss"):
        value = getattr(comm, key)
        if value is not None and len(value) == scenario.n_robots:
            _warn_unlinked(scenario, key, np.asarray(value, float))
    _warn_unread(scenario)
    if not is_multiple(sim.duration, sim.log_period):
        last = (instants(sim.duration, sim.log_period) - 1) * sim.log_period
        _warn(scenario, "simulation.duration", f"{sim.duration:g} s is not a whole number of"
              f" log periods ({sim.log_period:g} s): the last sample is at {last:g} s")


def _warn_unread(scenario: Scenario) -> None:
    """Keys that nothing reads: the Python controller on the exact or
    native engine; `delay` beside `link_delays`;
    the loss, jitter and seed beside a replayed `schedule`; a seed where no
    link is lossy or jittery."""
    comm, sim = scenario.communication, scenario.simulation
    if sim.controller == ControllerKind.PYTHON and sim.engine != Engine.DIAGRAM:
        _warn(scenario, "simulation.controller", f"python is not read by engine {sim.engine}, which runs"
              " the controller's equations itself (only engine: diagram builds a controller system)")
    if comm.link_delays is not None and comm.delay != 0:
        _warn(scenario, "communication.delay", f"{comm.delay:g} s is not read: communication.link_delays"
              " set every link's delay (leave delay out)")
    if comm.schedule is not None:
        given = {"loss": comm.loss is not None, "jitter": comm.jitter is not None, "seed": comm.seed != 0,
                 "gilbert_elliott": comm.gilbert_elliott is not None}
        for key in (key for key, is_given in given.items() if is_given):
            _warn(scenario, f"communication.{key}", f"not read: communication.schedule replays"
                  f" {show(comm.schedule)}, whose arrivals are drawn already (leave {key} out)")
    elif comm.seed != 0 and not np.any(varying_links(comm, scenario.n_robots)):
        _warn(scenario, "communication.seed", "not read: no link is lossy or jittery"
              " (communication.loss, communication.jitter, loss_model gilbert_elliott), so every seed"
              " gives the same run")
