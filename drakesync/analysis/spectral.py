"""Characteristic roots and the exact delay margin of a `DelaySystem`.

The characteristic matrix of Ẋ = A0 X + Σ_m A_m X(t − m u) is
Δ(s) = s I − A0 − Σ_m A_m e^{−s m u}; its zeros are the system's roots.
Two independent computations of the delay margin (the smallest delay at
which a root reaches the imaginary axis):

1. `margin_by_collocation`: the rightmost roots at a given delay by
   Chebyshev collocation of the infinitesimal generator on [−τ_max, 0]
   (Breda, Maset & Vermiglio, SIAM J. Sci. Comput. 27, 2005; the method of
   TRACE-DDE and of DDE-BIFTOOL's `eigAD`), each refined by Newton on
   det Δ(s) (step −1/tr(Δ⁻¹Δ')); the margin is the first sign change of the
   rightmost real part on a grid of delays, refined by bisection.
2. `crossings`: every imaginary-axis root at any delay, found on the unit
   circle.  On s = iω put z = e^{−iωu}, |z| = 1: iω is an eigenvalue of
   M(z) = A0 + Σ A_m z^m (Chen, Gu & Nett, Automatica 31, 1995).  So the
   crossings are the points θ ∈ [0, 2π) where an eigenvalue of the d×d
   matrix M(e^{−iθ}) has real part 0 (θ ∈ [π, 2π] holds the conjugates).
   θ ∈ [0, π] is bisected until each interval is either certified free of
   such points by a Gershgorin bound in M's eigenvector basis
   (`_circle_eigen`) or shorter than LEAF_RAD; each leaf's eigenvalue
   nearest the axis is refined by Newton on Δ(iω; u) = 0 in (ω, u), every
   seed at once.  θ and the seeds go in batches of CHUNK_BYTES, so memory
   does not grow with the leaves (4000 of them on a 36-state loop with
   delay multiples up to 60, whose bound certifies nothing: 15 s).  When
   none exists and the delay-free system is stable, the system is stable
   for every delay: a certificate, not a scan of delays.  (The algebraic
   form of the same test, the Kronecker sum M(z) ⊕ M(1/z) as a matrix
   polynomial of degree 2m in z, needs the eigenvalues of a 2m·d² square
   companion matrix: 9000 for the ring5 scenario, hours; the bisection
   needs a few hundred d×d eigen-decompositions.)

Both methods take complex matrices too: a mode of a directed graph's loop
(`linear_model.modal_systems`, κ a complex Laplacian eigenvalue) has a
characteristic equation with complex coefficients, whose roots are not
closed under conjugation.  The crossing search then covers θ ∈ [0, 2π) and
crossings at ω < 0 (a crossing's ω keeps its sign there).
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np

from drakesync.analysis.linear_model import DelaySystem

INITIAL_INTERVALS = 64     # first partition of θ ∈ [0, π] in the crossing search
LEAF_RAD = 1e-3            # θ-width (rad) at which an uncertified interval is a leaf
MAX_OPEN = 200_000         # uncertified intervals at one level before the search gives up
CHUNK_BYTES = 64 << 20     # memory of one batch of θ points (or Newton seeds) in the crossing search


def _delay_sum(system: DelaySystem, weights: np.ndarray) -> np.ndarray:
    """Σ_k weights[k] mats[k] (weights (p,), complex): (d, d), one product."""
    if not system.mats:
        return np.zeros((system.dim, system.dim), dtype=complex)
    return (weights @ system.stacked_mats).reshape(system.dim, system.dim)


def characteristic_matrix(system: DelaySystem, s: complex, tau: float) -> np.ndarray:
    """Δ(s) = s I − A0 − Σ A_m e^{−s τ_m} at reported delay τ (s); (d, d)."""
    return s * np.eye(system.dim) - system.A0 - _delay_sum(system, np.exp(-s * system.delays(tau)))


def _dDelta_ds(system: DelaySystem, s: complex, tau: float) -> np.ndarray:
    h = system.delays(tau)
    return np.eye(system.dim) + _delay_sum(system, h * np.exp(-s * h))


def newton_root(system: DelaySystem, s: complex, tau: float, *, iters: int = 30,
                tol: float = 1e-13) -> tuple[complex, bool]:
    """Newton on det Δ(s) = 0 from s: s ← s − 1/tr(Δ⁻¹ Δ').  Returns the
    root and whether it converged."""
    for _ in range(iters):
        try:
            step = 1.0 / np.trace(np.linalg.solve(characteristic_matrix(system, s, tau),
                                                  _dDelta_ds(system, s, tau)))
        except np.linalg.LinAlgError:
            return s, True   # Δ(s) exactly singular: s is a root
        s = s - step
        if abs(step) <= tol * max(1.0, abs(s)):
            return s, True
    return s, False


def _cheb(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Chebyshev points x_j = cos(jπ/n), j = 0..n, and the differentiation
    matrix (Trefethen, Spectral Methods in MATLAB, cheb.m)."""
    x = np.cos(np.pi * np.arange(n + 1) / n)
    c = np.ones(n + 1)
    c[0] = c[-1] = 2.0
    c *= (-1.0) ** np.arange(n + 1)
    X = np.tile(x, (n + 1, 1)).T
    dX = X - X.T
    D = np.outer(c, 1.0 / c) / (dX + np.eye(n + 1))
    D -= np.diag(D.sum(axis=1))
    return x, D


def _lagrange_row(x: np.ndarray, point: float) -> np.ndarray:
    """Values at `point` of the Lagrange basis on Chebyshev points x
    (barycentric weights (−1)^j, halved at the ends)."""
    hit = np.flatnonzero(np.isclose(x, point, rtol=0, atol=1e-14))
    if hit.size:
        row = np.zeros_like(x)
        row[hit[0]] = 1.0
        return row
    w = (-1.0) ** np.arange(len(x))
    w[0] *= 0.5
    w[-1] *= 0.5
    t = w / (point - x)
    return t / t.sum()


def generator_matrix(system: DelaySystem, tau: float, *, nodes: int = 32) -> np.ndarray:
    """The collocated infinitesimal generator at reported delay τ (s): its
    eigenvalues approximate the rightmost roots.  Only the c state
    components that some A_m reads (the positions x in a closed loop) need
    a history, so the state is X(t) (d) and those components at the nodes
    θ_1..θ_nodes ∈ [−h_max, 0): (d + nodes·c) square."""
    d = system.dim
    h_max = float(np.max(system.delays(tau))) if system.mults else 0.0
    if h_max <= 0.0:
        return system.total()
    cols = np.flatnonzero(np.any(np.abs(np.array(system.mats)) > 0, axis=(0, 1)))
    x, Dx = _cheb(nodes)
    D = (2.0 / h_max) * Dx                      # θ = h_max (x − 1)/2 ∈ [−h_max, 0]; θ_0 = 0
    I = np.eye(len(cols))
    G = np.zeros((d + nodes * len(cols),) * 2, dtype=system.A0.dtype)
    G[:d, :d] = system.A0
    for h, A in zip(system.delays(tau), system.mats):   # Ẋ ∋ A_m X(−h_m), interpolated
        row = _lagrange_row(x, 1.0 - 2.0 * h / h_max)
        G[:d, cols] += row[0] * A[:, cols]
        G[:d, d:] += np.kron(row[None, 1:], A[:, cols])
    G[d:, cols] = np.kron(D[1:, :1], I)         # φ_j' = Σ_k D_jk φ_k, φ_0 = X[cols]
    G[d:, d:] = np.kron(D[1:, 1:], I)
    return G


def rightmost_roots(system: DelaySystem, tau: float, *, count: int = 6,
                    nodes: int = 32) -> np.ndarray:
    """The `count` rightmost characteristic roots at delay τ (s), by
    collocation then Newton, sorted by decreasing real part (conjugates
    both listed)."""
    if tau <= 0 or not system.mults:
        ev = np.linalg.eigvals(system.total())
        return ev[np.argsort(-ev.real)][:count]
    ev = np.linalg.eigvals(generator_matrix(system, tau, nodes=nodes))
    ev = ev[np.argsort(-ev.real)][: 2 * count]
    roots = []
    for s in ev:
        r, ok = newton_root(system, s, tau)
        r = r if ok and abs(r - s) < 0.1 * max(1.0, abs(s)) else s
        if all(abs(r - q) > 1e-8 * max(1.0, abs(r)) for q in roots):
            roots.append(r)
    roots = np.array(roots)
    return roots[np.argsort(-roots.real)][:count]


def spectral_abscissa(system: DelaySystem, tau: float, *, nodes: int = 32) -> float:
    """max Re s over the characteristic roots at delay τ (s), 1/s."""
    return float(rightmost_roots(system, tau, count=2, nodes=nodes)[0].real)


@dataclasses.dataclass
class Crossing:
    """A root s = iω (ω in rad/s; its conjugate too for a real system, where
    ω > 0) on the imaginary axis at delay τ (s), the smallest of its family
    τ + k·period, k = 0, 1, ... (period in s)."""

    tau: float
    omega: float
    period: float   # the family repeats every `period` seconds of τ


def _delay_rows(system: DelaySystem) -> tuple[np.ndarray, np.ndarray, list[slice]]:
    """The delayed matrices by their non-zero rows (a delay term feeds one
    receiver's rows): A_m = E_m R_m with R_m = A_m[rows_m] and E_m the
    identity's columns rows_m.  Returns the rows R_m stacked (Σ r_m, d), their
    row indices (Σ r_m,) and each m's slice of them."""
    rows, index, segments, start = [], [], [], 0
    for A in system.mats:
        nonzero = np.flatnonzero(np.any(A != 0, axis=1))
        rows.append(A[nonzero])
        index.append(nonzero)
        segments.append(slice(start, start + len(nonzero)))
        start += len(nonzero)
    return np.concatenate(rows), np.concatenate(index), segments


def theta_chunk(values: int) -> int:
    """θ points (or Newton seeds) per batch when each needs `values`
    complex numbers: a batch stays within CHUNK_BYTES."""
    return max(1, CHUNK_BYTES // (16 * values))


def _circle_eigen(system: DelaySystem, thetas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues λ_k of M(e^{−iθ}) for each θ (rad; shape (t,)) and how
    far each is certified off the axis (rad): no eigenvalue of M(e^{−iθ'})
    near λ_k is on the imaginary axis for |θ' − θ| < reach_k.  Both (t, d).

    With M(e^{−iθ}) = V Λ V⁻¹, V⁻¹ M(e^{−iθ'}) V = Λ + Σ_m (e^{−imθ'} − e^{−imθ}) V⁻¹A_mV,
    and |e^{−imθ'} − e^{−imθ}| ≤ m |θ' − θ|: by Gershgorin, every eigenvalue
    at θ' lies in a disc around some λ_k of radius |θ' − θ| L_k, with
    L_k = Σ_m m Σ_j |(V⁻¹A_mV)_kj|, which misses the axis while
    |θ' − θ| < reach_k = |Re λ_k| / L_k (times a safety factor for rounding).
    V⁻¹A_mV = (V⁻¹)[:, rows_m] (R_m V) (`_delay_rows`: r_m rows, not d); θ
    in batches of `theta_chunk` points (memory CHUNK_BYTES, whatever t)."""
    mults = np.asarray(system.mults, dtype=float)
    rows, index, segments = _delay_rows(system)
    d = system.dim
    ev = np.empty((len(thetas), d), dtype=complex)
    reach = np.empty((len(thetas), d))
    mats = np.asarray(system.mats).reshape(len(mults), d * d)
    step = theta_chunk(4 * d * d + 2 * d * len(index))      # M, V, V⁻¹, a product; both factors
    for start in range(0, len(thetas), step):
        part = slice(start, start + step)
        M = system.A0 + (np.exp(-1j * np.outer(thetas[part], mults)) @ mats).reshape(-1, d, d)
        ev[part], V = np.linalg.eig(M)
        with np.errstate(all="ignore"):
            left, right = np.linalg.inv(V)[:, :, index], rows @ V          # (t, d, Σr), (t, Σr, d)
            gain = sum(m * np.abs(left[:, :, seg] @ right[:, seg]).sum(axis=2)
                       for m, seg in zip(mults, segments))
            reach[part] = 0.99 * np.abs(ev[part].real) / gain
    return ev, np.nan_to_num(reach, nan=0.0)


def _uncertified_leaves(system: DelaySystem) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Bisects θ ∈ [0, π] (z = e^{−iθ}; [π, 2π] holds the conjugates of a
    real system; a complex one is bisected on [0, 2π]) until
    each interval is certified by `_circle_eigen` or at most LEAF_RAD wide:
    the leaves' midpoints (l,), eigenvalues and reaches (l, d), and their
    common width (rad).  Every crossing lies in a leaf."""
    span = np.pi if system.is_real else 2 * np.pi
    intervals = INITIAL_INTERVALS if system.is_real else 2 * INITIAL_INTERVALS
    edges = np.linspace(0.0, span, intervals + 1)
    lo, hi = edges[:-1], edges[1:]
    width = span / intervals
    while True:
        mid = 0.5 * (lo + hi)
        ev, reach = _circle_eigen(system, mid)
        open_ = 0.5 * width >= reach.min(axis=1, initial=np.inf)
        if width <= LEAF_RAD or not open_.any():
            return mid[open_], ev[open_], reach[open_], width
        if 2 * open_.sum() > MAX_OPEN:   # eigenvectors too ill-conditioned for the bound
            warnings.warn(f"crossing search: {open_.sum()} intervals of θ {width:.1e} rad wide not"
                          " certified; a crossing may be missed", stacklevel=4)
            return mid[open_], ev[open_], reach[open_], width
        lo, hi = np.concatenate([lo[open_], mid[open_]]), np.concatenate([mid[open_], hi[open_]])
        width *= 0.5


def _crossing_seeds(system: DelaySystem) -> list[tuple[complex, complex]]:
    """(z, λ): |z| = 1 and λ an eigenvalue of M(z) near the imaginary axis,
    one for each eigenvalue whose disc touches the axis at each leaf of
    `_uncertified_leaves` where the nearest reach is a local minimum along
    its run of adjacent leaves (one run surrounds each crossing)."""
    mid, ev, reach, width = _uncertified_leaves(system)
    order = np.argsort(mid)
    mid, ev, reach = mid[order], ev[order], reach[order]
    g = reach.min(axis=1, initial=np.inf)
    adjacent = np.diff(mid) < 1.5 * width
    left = np.concatenate([[np.inf], np.where(adjacent, g[:-1], np.inf)])
    right = np.concatenate([np.where(adjacent, g[1:], np.inf), [np.inf]])
    seeds = []
    for k in np.flatnonzero((g <= left) & (g <= right)):
        seeds += [(np.exp(-1j * mid[k]), lam) for lam in ev[k, reach[k] <= 0.5 * width]]
    return seeds


def _batch_inv(D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """D⁻¹ of each (d, d) of D (n, d, d), and which D are exactly singular
    (their inverse left NaN)."""
    try:
        return np.linalg.inv(D), np.zeros(len(D), dtype=bool)
    except np.linalg.LinAlgError:
        out, singular = np.full_like(D, np.nan), np.zeros(len(D), dtype=bool)
        for k, Dk in enumerate(D):
            try:
                out[k] = np.linalg.inv(Dk)
            except np.linalg.LinAlgError:
                singular[k] = True
        return out, singular


def _batch_solve2(J: np.ndarray) -> np.ndarray:
    """J⁻¹ (−1, 0) for each real 2×2 J (n, 2, 2): (n, 2), NaN where J is singular."""
    rhs = np.broadcast_to([-1.0, 0.0], (len(J), 2))[..., None]
    try:
        return np.linalg.solve(J, rhs)[..., 0]
    except np.linalg.LinAlgError:
        out = np.full((len(J), 2), np.nan)
        for k, Jk in enumerate(J):
            try:
                out[k] = np.linalg.solve(Jk, [-1.0, 0.0])
            except np.linalg.LinAlgError:
                pass
        return out


def _characteristic_batch(system: DelaySystem, omega: np.ndarray, u: np.ndarray, *,
                          derivatives: bool = True) -> tuple[np.ndarray, ...]:
    """Δ(iω; u) at each (ω, u) (n,), u the delay unit, and with
    `derivatives` ∂Δ/∂ω and ∂Δ/∂u: (n, d, d) each."""
    d, mults = system.dim, np.asarray(system.mults, dtype=float)
    s = 1j * omega[:, None]
    h = mults * u[:, None]                                               # (n, p) delays in units of u
    E = np.exp(-s * h)
    stack = lambda w: (w @ system.stacked_mats).reshape(-1, d, d)  # noqa: E731
    D = -stack(E)
    D -= system.A0
    D[:, np.arange(d), np.arange(d)] += s
    if not derivatives:
        return (D,)
    dD_domega = stack(1j * h * E)
    dD_domega[:, np.arange(d), np.arange(d)] += 1j
    return D, dD_domega, stack(mults * s * E)


def _newton_steps(system: DelaySystem, omega: np.ndarray, u: np.ndarray) -> np.ndarray:
    """One Newton step (dω, du) on Δ(iω; u) = 0 in the real unknowns (ω, u)
    at each of n points: the two real equations are Re and Im of log det's
    increment.  (n, 2); NaN where Δ is exactly singular (a root) or the step
    is undefined."""
    D, dD_domega, dD_du = _characteristic_batch(system, omega, u)
    Dinv, singular = _batch_inv(D)
    # det Δ ≈ det Δ0 (1 + tr(Δ⁻¹ dΔ)): solve tr(Δ⁻¹ ∂Δ/∂ω) dω + tr(Δ⁻¹ ∂Δ/∂u) du = −1
    a = np.einsum("nij,nji->n", Dinv, dD_domega)
    b = np.einsum("nij,nji->n", Dinv, dD_du)
    J = np.stack([np.stack([a.real, b.real], -1), np.stack([a.imag, b.imag], -1)], -2)
    steps = _batch_solve2(np.nan_to_num(J))
    steps[singular] = np.nan
    return steps


def _scaled_step(step: np.ndarray, previous: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A Newton step (n, 2) scaled by the root's multiplicity m where the
    steps shrink linearly (each 1 − 1/m of the last, `_refine_crossings`),
    then damped (a Newton step on log det is good only near the root); and
    the unscaled sizes (n,)."""
    size = np.hypot(step[:, 0], step[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = size / previous
        linear = (ratio > 0.3) & (ratio < 0.98)
        step = np.where(linear[:, None], step * np.round(1.0 / (1.0 - ratio))[:, None], step)
    damp = np.minimum(1.0, 0.2 * np.maximum(np.abs(omega), 1e-3) / np.maximum(np.abs(step[:, 0]), 1e-300))
    return step * damp[:, None], size


def _refine_crossings(system: DelaySystem, omega: np.ndarray, u: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Newton on Δ(iω; u) = 0 in (ω, u), u the delay unit, from each of n
    starts at once.  A root of multiplicity m (a Jordan block of the
    Laplacian: equal modes repeated) makes Newton on log det converge
    linearly, each step 1 − 1/m of the last: the step is then scaled by m
    (estimated from that ratio).  Such a root is known only to about
    eps^(1/m), where the iterates wander: when Newton does not converge,
    the iterate with the smallest |det Δ| is returned (with False).
    Returns ω, u and converged, each (n,)."""
    omega, u = np.array(omega, dtype=float), np.array(u, dtype=float)
    n = len(omega)
    previous, step = np.full(n, np.nan), np.zeros((n, 2))
    best = np.full(n, np.inf), omega.copy(), u.copy()           # |det Δ| (log), ω, u
    open_, converged = np.ones(n, dtype=bool), np.zeros(n, dtype=bool)
    for _ in range(60):
        k = np.flatnonzero(open_)
        if not len(k):
            break
        raw = _newton_steps(system, omega[k], u[k])
        root = np.isnan(raw[:, 0])                                # Δ singular: a root
        converged[k[root]], open_[k[root]] = True, False
        k, raw = k[~root], raw[~root]
        step[k], previous[k] = _scaled_step(raw, previous[k], omega[k])
        omega[k] += step[k, 0]
        u[k] += step[k, 1]
        done = ((np.abs(step[k, 0]) < 1e-14 * np.maximum(1.0, np.abs(omega[k])))
                & (np.abs(step[k, 1]) < 1e-14 * np.maximum(1.0, u[k])))
        converged[k[done]], open_[k[done]] = True, False
        k = k[~done]
        D = _characteristic_batch(system, omega[k], u[k], derivatives=False)[0]
        residual = np.linalg.slogdet(D)[1]
        better = residual < best[0][k]
        for array, value in zip(best, (residual, omega[k], u[k])):
            array[k[better]] = value[better]
    small = open_ & (np.abs(step[:, 0]) < 1e-9) & (np.abs(step[:, 1]) < 1e-9)
    converged |= small
    wander = open_ & ~small
    omega[wander], u[wander] = best[1][wander], best[2][wander]
    return omega, u, converged


def _crossing_start(system: DelaySystem, z: complex, lam: complex,
                    scale: float) -> tuple[float, float] | None:
    """(ω, u) to start Newton from for an eigenvalue λ ≈ iω of M(z), |z| = 1
    (None where λ is on the real axis; for a real system one with ω > 0,
    the conjugate of λ at z̄ standing for λ < 0)."""
    if abs(lam.imag) < 1e-9 * scale:
        return None
    if system.is_real and lam.imag < 0:
        lam, z = np.conj(lam), np.conj(z)
    omega = lam.imag
    theta = (-np.angle(z) * np.sign(omega)) % (2 * np.pi)      # z = e^{−iωu}: |ω| u ≡ θ
    u0 = theta / abs(omega)
    if u0 <= 1e-12:
        u0 += 2 * np.pi / abs(omega)
    return omega, u0


def _crossing_at(system: DelaySystem, omega0: float, omega_r: float, u_r: float,
                 scale: float) -> Crossing | None:
    """The crossing Newton reached from ω0 (`_refine_crossings`), or None
    where it is not one (ω changed sign, or Δ(iω) not singular).  A root
    of multiplicity m (a Jordan block) is found only to about eps^(1/m):
    Newton then stops short of its tolerance, and the singular value
    decides."""
    if omega_r * omega0 <= 0:
        return None
    period = 2 * np.pi / abs(omega_r)
    u_r = u_r % period
    if u_r <= 1e-12:
        u_r += period
    tau = u_r * system.tau_of_unit
    s_min = np.linalg.svd(characteristic_matrix(system, 1j * omega_r, tau), compute_uv=False)[-1]
    if s_min > 1e-7 * scale:
        return None
    return Crossing(tau=tau, omega=omega_r, period=period * system.tau_of_unit)


def crossings(system: DelaySystem) -> list[Crossing]:
    """Every imaginary-axis crossing (ω > 0 for a real system), each with
    the smallest positive delay of its family, sorted by delay."""
    if not system.mults:
        return []
    result: list[Crossing] = []
    scale = 1.0 + np.linalg.norm(system.A0, 2) + sum(np.linalg.norm(A, 2) for A in system.mats)
    starts = [x for z, lam in _crossing_seeds(system) if (x := _crossing_start(system, z, lam, scale))]
    if not starts:
        return []
    omega0, u0 = np.array(starts).T
    step = theta_chunk(8 * system.dim ** 2)          # seeds per batch: Δ, its derivatives, Δ⁻¹, products
    refined = [_refine_crossings(system, omega0[a: a + step], u0[a: a + step])[:2]
               for a in range(0, len(omega0), step)]
    for w0, w, u in zip(omega0, *(np.concatenate(r) for r in zip(*refined))):
        found = _crossing_at(system, w0, w, u, scale)
        if found and all(abs(c.tau - found.tau) > 1e-9 or abs(c.omega - found.omega) > 1e-7
                         for c in result):
            result.append(found)
    return sorted(result, key=lambda c: c.tau)


@dataclasses.dataclass
class Margin:
    """The exact delay margin τ* (s, None: stable for every delay, 0.0:
    unstable without delay) and its crossing frequency ω (rad/s; negative
    only for a complex mode)."""

    tau: float | None
    omega: float | None
    stable_without_delay: bool
    method: str

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def delay_free_stable(system: DelaySystem) -> bool:
    return bool(np.max(np.linalg.eigvals(system.total()).real) < 0)


def crossing_search(system: DelaySystem) -> tuple[Margin, list[Crossing]]:
    """`margin_by_crossings` and the `crossings` it rests on (none where the
    delay-free system is unstable), from one search."""
    if not delay_free_stable(system):
        return Margin(0.0, None, False, "crossings"), []
    found = crossings(system)
    if not found:
        return Margin(None, None, True, "crossings"), found
    return Margin(found[0].tau, found[0].omega, True, "crossings"), found


def margin_by_crossings(system: DelaySystem) -> Margin:
    """Method 2: the smallest crossing delay; `tau=None` (stable for every
    delay) when the delay-free system is stable and no root ever reaches
    the imaginary axis."""
    return crossing_search(system)[0]


def _bisect(f, lo: float, hi: float, *, xtol: float) -> float:
    """The sign change of f in [lo, hi] (f(lo) < 0 ≤ f(hi)), by
    regula falsi (Illinois) with bisection fallback, to xtol."""
    flo, fhi = f(lo), f(hi)
    side = 0
    while hi - lo > xtol:
        mid = hi - fhi * (hi - lo) / (fhi - flo)
        if not lo + 0.01 * (hi - lo) < mid < hi - 0.01 * (hi - lo):
            mid = 0.5 * (lo + hi)
        fm = f(mid)
        if fm < 0:
            lo, flo = mid, fm
            if side == -1:
                fhi *= 0.5
            side = -1
        else:
            hi, fhi = mid, fm
            if side == 1:
                flo *= 0.5
            side = 1
    return 0.5 * (lo + hi)


def margin_by_collocation(system: DelaySystem, *, tau_max: float, steps: int = 40,
                          nodes: int = 16, xtol: float = 1e-11) -> Margin:
    """Method 1: scans the rightmost real part on τ ∈ (0, tau_max] (`steps`
    points) and refines the first sign change; `tau=None` means no crossing
    below tau_max (a scan proves nothing beyond it)."""
    if not delay_free_stable(system):
        return Margin(0.0, None, False, "collocation")
    f = lambda tau: spectral_abscissa(system, tau, nodes=nodes)  # noqa: E731
    prev = 1e-9 * tau_max
    for tau in np.linspace(tau_max / steps, tau_max, steps):
        if f(tau) >= 0:
            star = _bisect(f, prev, tau, xtol=xtol)
            roots = rightmost_roots(system, star, count=2, nodes=nodes)
            omega = roots[0].imag if not system.is_real else abs(roots[0].imag)
            return Margin(star, float(omega), True, "collocation")
        prev = tau
    return Margin(None, None, True, "collocation")


def scalar_margin(a: float, b: float) -> float | None:
    """Closed form for x' = −a x − b x(t − τ): arccos(−a/b)/sqrt(b² − a²)
    where b > |a|; None (stable for every delay) where |b| ≤ a."""
    if b > abs(a):
        return math.acos(-a / b) / math.sqrt(b * b - a * a)
    if abs(b) <= a:
        return None
    raise ValueError("x' = −a x − b x(t−τ) is unstable without delay (a + b ≤ 0)")
