"""Delay-dependent LMIs as semidefinite programs (Drake `MathematicalProgram`).

Two Lyapunov–Krasovskii LMIs, each solved as: maximise t subject to
−Φ ⪰ t I, every weighting matrix ⪰ t I and the sum of their traces = 1
(the LMIs are homogeneous, so this fixes the scale); the LMI holds
strictly when t* > FEASIBLE_T.  `largest_delay` bisects on τ.

- `printed_lmi_matrix`: (41) exactly as printed, for ẽ' = N δ with
  δ = (ẽ(t), ẽ(t − τ)), N = [B0, B1], M = [I, 0], Q = [0, I], T = [I, −I]:
      Φ = NᵀPM + MᵀPN + NᵀRN − QᵀRQ + τ MᵀZM − (1/τ) TᵀZT     (41)
  (the printed "2NᵀPM" is read as its symmetric part).  Differentiating
  the functional (38) along ẽ' = N δ gives MᵀRM (not NᵀRN) and τ NᵀZN
  (not τ MᵀZM), so (41) does not bound v̇: `soundness_check` shows it
  certifying delays at which a scalar system is unstable.
- `jensen_lmi_matrix`: the standard Jensen-inequality LKF for
  Ẋ = A0 X + Σ_k A_k X(t − h_k) with delays 0 = h_0 < h_1 < … < h_p,
      V = XᵀPX + Σ_k ∫_{t−h_k}^{t−h_{k−1}} XᵀS_k X
            + Σ_k δ_k ∫_{−h_k}^{−h_{k−1}} ∫_{t+θ}^{t} ẊᵀZ_k Ẋ,  δ_k = h_k − h_{k−1},
  with Jensen's inequality on each segment: with ξ = (X(t), X(t−h_1), …,
  X(t−h_p)), Γ = [A0, A_1, …, A_p] and E_k the k-th block selector,
      Φ = ΓᵀPE_0 + E_0ᵀPΓ + Σ_k (E_{k−1}ᵀS_kE_{k−1} − E_kᵀS_kE_k)
          + Γᵀ(Σ_k δ_k² Z_k)Γ − Σ_k (E_{k−1} − E_k)ᵀZ_k(E_{k−1} − E_k) ≺ 0.
  For one delay this is the LMI of E. Fridman, Introduction to Time-Delay
  Systems (Birkhäuser 2014), ch. 3 (simple LKF with Jensen's inequality;
  see also K. Gu, V. Kharitonov, J. Chen, Stability of Time-Delay
  Systems, 2003); splitting [−h_p, 0] at every delay is the usual extension
  to several delays.  It certifies 4.47 s on the benchmark whose margin is
  6.1725 s.
- `interval_lmi_values`: interval time-varying delays,
  Ẋ = A0 X + Σ_k B_k y(t − h_k(t)), y = CX the delayed components, each
  h_k(t) ∈ [a_k, b_k] (ε_k = b_k − a_k) a function of its own, with no bound
  on ḣ_k (the sampled, lossy links: ages jump down and grow at slope 1).
  With 0 = c_0 < c_1 < … < c_m every distinct a_k, b_k (δ_j = c_j − c_{j−1}),
      V = XᵀPX + Σ_j ∫_{t−c_j}^{t−c_{j−1}} yᵀQ_j y + Σ_j δ_j ∫_{−c_j}^{−c_{j−1}} ∫_{t+θ}^{t} ẏᵀZ_j ẏ
            + Σ_k ε_k ∫_{−b_k}^{−a_k} ∫_{t+θ}^{t} ẏᵀR_k ẏ,
  Jensen's inequality on each segment and, on [t − b_k, t − a_k] split at
  t − h_k(t), the reciprocally convex combination of P. Park, J. W. Ko,
  C. Jeong, Automatica 47 (2011) 235–238 (Lemma 1): with
  ζ_k = (y(t−a_k) − y(t−h_k), y(t−h_k) − y(t−b_k)) and W_k = [[R_k, S_k], [S_kᵀ, R_k]] ⪰ 0,
      ε_k ∫_{t−b_k}^{t−a_k} ẏᵀR_k ẏ ≥ ζ_kᵀ W_k ζ_k  for every h_k(t) ∈ [a_k, b_k].
  On ξ = (X(t), y(t−c_1), …, y(t−c_m), y(t−h_k(t)) for each varying k),
  Ẋ = Γξ, ẏ = CΓξ:
      Φ = ΓᵀPE_X + E_XᵀPΓ + Σ_j (Y_{j−1}ᵀQ_jY_{j−1} − Y_jᵀQ_jY_j − D_jᵀZ_jD_j)
          + ΓᵀCᵀ(Σ_j δ_j² Z_j + Σ_k ε_k² R_k)CΓ − Σ_k ζ_kᵀW_kζ_k ≺ 0
  (D_j = Y_{j−1} − Y_j) gives V̇ ≤ −ε|X(t)|² for every such delay: a sound
  certificate (the standard derivative-free form of that paper's theorem
  for several interval delays; Fridman 2014, ch. 3 and 7, for the sampled
  loop seen as a time-varying delay).  That is `order` 0.
- `order` N ≥ 1 (`interval_lmi_values(system, order=N)`): the
  Bessel–Legendre inequality on the segments, Wirtinger's on the varying
  intervals.  On [0, 1] the shifted Legendre polynomials ℓ_i (ℓ_i(1) = 1,
  ℓ_i(0) = (−1)^i, ∫ ℓ_iℓ_l = δ_il/(2i + 1), ℓ_i' = Σ_{l<i} γ_il ℓ_l with
  γ_il = (2l + 1)(1 − (−1)^(i+l))) give, for y on a segment [α, β] of
  length δ (Bessel's inequality for the projection of ẏ on ℓ_0..ℓ_N, then
  integration by parts; A. Seuret, F. Gouaisbaut, "Hierarchy of LMI
  conditions for the stability analysis of time-delay systems", Systems &
  Control Letters 81 (2015) 1–7, Lemma 3),
      δ ∫_α^β ẏᵀZẏ ≥ Σ_{i=0}^{N} (2i + 1) χ_iᵀZχ_i,
      χ_i = y(β) − (−1)^i y(α) − Σ_{l<i} γ_il Ω_l,  Ω_l = ∫_0^1 ℓ_l(u) y(α + uδ) du
  (N = 0: Jensen; N = 1: the Wirtinger-based inequality of A. Seuret,
  F. Gouaisbaut, Automatica 49 (2013) 2860–2866).  The moments of segment j
  (α = t − c_j, β = t − c_{j−1}) move as δ_j Ω̇_{j,l} = χ_{j,l}, so with
  P on η = (X, Ω_{j,l} for every j and l < N) the functional
      V = ηᵀPη + Σ_j ∫ yᵀQ_j y + Σ_j δ_j ∫∫ ẏᵀZ_j ẏ + Σ_k ε_k ∫∫ ż_kᵀR_k ż_k
  has V̇ = 2ηᵀP η̇ + … with η̇ = (Γξ, χ_{j,l}/δ_j) linear in ξ, which now
  holds the Ω_{j,l}: nothing depends on h_k(t).  On a varying interval,
  split at t − h_k, Wirtinger's inequality on each part (averages ν1_k over
  [t − h_k, t − a_k], ν2_k over [t − b_k, t − h_k], two more ξ entries) and
  the reciprocally convex combination with R̃ = diag(R_k, R_k) (the 3 of
  Wirtinger's second term as √3 on its vector) give
      ε_k ∫_{t−b_k}^{t−a_k} żᵀR_kż ≥ ωᵀW_kω,  W_k = [[R̃, S_k], [S_kᵀ, R̃]] ⪰ 0,
      ω = (z_a − z_h, √3(z_a + z_h − 2ν1), z_h − z_b, √3(z_h + z_b − 2ν2))
  for every h_k (Seuret & Gouaisbaut 2013, section 4; Park et al. 2011).
  Alone, free ν's would make the Wirtinger terms vanish (Jensen again);
  what ties them to the functional is that the interval's own average
  Ω̄_k = C_k Σ_j (δ_j/ε_k) Ω_{j,0} (its segments) is α ν1 + (1 − α) ν2 with
  α = (h_k − a_k)/ε_k ∈ [0, 1].  Instead of the 2^K vertices in α that the
  usual affine-in-h(t) functional needs (K independent delays: 36 on the
  paper scenario), this enters as an S-procedure: (ν1 − Ω̄) = (1 − α)(ν1 − ν2)
  and (Ω̄ − ν2) = α(ν1 − ν2), so (ν1 − Ω̄)ᵀT_k(Ω̄ − ν2) ≥ 0 for every
  T_k ⪰ 0: Φ + Σ_k Θ_k ≺ 0 (ξᵀΘ_kξ that form, ≥ 0 on every admissible ξ)
  still gives V̇ ≤ ξᵀΦξ < −Σ_k ξᵀΘ_kξ ≤ 0.  It
  remains derivative-free (no bound on ḣ_k); N = 1 certifies h̄ = 2.11 on
  the benchmark where order 0 gives 1.8575 (`test_interval_lmi_on_benchmark`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram

from drakesync.analysis.linear_model import DelaySystem, VaryingDelaySystem

RANK_TOL = 1e-12          # singular values below this (relative) are 0 in a delayed term's rank
FEASIBLE_T = 1e-7          # t* above this: the LMI holds strictly (t* → 0⁺ where it fails)
SCALAR_SYSTEM = (-0.5, -1.0)   # x' = −0.5 x − x(t − τ) of the soundness check
ROOT3 = np.sqrt(3.0)           # Wirtinger's weight 3 on the second term, as √3 on its vector


def _sym_basis(d: int) -> list[np.ndarray]:
    basis = []
    for a in range(d):
        for b in range(a, d):
            E = np.zeros((d, d))
            E[a, b] = E[b, a] = 1.0
            basis.append(E)
    return basis


def _solve_lmi(phi, sizes: list[int]) -> float:
    """max t s.t. −phi(X_1..X_r) ⪰ tI, X_k ⪰ tI, Σ tr X_k = 1, phi linear in
    symmetric X_k of the given sizes.  Returns t* (−inf if it fails)."""
    bases = [_sym_basis(d) for d in sizes]
    zeros = [np.zeros((d, d)) for d in sizes]
    sym = lambda A: 0.5 * (A + A.T)  # noqa: E731  (rounding in products like NᵀRN)
    values = []
    for k, basis in enumerate(bases):   # Φ is linear: its value on each basis element
        args = list(zeros)
        values.append(np.array([sym(phi(*args[:k], E, *args[k + 1:])) for E in basis]))
    return _solve_on_basis(values, sizes)


@dataclasses.dataclass(frozen=True)
class Tie:
    """Structure of unknown X_index, made of square blocks of `block` rows:
    every diagonal block equal (the R of [[R, S], [Sᵀ, R]] in the
    reciprocally convex lemma) and the blocks (p, q) in `zeros` zero."""

    index: int
    block: int
    zeros: tuple[tuple[int, int], ...] = ()


def _add_tie(prog: MathematicalProgram, xs, size: int, tie: Tie) -> None:
    c = tie.block
    index = {pair: i for i, pair in enumerate(zip(*np.triu_indices(size)))}
    for q in range(1, size // c):
        for a, b in zip(*np.triu_indices(c)):
            prog.AddLinearEqualityConstraint(xs[index[a, b]] == xs[index[q * c + a, q * c + b]])
    for p, q in tie.zeros:
        for a in range(c):
            for b in range(c):
                prog.AddLinearEqualityConstraint(xs[index[p * c + a, q * c + b]] == 0.0)


def _solve_on_basis(values: list[np.ndarray], sizes: list[int], *, tied: tuple[Tie, ...] = ()) -> float:
    """max t s.t. −Φ ⪰ tI, X_k ⪰ tI, Σ tr X_k = 1, where Φ = Σ_k Σ_i x_{k,i}
    values[k][i] (values[k]: (s_k(s_k+1)/2, n, n), Φ on X_k's `_sym_basis`,
    s_k = sizes[k]), each `Tie` imposing its structure.  Returns t* (−inf
    if it fails)."""
    bases = [_sym_basis(d) for d in sizes]
    dim = values[0].shape[1]
    prog = MathematicalProgram()
    t = prog.NewContinuousVariables(1, "t")
    variables = [prog.NewContinuousVariables(len(b), f"X{k}") for k, b in enumerate(bases)]
    # −Φ − tI ⪰ 0 as an LMI F0 + Σ x_i F_i ⪰ 0.
    F = [np.zeros((dim, dim)), -np.eye(dim), *(-np.concatenate(values))]
    prog.AddLinearMatrixInequalityConstraint(F, np.concatenate([t, *variables]))
    trace_row = []
    for k, (basis, xs) in enumerate(zip(bases, variables)):
        # X_k − tI ⪰ 0
        Fk = [np.zeros_like(basis[0]), -np.eye(sizes[k])] + basis
        prog.AddLinearMatrixInequalityConstraint(Fk, np.concatenate([t, xs]))
        trace_row += [float(np.trace(E)) for E in basis]
    for tie in tied:
        _add_tie(prog, variables[tie.index], sizes[tie.index], tie)
    prog.AddLinearEqualityConstraint(np.array([trace_row]), [1.0], np.concatenate(variables))
    prog.AddLinearCost([-1.0], t)
    result = ClarabelSolver().Solve(prog)
    if not result.is_success():
        return -np.inf
    return float(result.GetSolution(t)[0])


def printed_lmi_matrix(B0: np.ndarray, B1: np.ndarray, tau: float, P, R, Z) -> np.ndarray:
    """Φ of (41) for ẽ' = N δ, N = [B0, B1] (each (d, d)); (2d, 2d)."""
    d = B0.shape[0]
    I, O = np.eye(d), np.zeros((d, d))
    N = np.hstack([B0, B1])
    M, Q, T = np.hstack([I, O]), np.hstack([O, I]), np.hstack([I, -I])
    PM = N.T @ P @ M
    return PM + PM.T + N.T @ R @ N - Q.T @ R @ Q + tau * M.T @ Z @ M - T.T @ Z @ T / tau  # (41)


def printed_lmi_holds(B0: np.ndarray, B1: np.ndarray, tau: float) -> bool:
    """True when (41) is feasible at delay τ (s) with P, R, Z ≻ 0."""
    d = B0.shape[0]
    t = _solve_lmi(lambda P, R, Z: printed_lmi_matrix(B0, B1, tau, P, R, Z), [d, d, d])
    return t > FEASIBLE_T


def jensen_lmi_matrix(system: DelaySystem, tau: float, P, *SZ) -> np.ndarray:
    """Φ of the Jensen LMI (module doc) at reported delay τ (s); SZ holds
    S_1..S_p then Z_1..Z_p; ((p+1)·d square)."""
    d = system.dim
    h = np.concatenate([[0.0], system.delays(tau)])
    p = len(h) - 1
    S, Z = SZ[:p], SZ[p:]
    E = [np.hstack([np.eye(d) if j == k else np.zeros((d, d)) for j in range(p + 1)])
         for k in range(p + 1)]
    G = np.hstack([system.A0, *system.mats])
    PE = G.T @ P @ E[0]
    phi = PE + PE.T
    Zsum = np.zeros((d, d))
    for k in range(1, p + 1):
        delta = h[k] - h[k - 1]
        D = E[k - 1] - E[k]
        phi = phi + E[k - 1].T @ S[k - 1] @ E[k - 1] - E[k].T @ S[k - 1] @ E[k]
        phi = phi - D.T @ Z[k - 1] @ D
        Zsum = Zsum + delta**2 * Z[k - 1]
    return phi + G.T @ Zsum @ G


def jensen_unknowns(system: DelaySystem) -> int:
    """Scalar unknowns of the Jensen LMI: P, S_1..S_p, Z_1..Z_p, each d(d+1)/2."""
    d = system.dim
    return (1 + 2 * len(system.mults)) * d * (d + 1) // 2


def jensen_lmi_holds(system: DelaySystem, tau: float) -> bool:
    """True when the Jensen LMI certifies stability at delay τ (s)."""
    d, p = system.dim, len(system.mults)
    t = _solve_lmi(lambda P, *SZ: jensen_lmi_matrix(system, tau, P, *SZ), [d] * (1 + 2 * p))
    return t > FEASIBLE_T


@dataclasses.dataclass
class LmiBound:
    """The largest delay τ (s) an LMI certifies, to `tol` s (None: not even
    the smallest delay tried); `capped` when it holds at `tau_cap` too."""

    tau: float | None
    capped: bool
    tau_cap: float

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def largest_delay(holds, *, tau_cap: float = 50.0, tau_min: float = 1e-3,
                  tol: float = 1e-3, guess: float | None = None) -> LmiBound:
    """Bisection for the largest τ ∈ [tau_min, tau_cap] with holds(τ), after
    doubling from `guess` (default 2·tau_min; e.g. the exact margin, which
    a sound LMI cannot pass); the LMIs hold on an interval [0, τ̂)."""
    if not holds(tau_min):
        return LmiBound(None, False, tau_cap)
    lo, hi = tau_min, min(guess, tau_cap) if guess and guess > tau_min else 2 * tau_min
    while hi < tau_cap and holds(hi):
        lo, hi = hi, 2 * hi
    if hi >= tau_cap:
        if holds(tau_cap):
            return LmiBound(tau_cap, True, tau_cap)
        hi = tau_cap
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if holds(mid) else (lo, mid)
    return LmiBound(lo, False, tau_cap)


def jensen_bound(system: DelaySystem, **kwargs) -> LmiBound:
    """Largest delay the Jensen LMI certifies for `system`."""
    return largest_delay(lambda tau: jensen_lmi_holds(system, tau), **kwargs)


def printed_bound(B0: np.ndarray, B1: np.ndarray, **kwargs) -> LmiBound:
    """Largest delay (41) certifies for ẽ' = B0 ẽ + B1 ẽ(t − τ)."""
    return largest_delay(lambda tau: printed_lmi_holds(B0, B1, tau), **kwargs)


def soundness_check(exact_margin: float | None, *, a0: float = SCALAR_SYSTEM[0],
                    a1: float = SCALAR_SYSTEM[1], B0=None, B1=None, tau_cap: float = 50.0) -> dict:
    """Applies (41) to a system with a known exact margin (default the
    scalar x' = a0 x + a1 x(t − τ); or matrices B0, B1) and reports whether
    it certifies a delay beyond that margin; `system` names the system."""
    system = ("the matrices B0, B1 given" if B0 is not None else
              f"x' = {a0:g}·x {'+' if a1 >= 0 else '−'} {abs(a1):g}·x(t − τ)".replace("-", "−"))
    B0 = np.array([[a0]]) if B0 is None else np.asarray(B0, float)
    B1 = np.array([[a1]]) if B1 is None else np.asarray(B1, float)
    bound = printed_bound(B0, B1, tau_cap=tau_cap)
    unsound = bound.tau is not None and exact_margin is not None and bound.tau > exact_margin
    if unsound:
        limit = f"every delay tried up to {bound.tau:g} s" if bound.capped else f"τ up to {bound.tau:.3f} s"
        why = (f"on the test system {system} (not the scenario's), the printed LMI (41) certifies"
               f" {limit}, but that system is unstable beyond its exact margin {exact_margin:.4f} s,"
               " so (41) is unsound: differentiating the"
               " functional (38) along ẽ' = Nδ gives MᵀRM − QᵀRQ and τNᵀZN, where (41) has"
               " NᵀRN − QᵀRQ and τMᵀZM; its Z-term then weighs ẽ instead of ẽ' and no"
               " longer pays for the Jensen term −(1/τ)TᵀZT, so ξ ≺ 0 does not imply v̇ < 0")
    else:
        why = f"on the test system {system}, the printed LMI (41) certified no delay beyond its exact margin"
    return {"system": system, "exact_margin": exact_margin, "printed_bound": bound.as_dict(),
            "unsound": bool(unsound), "explanation": why}


def _congruence(L: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(LᵀXR + RᵀXL)/2 for X on each element of `_sym_basis(p)`; L, R (p, n);
    returns (p(p+1)/2, n, n)."""
    p = L.shape[0]
    O = np.einsum("an,bm->abnm", L, R)
    S = O + O.transpose(1, 0, 2, 3)
    S[np.arange(p), np.arange(p)] = O[np.arange(p), np.arange(p)]
    values = S[np.triu_indices(p)]
    return 0.5 * (values + values.transpose(0, 2, 1))


def _factors(system: VaryingDelaySystem) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """For each varying delay k, mats[k] = M_k C_k with C_k (r_k, c)
    orthonormal rows and r_k its rank (SVD): the delayed signal is
    z_k = C_k y, r_k numbers (one for a term β(x_i − x_j): a rank-1 term)."""
    factors = {}
    for k, A in enumerate(system.mats):
        if system.upper[k] > system.lower[k]:
            U, S, Vt = np.linalg.svd(A, full_matrices=False)
            r = max(1, int(np.sum(S > RANK_TOL * max(S[0], 1e-300))))
            factors[k] = (U[:, :r] * S[:r], Vt[:r])
    return factors


def _legendre_gammas(order: int) -> np.ndarray:
    """γ_il = (2l + 1)(1 − (−1)^(i+l)) for l < i ≤ order (0 elsewhere): the
    shifted Legendre polynomials' derivatives, ℓ_i' = Σ_l γ_il ℓ_l on [0, 1]."""
    i, l = np.meshgrid(np.arange(order + 1), np.arange(order + 1), indexing="ij")
    return np.where(l < i, (2 * l + 1) * (1 - (-1.0) ** (i + l)), 0.0)


@dataclasses.dataclass
class _Xi:
    """Row selectors of ξ's parts (module doc) in an identity of ξ's size
    plus the c rows r of the Schur complement (last): X; y(t − c_j) (Y[j],
    Y[0] = y(t)); Ω_{j,l} (segment j = [t − c_{j+1}, t − c_j], l < order);
    z_k(t − h_k(t)) per varying delay k; its sub-interval averages ν1_k, ν2_k
    (order ≥ 1)."""

    points: list[float]
    X: np.ndarray
    Y: list[np.ndarray]
    Om: list[list[np.ndarray]]
    Zv: dict[int, np.ndarray]
    Nu: dict[int, tuple[np.ndarray, np.ndarray]]
    r: np.ndarray


def _xi(system: VaryingDelaySystem, factors: dict, order: int) -> _Xi:
    """ξ's layout for `system` at this order (`_factors`' ranks for z_k, ν)."""
    d, c = system.dim, len(system.cols)
    points = sorted({0.0, *system.lower, *system.upper})
    m = len(points) - 1
    ranks = [C.shape[0] for _, C in factors.values()]
    blocks = [d] + [c] * m + [c] * (m * order) + ranks + ([u for u in ranks for _ in (0, 1)] if order else [])
    ends = np.cumsum(blocks)
    I = np.eye(ends[-1] + c)
    rows = [I[e - u: e] for u, e in zip(blocks, ends)]
    Y = [rows[0][system.cols]] + rows[1: m + 1]
    Om = [rows[1 + m + order * j: 1 + m + order * (j + 1)] for j in range(m)]
    first = 1 + m + m * order
    Zv = dict(zip(factors, rows[first: first + len(ranks)]))
    nus = rows[first + len(ranks):]
    Nu = {k: (nus[2 * i], nus[2 * i + 1]) for i, k in enumerate(factors)} if order else {}
    return _Xi(points=points, X=rows[0], Y=Y, Om=Om, Zv=Zv, Nu=Nu, r=I[ends[-1]:])


def _segment_terms(system: VaryingDelaySystem, xi: _Xi, G: np.ndarray, order: int) -> tuple[list, list]:
    """P's term (on η = (X, Ω_{j,l})) and Q_j, Z_j's (Bessel–Legendre of
    order `order` on each segment): values and sizes."""
    gamma = _legendre_gammas(order)
    Y, Om, points = xi.Y, xi.Om, xi.points
    m = len(points) - 1
    # χ_{j,i} = y(t − c_j) − (−1)^i y(t − c_{j+1}) − Σ_{l<i} γ_il Ω_{j,l}: δ_j Ω̇_{j,i} (i < N) and the
    # Bessel–Legendre terms (i ≤ N)
    chi = [[Y[j] - (-1.0) ** i * Y[j + 1] - sum((gamma[i, l] * Om[j][l] for l in range(i)), 0 * Y[j])
            for i in range(order + 1)] for j in range(m)]
    H = np.vstack([xi.X] + [Om[j][l] for j in range(m) for l in range(order)])
    Hdot = np.vstack([G] + [chi[j][l] / (points[j + 1] - points[j]) for j in range(m) for l in range(order)])
    values, sizes = [2.0 * _congruence(H, Hdot)], [H.shape[0]]
    V = G[system.cols]
    for j in range(m):
        delta = points[j + 1] - points[j]
        values.append(_congruence(Y[j], Y[j]) - _congruence(Y[j + 1], Y[j + 1]))          # Q_j
        bessel = sum((2 * i + 1) * _congruence(x, x) for i, x in enumerate(chi[j]))
        values.append(delta**2 * _schur(xi.r, V) - bessel)                                # Z_j
        sizes += [len(system.cols)] * 2
    return values, sizes


def _schur(L: np.ndarray, R: np.ndarray) -> np.ndarray:
    """ẏᵀUẏ (ẏ = Rξ) as its Schur complement [[·, RᵀU], [UR, −U]] on the
    rows L = r: sparse in the unknowns, where RᵀUR would fill Φ densely."""
    return 2.0 * _congruence(L, R) - _congruence(L, L)


def _varying_terms(system: VaryingDelaySystem, xi: _Xi, factors: dict, V: np.ndarray, *,
                   first: int) -> tuple[list, list, list]:
    """W_k (reciprocally convex, Jensen or, with ν, Wirtinger) and T_k (the
    S-procedure: the interval's average Ω̄_k between ν1_k and ν2_k) per varying delay k:
    values, sizes and ties; `first`: the index of the first unknown."""
    at = {p: j for j, p in enumerate(xi.points)}
    values, sizes, tied = [], [], []
    for k, (_, C) in factors.items():
        a, b = at[system.lower[k]], at[system.upper[k]]
        eps, u, z = system.upper[k] - system.lower[k], C.shape[0], xi.Zv[k]
        za, zb = C @ xi.Y[a], C @ xi.Y[b]
        omega = [za - z, z - zb]
        if k in xi.Nu:
            nu1, nu2 = xi.Nu[k]
            omega = [za - z, ROOT3 * (za + z - 2 * nu1), z - zb, ROOT3 * (z + zb - 2 * nu2)]
        G = np.vstack(omega)
        pick = np.vstack([C @ xi.r, np.zeros((G.shape[0] - u, xi.r.shape[1]))])
        values.append(eps**2 * _schur(pick, np.vstack([C @ V, pick[u:]])) - _congruence(G, G))   # W_k
        blocks = len(omega)
        tied.append(Tie(first + len(sizes), u, ((0, 1), (2, 3)) if blocks == 4 else ()))
        sizes.append(blocks * u)
        if k in xi.Nu:
            mean = sum(((xi.points[j + 1] - xi.points[j]) / eps) * xi.Om[j][0] for j in range(a, b))
            values.append(_congruence(nu1 - C @ mean, C @ mean - nu2))                            # T_k
            sizes.append(u)
    return values, sizes, tied


def interval_lmi_values(system: VaryingDelaySystem, *, order: int = 0) -> tuple[list, list[int], tuple]:
    """Φ of the interval time-varying delay LMI of Bessel–Legendre order
    `order` (module doc; 0: Jensen, the fast one) on the basis of each
    unknown (P; Q_j, Z_j per segment; W_k and, order ≥ 1, T_k per varying
    delay), their sizes and ties (`Tie`: W_k's structure), for
    `_solve_on_basis`.  A varying delay k enters through z_k = C_k y
    (`_factors`: as many numbers as the rank of its term, one for the
    pairwise differences of the models), so R_k, W_k's blocks, T_k and the
    ξ entries z_k(t − h_k(t)), ν1_k, ν2_k have r_k rows."""
    factors = _factors(system)
    xi = _xi(system, factors, order)
    at = {p: j for j, p in enumerate(xi.points)}
    G = system.A0 @ xi.X                                                        # Ẋ = Γ ξ
    for k, A in enumerate(system.mats):
        G = G + (factors[k][0] @ xi.Zv[k] if k in factors else A @ xi.Y[at[system.lower[k]]])
    values, sizes = _segment_terms(system, xi, G, order)
    more, more_sizes, tied = _varying_terms(system, xi, factors, G[system.cols], first=len(sizes))
    return values + more, sizes + more_sizes, tuple(tied)


def interval_unknowns(system: VaryingDelaySystem, *, order: int = 0) -> int:
    """Scalar unknowns of the interval LMI of order `order` (before W_k's
    ties): P on X and the N·m moments, Q_j and Z_j per segment, W_k (and,
    order ≥ 1, T_k) per varying delay (on the r_k numbers of z_k, `_factors`)."""
    d, c = system.dim, len(system.cols)
    m = len({0.0, *system.lower, *system.upper}) - 1
    ranks = [C.shape[0] for _, C in _factors(system).values()]
    p = d + order * c * m
    per_delay = [(2 * u * (4 * u + 1) + u * (u + 1) // 2) if order else u * (2 * u + 1) for u in ranks]
    return p * (p + 1) // 2 + m * c * (c + 1) + sum(per_delay)


def interval_lmi_name(order: int) -> str:
    """The interval LMI of order `order` by its inequality's name."""
    return {0: "Jensen", 1: "Wirtinger"}.get(order, f"Bessel–Legendre order {order}")


def interval_lmi_holds(system: VaryingDelaySystem, *, order: int = 0) -> bool:
    """True when the interval LMI of Bessel–Legendre order `order` certifies
    `system` for every delay function h_k(t) ∈ [lower[k], upper[k]] (no
    bound on ḣ_k needed)."""
    values, sizes, tied = interval_lmi_values(system, order=order)
    return _solve_on_basis(values, sizes, tied=tied) > FEASIBLE_T
