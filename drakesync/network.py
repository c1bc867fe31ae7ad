"""Graph maths of the robot network, and every name a user sees.

`Network.from_scenario(scenario)` turns a validated `Scenario` into arrays:
weights K and β (N×N), the weighted Laplacian Kc (15), the gains as (N, n)
arrays, the directed links j -> i with their delay in whole communication
periods (and whether their arrivals follow a schedule: lossy or jittery
links, `drakesync.schedule`), the own-history lines of the `paper` model, and
the initial messages m_i = [q_i0, e2_i0] that fill every delay
line (docs/specification.md: constant initial history).  `Network.table`
holds the links as arrays, the form every engine reads.

Indices are 0-based in code; every name a user sees is 1-based
(`robot1`, `link 2->1`) and is made here, in one place.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from drakesync.scenario import DelayModel, Scenario, gain_matrix, is_directed, varying_links


def robot_name(i: int) -> str:
    """`robot1` for index 0."""
    return f"robot{i + 1}"


def system_name(i: int, part: str) -> str:
    """The name of robot i's subsystem `part`, e.g. `robot2.controller`."""
    return f"{robot_name(i)}.{part}"


def link_name(sender: int, receiver: int) -> str:
    """`link 2->1` carries robot 2's message (index 1) to robot 1 (index 0)."""
    return f"link {sender + 1}->{receiver + 1}"


# The desired trajectory's signals, in this order everywhere (ports of the
# trajectory source, of every controller, of the FMU's leader inputs):
# q_d (rad), q̇_d (rad/s), q̈_d (rad/s²), n each.
DESIRED_SIGNALS = ("q_d", "qd_dot", "qd_ddot")

# The FMUs' owner of the leader inputs (`leader.q_d[1]`) and the Diagram's
# output port of every logged signal (`SignalLayout` order).
LEADER = "leader"
SIGNALS_PORT = "signals"


def joint_signal_name(owner: str | None, signal: str, joint: int) -> str:
    """A per-joint signal as a user sees it (the FMU variables, the
    `signals` elements): `robot1.tau_ext[1]` (owner `robot_name(0)`),
    `leader.q_d[1]` (owner LEADER), `q_d[1]` (owner None); joint 0-based in,
    1-based out."""
    return f"{owner + '.' if owner else ''}{signal}[{joint + 1}]"


def robot_signal_names(n_robots: int, signal: str, n_joints: int) -> list[list[str]]:
    """(N, n) `robotK.<signal>[j]` of every robot and joint."""
    return [[joint_signal_name(robot_name(i), signal, j) for j in range(n_joints)] for i in range(n_robots)]


def leader_signal_names(n_joints: int) -> list[list[str]]:
    """(3, n) `leader.q_d[j]`, `leader.qd_dot[j]`, `leader.qd_ddot[j]`:
    the FMUs' external desired trajectory, DESIRED_SIGNALS order."""
    return [[joint_signal_name(LEADER, key, j) for j in range(n_joints)] for key in DESIRED_SIGNALS]

# The ports every controller declares (SyncController and
# CompiledSyncController); a neighbour's and the own-history ports are named
# by the two functions below.
STATE_PORT = "state"                  # 2n: q, v of the robot
Q_PORT = "q"                          # n, rad
E2_PORT = "e2"                        # n, rad (5)/(28)
MESSAGE_PORT = "message"              # 2n: [q, e2]
VDOT_DESIRED_PORT = "vdot_desired"    # n, rad/s² (7)


def neighbor_port_name(sender: int, signal: str) -> str:
    """A controller's input for robot `sender`'s `signal` (`q`, `e2` when
    wired directly, `message` when sampled): `robot2.message`."""
    return f"{robot_name(sender)}.{signal}"


def own_history_port_name(key: int | str) -> str:
    """A controller's input for its own message on the line `key`
    (`OwnHistory.key`): `own_history 50` (50 periods late), `own_history
    robot2` (as old as the message it holds from robot 2), `own_history
    oldest`."""
    return f"own_history {key}"


def own_history_name(i: int, key: int | str, *, only: bool) -> str:
    """The line of robot i's own message (`paper` model): plain
    `robot1.own_history` when the robot has one line, else with its key."""
    return system_name(i, "own_history" if only else f"own_history {key}")


# The key of the own-history line that the Λ_i e2_i term of (29) reads on a
# robot with a scheduled incoming link: its own message as old as the
# oldest message it holds.
OLDEST = "oldest"


@dataclasses.dataclass(frozen=True)
class Link:
    """A directed link: robot `sender`'s message reaches robot `receiver`
    `steps` communication periods late (`delay` = steps·h seconds), or, when
    `scheduled`, at least that late, as the arrival schedule says (lost and
    jittered messages, `drakesync.schedule`)."""

    sender: int
    receiver: int
    steps: int
    delay: float
    scheduled: bool = False

    @property
    def name(self) -> str:
        return link_name(self.sender, self.receiver)


def laplacian(weights: np.ndarray) -> np.ndarray:
    """Kc = diag(Σ_j K_ij) − K  (15)."""
    return np.diag(weights.sum(axis=1)) - weights


def e2_of(beta: np.ndarray, q: np.ndarray) -> np.ndarray:
    """e2_i = Σ_j β_ij (q_i − q_j) (5) for positions q of shape (N, n);
    returns (N, n)."""
    return laplacian(beta) @ q


@dataclasses.dataclass(frozen=True)
class LinkTable:
    """`Network.links` as arrays, the form the engines read (L links,
    sorted by receiver, then sender; N robots).

    sender, receiver, steps (L,) int64: link j -> i and its delay S_ij in
    periods; beta, weight (L,): β_ij and K_ij; scheduled (L,) bool; ptr
    (N + 1,) int64: robot i's incoming links are ptr[i]:ptr[i + 1]; longest
    (N,) int64: S̄_i = max_j S_ij over robot i's incoming links, 0 without
    any (the line of the Λ_i e2_i term of (29)).
    """

    sender: np.ndarray
    receiver: np.ndarray
    steps: np.ndarray
    beta: np.ndarray
    weight: np.ndarray
    scheduled: np.ndarray
    ptr: np.ndarray
    longest: np.ndarray

    @property
    def max_steps(self) -> int:
        """The longest delay of any link, periods (0 without links)."""
        return int(self.steps.max(initial=0))


@dataclasses.dataclass(frozen=True)
class OwnHistory:
    """One line of a robot's own message under the `paper` model (28)-(29).

    A fixed line (`follows` empty) delays the message `steps` periods, as
    the fixed links of that length do.  A scheduled line holds the message
    sent at the oldest of the send times that the links `follows` hold at
    each period (one link: like-aged with it), so that the robot compares
    samples of the same send time (docs/specification.md).
    """

    key: int | str                  # steps, a sender's robot name, or OLDEST
    steps: int
    follows: tuple[Link, ...] = ()


@dataclasses.dataclass
class Network:
    """A scenario's network as arrays (shapes in the field comments)."""

    n_robots: int
    n_joints: int
    K: np.ndarray          # (N, N) coupling weights of (7)
    beta: np.ndarray       # (N, N) weights of e2 (5)
    Kc: np.ndarray         # (N, N) weighted Laplacian of K (15)
    kp: np.ndarray         # (N, n)
    kd: np.ndarray         # (N, n)
    lam: np.ndarray        # (N, n) Λ
    q0: np.ndarray         # (N, n) initial joints, rad
    v0: np.ndarray         # (N, n) initial velocities, rad/s
    period: float          # h, s
    model: DelayModel      # paper or local
    links: list[Link]      # every directed link, sorted by (receiver, sender)

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> Network:
        n_robots, n_joints = scenario.n_robots, scenario.n_joints
        K = np.asarray(scenario.network.weights, dtype=float)
        beta = K if scenario.network.beta is None else np.asarray(scenario.network.beta, dtype=float)
        comm = scenario.communication
        delays = np.full((n_robots, n_robots), float(comm.delay))
        if comm.link_delays is not None:
            delays = np.asarray(comm.link_delays, dtype=float)
        # Links j -> i where K_ij or β_ij > 0, row-major: by receiver, then sender.
        linked = (K > 0) | (beta > 0)
        np.fill_diagonal(linked, False)
        receivers, senders = np.nonzero(linked)
        steps = np.round(delays[senders, receivers] / comm.period).astype(np.int64)
        scheduled = varying_links(comm, n_robots)[senders, receivers]
        links = [Link(sender, receiver, s, s * comm.period, late)
                 for sender, receiver, s, late in zip(senders.tolist(), receivers.tolist(), steps.tolist(),
                                                      scheduled.tolist())]
        q0 = np.array([r.q0 for r in scenario.robots], dtype=float)
        v0 = np.array([r.v0 if r.v0 is not None else [0.0] * n_joints for r in scenario.robots])
        gains = scenario.gains
        return cls(
            n_robots=n_robots,
            n_joints=n_joints,
            K=K,
            beta=beta,
            Kc=laplacian(K),
            kp=gain_matrix(gains.kp, n_robots, n_joints),
            kd=gain_matrix(gains.kd, n_robots, n_joints),
            lam=gain_matrix(gains.lam, n_robots, n_joints),
            q0=q0,
            v0=v0,
            period=float(comm.period),
            model=comm.model,
            links=links,
        )

    @functools.cached_property
    def table(self) -> LinkTable:
        """The links as arrays (`LinkTable`), computed once."""
        links, N = self.links, self.n_robots
        receiver = np.array([link.receiver for link in links], dtype=np.int64)
        sender = np.array([link.sender for link in links], dtype=np.int64)
        steps = np.array([link.steps for link in links], dtype=np.int64)
        longest = np.zeros(N, dtype=np.int64)
        np.maximum.at(longest, receiver, steps)
        return LinkTable(
            sender=sender, receiver=receiver, steps=steps,
            beta=self.beta[receiver, sender].astype(float),
            weight=self.K[receiver, sender].astype(float),
            scheduled=np.array([link.scheduled for link in links], dtype=bool),
            ptr=np.searchsorted(receiver, np.arange(N + 1)).astype(np.int64),
            longest=longest)

    @property
    def directed(self) -> bool:
        """True when K or β is not symmetric (some robot listens to one
        that does not listen back with the same weight)."""
        return is_directed(self.K, self.beta)

    @property
    def direct(self) -> bool:
        """True when every link has zero delay and no schedule: direct
        wires, no sampling, the delay-free controller (7)."""
        return all(link.steps == 0 and not link.scheduled for link in self.links)

    @property
    def scheduled(self) -> bool:
        """True when some link's arrivals follow a schedule."""
        return any(link.scheduled for link in self.links)

    def incoming(self, i: int) -> list[Link]:
        """Links into robot i, by sender."""
        return [link for link in self.links if link.receiver == i]

    def own_history_steps(self, i: int) -> list[int]:
        """Distinct delay lengths (periods) of robot i's incoming links,
        ascending: the own-history lines of the `paper` model.  The last one
        is τ̄_i = max_j τ_ij of (29)."""
        steps = sorted({link.steps for link in self.incoming(i)})
        return steps if steps else [0]

    def own_history(self, i: int) -> list[OwnHistory]:
        """Robot i's own-history lines (`paper` model).  Without scheduled
        incoming links: one fixed line per distinct delay length
        (`own_history_steps`).  With them: fixed lines for the fixed links,
        one line like-aged with each scheduled link (key: the sender's
        name), and the OLDEST line of the Λ_i e2_i term (29)."""
        incoming = self.incoming(i)
        if not any(link.scheduled for link in incoming):
            return [OwnHistory(steps, steps) for steps in self.own_history_steps(i)]
        fixed = sorted({link.steps for link in incoming if not link.scheduled})
        return ([OwnHistory(steps, steps) for steps in fixed]
                + [OwnHistory(robot_name(link.sender), link.steps, (link,))
                   for link in incoming if link.scheduled]
                + [OwnHistory(OLDEST, max(link.steps for link in incoming), tuple(incoming))])

    def own_history_keys(self, i: int) -> tuple[list[int | str], int | str]:
        """The keys of the own-history lines robot i reads (`paper` model):
        one per incoming link (in `incoming` order), and the line of the
        Λ_i e2_i term (29): τ̄_i = max_j τ_ij, or the oldest held send time
        when a link is scheduled."""
        incoming = self.incoming(i)
        keys = [robot_name(link.sender) if link.scheduled else link.steps for link in incoming]
        if any(link.scheduled for link in incoming):
            return keys, OLDEST
        return keys, self.own_history_steps(i)[-1]

    def initial_messages(self) -> np.ndarray:
        """(N, 2n): m_i = [q_i0, e2_i0], what every robot sent before t = 0
        while resting at its initial joints."""
        return np.hstack([self.q0, e2_of(self.beta, self.q0)])
