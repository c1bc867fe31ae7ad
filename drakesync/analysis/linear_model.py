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
carry the delay model's delays (SPEC.md):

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
import math
from collections import defaultdict

import numpy as np

from drakesync.network import Network, laplacian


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

    @property
    def max_mult(self) -> int:
        return max(self.mults) if self.mults else 0

    def delays(self, tau: float) -> np.ndarray:
        """The delays in seconds at reported delay τ (s)."""
        return np.asarray(self.mults, dtype=float) * (tau / self.tau_of_unit)

    def total(self) -> np.ndarray:
        """A0 + Σ A_m: the delay-free (τ = 0) system matrix."""
        return self.A0 + sum(self.mats, np.zeros_like(self.A0))

    @property
    def is_real(self) -> bool:
        """Real matrices (a whole closed loop); False for a complex mode
        (`modal_systems`), whose roots are not closed under conjugation."""
        return not (np.iscomplexobj(self.A0) or any(np.iscomplexobj(A) for A in self.mats))

    def matrix_polynomial(self, z: complex) -> np.ndarray:
        """M(z) = A0 + Σ A_m z^m (z = e^{−s u} on the characteristic equation)."""
        return self.A0 + sum((A * z**m for m, A in zip(self.mults, self.mats)),
                             np.zeros_like(self.A0, dtype=complex))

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


def _shift(form: dict[int, np.ndarray], by: int) -> dict[int, np.ndarray]:
    return {m + by: row for m, row in form.items()}


def _add(into: dict[int, np.ndarray], form: dict[int, np.ndarray], scale: float) -> None:
    for m, row in form.items():
        into[m] = into[m] + scale * row


def closed_loop(network: Network, *, joint: int, model: str | None = None) -> DelaySystem:
    """The closed loop of joint `joint` (0-based) of every robot, for the
    delay model `model` (default: the network's), as a `DelaySystem` on
    X = (x, ẋ, w), each block N long."""
    model = model or network.model
    N = network.n_robots
    K, beta = network.K, network.beta
    kp, kd, lam = (np.diag(g[:, joint]) for g in (network.kp, network.kd, network.lam))
    mults, tau_of_unit = _link_multiples(network)
    unit = np.eye(N)
    zero = lambda: np.zeros(N)  # noqa: E731

    # e2_i(t) = Σ_m E[i][m] · x(t − m u): one linear form per robot (28)
    e2 = []
    for i in range(N):
        form = defaultdict(zero)
        for link in network.incoming(i):
            j, d = link.sender, mults[(link.sender, i)]
            own = d if model == "paper" else 0
            form[own] = form[own] + beta[i, j] * unit[i]
            form[d] = form[d] - beta[i, j] * unit[j]
        e2.append(form)

    # coupling_i (29): Σ_j K_ij [e2_i(t − a) − e2_j(t − d_ji)] + Λ_i e2_i(t − ā)
    coupling = []
    for i in range(N):
        form = defaultdict(zero)
        incoming = network.incoming(i)
        delays = [mults[(link.sender, i)] for link in incoming]
        for link, d in zip(incoming, delays):
            j = link.sender
            own = d if model == "paper" else 0
            _add(form, _shift(e2[i], own), K[i, j])
            _add(form, _shift(e2[j], d), -K[i, j])
        own_max = max(delays, default=0) if model == "paper" else 0
        _add(form, _shift(e2[i], own_max), lam[i, i])
        coupling.append(form)

    keys = sorted({m for f in e2 + coupling for m in f} | {0})
    E = {m: np.array([f[m] if m in f else np.zeros(N) for f in e2]) for m in keys}
    C = {m: np.array([f[m] if m in f else np.zeros(N) for f in coupling]) for m in keys}

    blocks = {}
    for m in keys:
        A = np.zeros((3 * N, 3 * N))
        x, v, w = slice(0, N), slice(N, 2 * N), slice(2 * N, 3 * N)
        A[v, x] = -kd @ E[m] + C[m]                     # −Kd e2 + coupling (7)
        A[w, x] = E[m]                                  # ẇ ∋ e2 (ż2 = e2)
        if m == 0:
            A[x, v] = unit                              # ẋ
            A[v, x] += -kp - kd @ lam                   # −Kp x − Kd Λ x
            A[v, v] = -kd - lam                         # −Kd ẋ − Λ ẋ
            A[v, w] = -kp                               # −Kp w
            A[w, x] += lam                              # ẇ ∋ Λ x (ż1 = x)
        blocks[m] = A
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
