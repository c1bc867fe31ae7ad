"""Mean-square stability of the sampled loop under random packet loss, and
the period map of any periodic schedule of message ages.

With Bernoulli loss and no jitter, message m of link l = (j → i) arrives at
period m + S_l with probability 1 − p_l, independently of everything else,
and the receiver keeps the newest one it has (`drakesync.schedule`).  Hold,
per link, the values of the message it uses (a register R_l: the sender's
x_j and e2_j at the send time and, for the `paper` model, the receiver's
own like-aged x_i, e2_i), and keep the last S_max periods of every robot's
messages in a ring: at period k each link's register is reloaded from the
ring (message k − S_l) when it arrives (σ_l = 1) and kept when it is lost
(σ_l = 0).  The loop is then the jump-linear system

    ξ_{k+1} = A_σ ξ_k,   σ ∈ {0, 1}^L drawn independently every period,

on ξ = (X (3N: x, ẋ, w per robot, as in sampled.py), u_e of the last
period (N), the ring of x and e2 (2N·S_max), the registers), with one period
of the sampled loop (sampled.py's Φ, Γ) in each A_σ.  It is mean-square
stable (E|ξ_k|² → 0 for every initial state) exactly when the spectral
radius of the second-moment map Q ↦ Σ_σ P(σ) A_σ Q A_σᵀ is below 1
(O. L. V. Costa, M. D. Fragoso, R. P. Marques, Discrete-Time Markov Jump
Linear Systems, Springer 2005, ch. 3, for independent modes).  That is a
statement for the loss *rate*, unlike the interval LMI (varying.py), which
holds for every schedule within an age range.

Gilbert–Elliott loss makes the arrivals depend on each link's chain state
(good or bad, per message): the modes are then the combinations of those
states, a Markov chain, and the map acts on one second moment per mode
(`mean_square_radius`).

The `paper` model's Λ_i e2_i term reads robot i's oldest held message: with
one incoming link that is the link's register; with several, which one is
oldest depends on the ages, which this state does not hold, so such graphs
are refused (`JumpNotApplicable`), as are jitter and replayed schedules.
For a fixed periodic schedule the ages are known, and
`age_pattern_growth` gives its period map for any graph (the adversarial
schedules of the interval LMI's soundness test).
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import scipy.sparse.linalg

from drakesync.analysis.sampled import distinct_gain_joints, robot_blocks
from drakesync.errors import UsageError
from drakesync.network import Network
from drakesync.scenario import DelayModel, LossModel, Scenario, jitter_probabilities, loss_matrix

POWER_TOL = 1e-10      # ARPACK tolerance on the second-moment map's dominant eigenvalues
EIGENVALUES = 6        # how many ARPACK finds (the largest is the radius: one alone may be missed)
MAX_PRODUCTS = 256     # chain modes × arrival patterns beyond which the map is not formed
MAX_STATES = 400       # entries of the jump-linear state beyond which the second-moment map is not formed


class JumpNotApplicable(UsageError):
    """The scenario's schedule is not an independent per-period loss."""


@dataclasses.dataclass
class _Layout:
    """Indices of ξ's parts (module doc)."""

    N: int
    S_max: int
    links: list

    @property
    def size(self) -> int:
        return 4 * self.N + 2 * self.N * self.S_max + 4 * len(self.links)

    def X(self, i: int, c: int) -> int:
        return 3 * i + c

    def ue(self, i: int) -> int:
        return 3 * self.N + i

    def ring(self, kind: int, d: int, i: int) -> int:
        """kind 0: x, 1: e2; d = 1..S_max periods ago."""
        return 4 * self.N + (kind * self.S_max + d - 1) * self.N + i

    def register(self, link: int, part: int) -> int:
        """part 0: x_i, 1: x_j, 2: e2_i, 3: e2_j (i the receiver)."""
        return 4 * self.N + 2 * self.N * self.S_max + 4 * link + part


def _check(scenario: Scenario, network: Network) -> None:
    comm = scenario.communication
    where = scenario.source or scenario.name
    if comm.schedule is not None:
        raise JumpNotApplicable(f"{where}: communication.schedule: a replayed schedule has no loss rate")
    if np.flatnonzero(jitter_probabilities(comm) > 0)[-1] > 0:
        raise JumpNotApplicable(f"{where}: communication.jitter: mean-square stability is computed without"
                                " jitter (late messages overtake in an order this state does not hold)")
    if network.model != DelayModel.LOCAL \
            and any(len(network.incoming(i)) > 1 for i in range(network.n_robots)):
        raise JumpNotApplicable(f"{where}: network.weights: the paper model's Λ e2 term reads the oldest"
                                " held message, which with several incoming links depends on the ages;"
                                " use the local model or one incoming link per robot")
    if any(link.steps < 1 for link in network.links):
        raise JumpNotApplicable(f"{where}: communication.delay: every link needs at least one period")


def _message(L: _Layout, kind: int, d: int, i: int, now: np.ndarray) -> np.ndarray:
    """The row of robot i's x (kind 0) or e2 (kind 1) sent d periods ago."""
    return now[kind][i] if d == 0 else np.eye(L.size)[L.ring(kind, d, i)]


def _inputs(L: _Layout, network: Network, lam: np.ndarray, registers: np.ndarray,
            oldest: dict[int, int]) -> tuple:
    """Rows of u_e, u_c (N each) from the register rows (4 per link);
    `oldest`: per robot, the link whose held message is oldest (the `paper`
    model's Λ_i e2_i term (29) reads it)."""
    local = network.model == DelayModel.LOCAL
    ue, uc = np.zeros((L.N, L.size)), np.zeros((L.N, L.size))
    for k, link in enumerate(L.links):
        i, j = link.receiver, link.sender
        beta, K = network.beta[i, j], network.K[i, j]
        xi, xj, ei, ej = registers[4 * k: 4 * k + 4]
        ue[i] += -beta * xj if local else beta * (xi - xj)                    # (28)
        uc[i] += -K * ej if local else K * (ei - ej)                          # (29)
        if not local and oldest[i] == k:
            uc[i] += lam[i] * ei                                              # Λ_i e2_i (29)
    return ue, uc


class _Stepper:
    """One period of the sampled loop on ξ (module doc) for joint `joint`,
    with a message ring `depth` periods deep (default the longest link)."""

    def __init__(self, network: Network, *, joint: int, depth: int | None = None):
        N = network.n_robots
        self.network, self.N = network, N
        self.L = _Layout(N=N, S_max=depth or max(link.steps for link in network.links),
                         links=list(network.links))
        self.phi, self.gamma = robot_blocks(network, joint=joint, model=network.model)
        self.lam = network.lam[:, joint]
        b = network.beta.sum(axis=1) if network.model == DelayModel.LOCAL else np.zeros(N)
        self.eye = np.eye(self.L.size)
        self.now_x = np.array([self.eye[self.L.X(i, 0)] for i in range(N)])
        self.now_e = np.array([b[i] * self.eye[self.L.X(i, 0)] + self.eye[self.L.ue(i)]
                               for i in range(N)])                           # e2(t_k⁻) = b x + u_e(k−1)
        self.first = {link.receiver: k for k, link in reversed(list(enumerate(self.L.links)))}

    def _registers(self, loads) -> np.ndarray:
        """The registers after this period's arrivals: loads[l] the age
        (periods) of the message link l loads now, None to keep its own."""
        L, eye, rows = self.L, self.eye, []
        for k, link in enumerate(L.links):
            i, j = link.receiver, link.sender
            if loads[k] is None:
                rows += [eye[L.register(k, p)] for p in range(4)]
            else:
                rows += [_message(L, kind, loads[k], r, (self.now_x, self.now_e))
                         for kind, r in ((0, i), (0, j), (1, i), (1, j))]
        return np.array(rows)

    def matrix(self, loads, oldest: dict[int, int] | None = None) -> np.ndarray:
        """The period map where link l loads the message loads[l] periods
        old (None: keeps its register); `oldest` as `_inputs` (default:
        each robot's first incoming link)."""
        L, eye = self.L, self.eye
        registers = self._registers(loads)
        ue, uc = _inputs(L, self.network, self.lam, registers, oldest or self.first)
        A = np.zeros((L.size, L.size))
        for i in range(self.N):
            rows = [L.X(i, c) for c in range(3)]
            A[rows] = (self.phi[i] @ eye[rows] + np.outer(self.gamma[i][:, 0], ue[i])
                       + np.outer(self.gamma[i][:, 1], uc[i]))
            A[L.ue(i)] = ue[i]
            A[L.ring(0, 1, i)], A[L.ring(1, 1, i)] = self.now_x[i], self.now_e[i]
            for d in range(2, L.S_max + 1):
                A[L.ring(0, d, i)], A[L.ring(1, d, i)] = eye[L.ring(0, d - 1, i)], eye[L.ring(1, d - 1, i)]
        for k in range(len(L.links)):
            A[[L.register(k, p) for p in range(4)]] = registers[4 * k: 4 * k + 4]
        return A


def jump_matrices(network: Network, *, joint: int) -> tuple[list[np.ndarray], _Layout]:
    """A_σ for every σ ∈ {0, 1}^L (L links, `Network.links` order; σ_l = 1:
    link l's message of this period arrives), itertools.product order."""
    stepper = _Stepper(network, joint=joint)
    steps = [link.steps for link in stepper.L.links]
    patterns = itertools.product((0, 1), repeat=len(steps))
    return [stepper.matrix([S if s else None for S, s in zip(steps, sigma)]) for sigma in patterns], stepper.L


def age_pattern_growth(network: Network, ages: np.ndarray, *, joint: int = 0) -> float:
    """The growth factor per period, ρ(A_{P−1} ⋯ A_0)^{1/P}, of the loop
    under a periodic schedule of message ages: ages (P, L) int, the age in
    periods of the message link l holds at period k (each ≥ its link's
    delay; a(k + 1) ≤ a(k) + 1, as the newest-held rule allows with jitter
    and loss).  A link loads a message where its age does not grow by one.
    Above 1: the schedule destabilises the loop."""
    ages = np.asarray(ages, dtype=int)
    stepper = _Stepper(network, joint=joint, depth=int(ages.max()))
    receivers = [link.receiver for link in stepper.L.links]
    monodromy = np.eye(stepper.L.size)
    for k, a in enumerate(ages):
        grown = a == ages[k - 1] + 1                                         # k − 1 = −1: the last period
        oldest = {i: max((l for l, r in enumerate(receivers) if r == i), key=lambda l: a[l])
                  for i in set(receivers)}
        loads = [None if g else int(x) for g, x in zip(grown, a)]
        monodromy = stepper.matrix(loads, oldest) @ monodromy
    return float(np.max(np.abs(np.linalg.eigvals(monodromy))) ** (1.0 / len(ages)))


def _loss_chain(scenario: Scenario, links: list) -> tuple[np.ndarray, np.ndarray]:
    """The loss process as a Markov chain of modes c (one per combination
    of the links' Gilbert–Elliott states; one mode for Bernoulli loss):
    the transition matrix T (C, C) from one period to the next and the
    arrival probability (C, L) of each link's message in each mode."""
    comm = scenario.communication
    if comm.loss_model != LossModel.GILBERT_ELLIOTT:
        loss = loss_matrix(comm, scenario.n_robots)
        return np.ones((1, 1)), np.array([[1.0 - loss[link.sender, link.receiver] for link in links]])
    chain = comm.gilbert_elliott
    step = np.array([[1 - chain.good_to_bad, chain.good_to_bad], [chain.bad_to_good, 1 - chain.bad_to_good]])
    T = np.ones((1, 1))
    for _ in links:
        T = np.kron(T, step)                                       # modes in itertools.product order
    arrive = [[1.0 - (chain.loss_bad if bad else chain.loss_good) for bad in c]
              for c in itertools.product((0, 1), repeat=len(links))]
    return T, np.array(arrive)


def mean_square_radius(scenario: Scenario, *, joint: int = 0) -> float:
    """The spectral radius of the second-moment map (module doc) of joint
    `joint`'s loop under the scenario's loss: below 1 is mean-square
    stable.  With Gilbert–Elliott loss the map acts on one second moment
    per chain mode c: Q'_d = Σ_c T_cd Σ_σ P(σ | c) A_σ Q_c A_σᵀ (Costa et al.,
    ch. 3).  Raises JumpNotApplicable for other schedules."""
    network = Network.from_scenario(scenario)
    _check(scenario, network)
    mats, L = jump_matrices(network, joint=joint)
    n = L.size
    if n > MAX_STATES:
        raise JumpNotApplicable(f"{scenario.source or scenario.name}: communication.delay: the jump-linear"
                                f" state has {n} entries (limit {MAX_STATES}): too long a delay for it")
    T, arrive = _loss_chain(scenario, L.links)
    if len(T) * len(mats) > MAX_PRODUCTS:
        raise JumpNotApplicable(f"{scenario.source or scenario.name}: network.weights: {len(L.links)} links"
                                f" make {len(T) * len(mats)} mode-arrival products (limit {MAX_PRODUCTS})")
    sigmas = np.array(list(itertools.product((0, 1), repeat=len(L.links))))
    weights = np.prod(np.where(sigmas[None], arrive[:, None], 1.0 - arrive[:, None]), axis=2)   # (C, 2^L)
    modes = len(T)

    def apply(q):
        Q = q.reshape(modes, n, n)
        moved = np.array([sum(w * (A @ Q[c] @ A.T) for w, A in zip(weights[c], mats) if w > 0)
                          for c in range(modes)])
        return np.einsum("cd,cnm->dnm", T, moved).ravel()

    op = scipy.sparse.linalg.LinearOperator((modes * n * n,) * 2, matvec=apply, dtype=float)
    start = np.broadcast_to(np.eye(n), (modes, n, n)).ravel()
    values = scipy.sparse.linalg.eigs(op, k=EIGENVALUES, which="LM", tol=POWER_TOL, v0=start,
                                      return_eigenvectors=False)
    return float(np.max(np.abs(values)))


def mean_square_report(scenario: Scenario) -> dict:
    """The mean-square verdict over the distinct joint loops: the largest
    radius, its rate ln(ρ)/h (1/s: E|ξ|² grows or decays as e^{rate·t}) and
    `stable` (ρ < 1); `applicable` False with the reason where the schedule
    is not an independent per-period Bernoulli loss (module doc)."""
    network = Network.from_scenario(scenario)
    try:
        radius = max(mean_square_radius(scenario, joint=k) for k in distinct_gain_joints(network))
    except JumpNotApplicable as e:
        return {"applicable": False, "reason": str(e)}
    return {"applicable": True, "radius": radius, "rate_per_s": float(np.log(radius) / network.period),
            "stable": bool(radius < 1.0)}
