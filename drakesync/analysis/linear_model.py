"""The closed loop of one joint as a linear delay system (no Drake systems).

With the controller's model equal to the arm, inverse dynamics (7) cancels
the plant exactly, so q̈_i = v̇_des,i.  Per joint k (all gains are diagonal,
so joints never mix) the errors x_i = q_i − q_d of the N robots obey

    ẍ = −Kp (x + w) − Kd (ẋ + Λ x + e2) − Λ ẋ + coupling       (7)
    ẇ = Λ x + e2                                               (4), (6)

where w = Λ z1 + z2 is the integral part of e = e1 + z2 = x + w (6): z1 and
z2 enter (7) only through w, and using w removes the structural root s = 0
(the shift z1 → z1 − Λ⁻¹c, z2 → z2 + c, invisible in x) that the
four-state realisation (x, ẋ, z1, z2) has for every delay.  Kp, Kd, Λ are
N×N diagonal (this joint's gains of every robot).  e2 and the coupling
carry the delay model's delays (docs/specification.md):

- `paper` (28)-(29): e2_i(t) = Σ_j β_ij [x_i(t − τ_ji) − x_j(t − τ_ji)];
  coupling_i = Σ_j K_ij [e2_i(t − τ_ji) − e2_j(t − τ_ji)] + Λ_i e2_i(t − τ̄_i)
- `local`: e2_i(t) = Σ_j β_ij [x_i(t) − x_j(t − τ_ji)];
  coupling_i = Σ_j K_ij [e2_i(t) − e2_j(t − τ_ji)] + Λ_i e2_i(t)

(q_d cancels in `paper`; in `local` q_d(t) − q_d(t − τ) is left as a
forcing term, which does not change stability.)  A received e2_j is itself
built from delayed positions, so positions arrive up to two link delays old
in both models: with a uniform delay τ the system has delays τ and 2τ.

Link delays are whole multiples of a unit u (the scenario's uniform delay,
or the greatest common divisor of the link delays): the state X = (x, ẋ, w)
(3N) obeys Ẋ(t) = A0 X(t) + Σ_m A_m X(t − m u).  The delay margin is taken
along the ray that scales every link delay together; `tau_of_unit` turns u
into the reported delay τ (the largest link delay).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections import defaultdict

import numpy as np

from drakesync.network import Network, laplacian
from drakesync.scenario import DelayModel


@dataclasses.dataclass(frozen=True)
class DelaySystem:
    """Ẋ(t) = A0 X(t) + Σ_k mats[k] X(t − mults[k]·u), X of size d.

    A0 (d, d); mults: positive integers, ascending; mats: (d, d) each;
    tau_of_unit: the reported delay τ (s) is tau_of_unit·u (u in s).
    """

    A0: np.ndarray
    mults: tuple[int, ...]
    mats: tuple[np.ndarray, ...]
    tau_of_unit: int = 1

    @property
    def dim(self) -> int:
        return self.A0.shape[0]

    def delays(self, tau: float) -> np.ndarray:
        """The delays in seconds at reported delay τ (s)."""
        return np.asarray(self.mults, dtype=float) * (tau / self.tau_of_unit)

    @functools.cached_property
    def stacked_mats(self) -> np.ndarray:
        """The delayed matrices as one (p, d·d) complex array, so that
        Σ_k w_k mats[k] is one product (`spectral`); computed once."""
        return np.asarray(self.mats, dtype=complex).reshape(len(self.mats), -1)

    def total(self) -> np.ndarray:
        """A0 + Σ A_m: the delay-free (τ = 0) system matrix."""
        return self.A0 + sum(self.mats, np.zeros_like(self.A0))

    @property
    def is_real(self) -> bool:
        """Real matrices (a whole closed loop); False for a complex mode
        (`modal_systems`), whose roots are not closed under conjugation."""
        return not (np.iscomplexobj(self.A0) or any(np.iscomplexobj(A) for A in self.mats))

    @classmethod
    def from_dict(cls, mats: dict[int, np.ndarray], *, tau_of_unit: int = 1) -> DelaySystem:
        """From {multiple: matrix} (real or complex); multiple 0 is A0, zero
        matrices are dropped."""
        d = next(iter(mats.values())).shape[0]
        dtype = complex if any(np.iscomplexobj(A) for A in mats.values()) else float
        A0 = np.asarray(mats.get(0, np.zeros((d, d))), dtype=dtype)
        keys = sorted(m for m in mats if m > 0 and np.any(mats[m] != 0))
        return cls(A0=A0, mults=tuple(keys), mats=tuple(np.asarray(mats[m], dtype) for m in keys),
                   tau_of_unit=tau_of_unit)


def _link_multiples(network: Network) -> tuple[dict[tuple[int, int], int], int]:
    """Each link's delay as a multiple of the unit u, keyed (sender, receiver),
    and τ/u.  All-zero delays count as a uniform delay (multiple 1)."""
    steps = {(link.sender, link.receiver): link.steps for link in network.links}
    nonzero = [s for s in steps.values() if s > 0]
    if not nonzero or len(set(steps.values())) == 1:
        return {key: 1 for key in steps}, 1
    g = math.gcd(*nonzero)
    mults = {key: s // g for key, s in steps.items()}
    return mults, max(mults.values())


# A hop of a path: a link (sender, receiver), or (OLDEST_HOP, i): robot i's own
# message as old as the oldest it holds (the Λ_i e2_i term of (29)).
OLDEST_HOP = -1
Hop = tuple[int, int]
Path = tuple[Hop, ...]     # the hops a term's positions travelled, newest first; () is current


def _shift(form: dict[Path, np.ndarray], hop: Hop | None) -> dict[Path, np.ndarray]:
    """The form read through one more hop (None: read current)."""
    return dict(form) if hop is None else {(hop, *path): row for path, row in form.items()}


def _add(into: dict[Path, np.ndarray], form: dict[Path, np.ndarray], scale: float) -> None:
    for path, row in form.items():
        into[path] = into[path] + scale * row


def _forms(network: Network, *, joint: int, model: str) -> tuple[list[dict], list[dict]]:
    """e2_i (28) and coupling_i (29) of every robot, for joint `joint`, as
    linear forms in the positions x (rows of N), keyed by the path the
    positions travelled: e2_i(t) = Σ_path E_i[path] · x(t − age(path)).
    Returns (e2, coupling)."""
    N = network.n_robots
    K, beta = network.K, network.beta
    unit = np.eye(N)
    zero = lambda: np.zeros(N)  # noqa: E731
    paper = model == DelayModel.PAPER

    # e2_i = Σ_j β_ij [x_i − x_j(link j->i)], own sample like-aged under `paper` (28)
    e2 = []
    for i in range(N):
        form = defaultdict(zero)
        for link in network.incoming(i):
            hop = (link.sender, i)
            form[(hop,) if paper else ()] += beta[i, link.sender] * unit[i]
            form[(hop,)] -= beta[i, link.sender] * unit[link.sender]
        e2.append(form)

    # coupling_i (29): Σ_j K_ij [e2_i(like-aged) − e2_j(link j->i)] + Λ_i e2_i(oldest)
    coupling = []
    for i in range(N):
        form = defaultdict(zero)
        for link in network.incoming(i):
            hop = (link.sender, i)
            _add(form, _shift(e2[i], hop if paper else None), K[i, link.sender])
            _add(form, _shift(e2[link.sender], hop), -K[i, link.sender])
        oldest = (OLDEST_HOP, i) if paper and network.incoming(i) else None
        _add(form, _shift(e2[i], oldest), network.lam[i, joint])
        coupling.append(form)
    return e2, coupling


def _hop_multiples(network: Network) -> tuple[dict[Hop, int], int]:
    """Each hop's delay as a multiple of the unit u (an oldest hop: its
    robot's longest incoming link), and τ/u."""
    mults, tau_of_unit = _link_multiples(network)
    for i in range(network.n_robots):
        mults[(OLDEST_HOP, i)] = max((mults[(link.sender, i)] for link in network.incoming(i)), default=0)
    return mults, tau_of_unit


def _system_blocks(network: Network, *, joint: int, e2: dict[int, np.ndarray],
                   coupling: dict[int, np.ndarray]) -> dict[int, np.ndarray]:
    """The (3N, 3N) matrix of X = (x, ẋ, w) for each key of the forms (rows
    (N, N) per key; key 0 carries the undelayed terms too)."""
    N = network.n_robots
    kp, kd, lam = (np.diag(g[:, joint]) for g in (network.kp, network.kd, network.lam))
    unit = np.eye(N)
    blocks = {}
    for m in sorted(set(e2) | set(coupling) | {0}):
        E = e2.get(m, np.zeros((N, N)))
        C = coupling.get(m, np.zeros((N, N)))
        A = np.zeros((3 * N, 3 * N))
        x, v, w = slice(0, N), slice(N, 2 * N), slice(2 * N, 3 * N)
        A[v, x] = -kd @ E + C                            # −Kd e2 + coupling (7)
        A[w, x] = E                                      # ẇ ∋ e2 (ż2 = e2)
        if m == 0:
            A[x, v] = unit                               # ẋ
            A[v, x] += -kp - kd @ lam                    # −Kp x − Kd Λ x
            A[v, v] = -kd - lam                          # −Kd ẋ − Λ ẋ
            A[v, w] = -kp                                # −Kp w
            A[w, x] += lam                               # ẇ ∋ Λ x (ż1 = x)
        blocks[m] = A
    return blocks


def _path_rows(network: Network, *, joint: int, model: str) -> tuple[dict, dict]:
    """e2 and coupling of joint `joint` as {path: (N, N) rows}."""
    e2, coupling = _forms(network, joint=joint, model=model)
    N = network.n_robots
    E, C = defaultdict(lambda: np.zeros((N, N))), defaultdict(lambda: np.zeros((N, N)))
    for i in range(N):
        for path, row in e2[i].items():
            E[path][i] += row
        for path, row in coupling[i].items():
            C[path][i] += row
    return E, C


def closed_loop(network: Network, *, joint: int, model: str | None = None) -> DelaySystem:
    """The closed loop of joint `joint` (0-based) of every robot, for the
    delay model `model` (default: the network's), as a `DelaySystem` on
    X = (x, ẋ, w), each block N long: every path's terms at the sum of its
    hops' delay multiples."""
    model = model or network.model
    mults, tau_of_unit = _hop_multiples(network)
    E, C = _path_rows(network, joint=joint, model=model)
    N = network.n_robots
    by_mult = {"e2": defaultdict(lambda: np.zeros((N, N))), "c": defaultdict(lambda: np.zeros((N, N)))}
    for key, rows in (("e2", E), ("c", C)):
        for path, R in rows.items():
            by_mult[key][sum(mults[hop] for hop in path)] += R
    blocks = _system_blocks(network, joint=joint, e2=by_mult["e2"], coupling=by_mult["c"])
    return DelaySystem.from_dict(blocks, tau_of_unit=tau_of_unit)


def joint_systems(network: Network, *, model: str | None = None) -> list[DelaySystem]:
    """`closed_loop` for every joint (index = joint)."""
    return [closed_loop(network, joint=k, model=model) for k in range(network.n_joints)]


def distinct_joints(systems: list[DelaySystem]) -> list[list[int]]:
    """Groups of joints whose closed loops are identical (analysed once)."""
    groups: list[list[int]] = []
    for k, s in enumerate(systems):
        for g in groups:
            r = systems[g[0]]
            if (r.mults == s.mults and np.array_equal(r.A0, s.A0)
                    and all(np.array_equal(a, b) for a, b in zip(r.mats, s.mats))):
                g.append(k)
                break
        else:
            groups.append([k])
    return groups


def paper_matrices(network: Network, *, joint: int) -> tuple[np.ndarray, np.ndarray]:
    """β0 and β1 of (36)-(37) for joint `joint`, on ẽ = (e, ė) (2N):
    β0 = [[0, I], [−Kp, −Kd + Kc]], β1 = [[0, 0], [0, Kc]]."""
    N = network.n_robots
    kp, kd = np.diag(network.kp[:, joint]), np.diag(network.kd[:, joint])
    Kc = laplacian(network.K)                                          # (15)
    Z, I = np.zeros((N, N)), np.eye(N)
    beta0 = np.block([[Z, I], [-kp, -kd + Kc]])                        # (36)
    beta1 = np.block([[Z, Z], [Z, Kc]])                                # (36)
    return beta0, beta1


MODAL_TOL = 1e-9   # relative size of a Schur-basis entry below the diagonal that still counts as zero


def modal_systems(system: DelaySystem, *, laplacian: np.ndarray) -> list[tuple[complex, DelaySystem]] | None:
    """The closed loop split into one 3-state mode per eigenvalue κ of the
    Laplacian (N×N, e.g. Kc (15); complex for a directed graph), or None
    where it does not split.

    With L = U T U* (complex Schur form, T upper triangular), every N×N
    block of `system`'s matrices that is a polynomial in L (equal gains on
    every robot, one delay multiple per term, β = K) becomes upper
    triangular in the basis U: the loop is then block triangular across
    modes, and its characteristic roots are those of the modes
    Ẏ_r = A0_r Y_r + Σ A_m,r Y_r(t − m u), Y_r = (x, ẋ, w) of mode r, whose
    coefficients are the blocks' diagonal entries (complex where κ_r is).
    Returns [(κ_r, mode r)]; None where some block is not triangular there.
    """
    import scipy.linalg

    N = laplacian.shape[0]
    T, U = scipy.linalg.schur(np.asarray(laplacian, dtype=complex), output="complex")
    parts = system.dim // N
    mats = {0: system.A0} | dict(zip(system.mults, system.mats))
    diagonal = {}
    for m, A in mats.items():
        blocks = A.reshape(parts, N, parts, N).transpose(0, 2, 1, 3)          # (a, b, N, N)
        Bt = U.conj().T @ blocks @ U
        scale = 1.0 + np.abs(A).max()
        if np.abs(np.tril(Bt, -1)).max(initial=0.0) > MODAL_TOL * scale:
            return None
        D = np.diagonal(Bt, axis1=2, axis2=3)                                  # (a, b, N)
        diagonal[m] = np.where(np.abs(D) > MODAL_TOL * scale, D, 0.0)
    return [(complex(T[r, r]), DelaySystem.from_dict({m: D[:, :, r] for m, D in diagonal.items()},
                                                      tau_of_unit=system.tau_of_unit))
            for r in range(N)]


@dataclasses.dataclass(frozen=True)
class VaryingDelaySystem:
    """Ẋ(t) = A0 X(t) + Σ_k mats[k] y(t − h_k(t)), y = X[cols] (the c
    delayed components, the positions x), each delay h_k(t) (s) anywhere in
    [lower[k], upper[k]] at every t, each k a delay function of its own.

    A0 (d, d); cols (c,) int; mats (d, c) each; lower, upper in s.
    """

    A0: np.ndarray
    cols: np.ndarray
    mats: tuple[np.ndarray, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]

    @property
    def dim(self) -> int:
        return self.A0.shape[0]


def varying_loop(network: Network, *, joint: int, ages: dict[Hop, tuple[float, float]],
                 model: str | None = None) -> VaryingDelaySystem:
    """The closed loop of joint `joint` when the message of each link
    (sender, receiver) is anywhere from ages[link][0] to ages[link][1]
    seconds old when used: a term whose positions travelled a path of hops
    is one delay function, its age in the sum of its hops' intervals (an
    oldest hop: from the largest lower to the largest upper end of its
    robot's incoming links).  Terms of one path share their delay function
    (the like-aged samples of the `paper` model (28)-(29))."""
    model = model or network.model
    ages = dict(ages)
    for i in range(network.n_robots):
        incoming = [ages[(link.sender, i)] for link in network.incoming(i)]
        if incoming:
            ages[(OLDEST_HOP, i)] = (max(a for a, _ in incoming), max(b for _, b in incoming))
    E, C = _path_rows(network, joint=joint, model=model)
    N = network.n_robots
    zero = np.zeros((N, N))
    A0 = _system_blocks(network, joint=joint, e2={0: E.get((), zero)}, coupling={0: C.get((), zero)})[0]
    mats, lower, upper = [], [], []
    for path in sorted((set(E) | set(C)) - {()}):
        rows = {"e2": {1: E.get(path, zero)}, "coupling": {1: C.get(path, zero)}}
        A = _system_blocks(network, joint=joint, **rows)[1]
        if np.any(A):
            mats.append(A[:, :N])
            lower.append(sum(ages[hop][0] for hop in path))
            upper.append(sum(ages[hop][1] for hop in path))
    return VaryingDelaySystem(A0=A0, cols=np.arange(N), mats=tuple(mats), lower=tuple(lower),
                              upper=tuple(upper))
