"""The exact margin of the sampled loop: the loop every engine runs.

The engines sample each message every h and deliver it a whole number of
periods S later (docs/specification.md, the exact engine's update
`drakesync.exact`).  Per joint and robot, between two instants the
error state X_i = (x, ẋ, w) (w = Λ z1 + z2, as in linear_model.py) obeys

    ẋ = v,  v̇ = −(Kp + Kd Λ) x − (Kd + Λ) v − Kp w + (g − Kd)(b x + u_e) + u_c    (7)
    ẇ = (Λ + b) x + u_e                                                         (4), (6)

with the held inputs u_e (the delayed part of e2 (28)) and u_c (of the
coupling (29)); `paper`: b = g = 0; `local`: b_i = Σ_j β_ij, g_i = Σ_j K_ij + Λ_i
(the robot's own current signals).  One period is X_{k+1} = Φ_i X_k + Γ_i u_k
(one matrix exponential).  The message m_i(t_k) = [x_i(k), e2_i(t_k⁻)] with
e2_i(t_k⁻) = b_i x_i(k) + u_e,i(k − 1), so

    u_e,i(k) = Σ_j β_ij [x_i − x_j](k − S_ij)              (`local`: −Σ_j β_ij x_j(k − S_ij))
    u_c,i(k) = Σ_j K_ij [m_i − m_j](k − S_ij) + Λ_i m_i(k − S̄_i)   (`local`: −Σ_j K_ij m_j(k − S_ij))

(m the e2 part of the message; S̄_i robot i's longest incoming link).  In
z: u = H(z) x with Laurent polynomials H_e, H_c in z⁻¹ (N×N), and
x = G(z) u with G_i(z) = c (zI − Φ_i)⁻¹ Γ_i.  The lifted period-to-period map
(state X_k and the position history) has the characteristic polynomial
z^{N·D} det(zI − Φ) det(I − G H)(z), D the longest delay, so by the argument
principle on |z| = 1 its number of roots outside the unit circle is

    unstable = n_out(Φ) − wind(det(I − diag(g_e) H_e − diag(g_c) H_c)),

n_out(Φ) the open loops' eigenvalues outside.  `unstable_roots` counts
them by the winding number on an adaptive grid of the circle (refined where
the curve passes near 0: a root near the circle); no eigenvalues of a
(3N + N·D)-square matrix.  Where the loop splits into Laplacian modes (equal
robots, β = K, one delay: `linear_model.modal_systems`' condition, a
Jordan block included), the determinant is the product of one scalar per
mode, each counted alone.

`sampled_margin(network)`: the delays scale along the ray S_l = m_l·n
(m_l = S_l / gcd of the links' steps; n = 1, 2, ...: a uniform delay of n
periods where every link has one delay); the margin is the largest n such
that the loop is stable at every n' ≤ n (a scan, so no stability switch is
missed), reported in periods of the longest link and in seconds, with the
verdict at the scenario's own delays.  First `torus_radius` tests for
stability at every delay of the ray at once (no zero of the return
difference on the torus |z| = |w| = 1, w = z^−n); its companions have
(longest delay / ray unit) × N rows, so past TORUS_MAX_COST (720 rows for
twelve robots with delay multiples up to 60: an hour) it is not run, the
line logged saying so, and the scan alone decides.  Every evaluation on
the circle goes in batches of `spectral.CHUNK_BYTES`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections import defaultdict

import numpy as np
import scipy.linalg

from drakesync.analysis.spectral import theta_chunk
from drakesync.network import Network, laplacian
from drakesync.scenario import DelayModel

logger = logging.getLogger(__name__)

Poly = dict[int, np.ndarray]    # Laurent polynomial in z⁻¹: {power d: (N, N) coefficient of z^−d}

POINTS_PER_TURN = 8           # grid points per turn of the fastest term z^−d on the circle
MIN_POINTS = 2048             # the coarsest grid of the circle
MAX_POINTS = 4_000_000        # refinement stops here: undecided
CHORD = 0.5                   # a segment is resolved when |f(b) − f(a)| ≤ CHORD · min(|f(a)|, |f(b)|)
TORUS_POINT = 1000            # the ray point at which a power z^−d is read as α·n + β
TORUS_FLOPS = 1e8             # θ points × companion size³ of the delay-independent test
TORUS_MARGIN = 1e-3           # its radius must lie this far below 1 (the grid is not a proof)
TORUS_MAX_COST = 1e10         # θ points × companion size³ beyond which the torus test is not run (~1 min)
ZERO_TOL = 1e-12              # |det| below this (relative) on the circle: a root on it, undecided
SCAN_CAP_S = 10.0             # how far (s) the scan goes where no unstable delay is found
MODAL_TOL = 1e-9              # relative size of a Schur-basis entry below the diagonal that counts as 0


def robot_blocks(network: Network, *, joint: int, model: str) -> tuple[np.ndarray, np.ndarray]:
    """Φ (N, 3, 3) and Γ (N, 3, 2) of one period per robot: X_{k+1} = Φ X_k +
    Γ (u_e, u_c)_k on X = (x, ẋ, w) (module doc)."""
    N, h = network.n_robots, network.period
    kp, kd, lam = (g[:, joint] for g in (network.kp, network.kd, network.lam))
    if model == DelayModel.LOCAL:
        b = network.beta.sum(axis=1)
        g = network.K.sum(axis=1) + lam                                    # Σ_j K_ij + Λ_i (local 29)
    else:
        b = g = np.zeros(N)
    M = np.zeros((N, 5, 5))
    M[:, 0, 1] = 1.0
    M[:, 1, 0] = -kp - kd * lam + (g - kd) * b                             # (7)
    M[:, 1, 1] = -kd - lam
    M[:, 1, 2] = -kp
    M[:, 1, 3] = g - kd                                                    # u_e through e2
    M[:, 1, 4] = 1.0                                                       # u_c
    M[:, 2, 0] = lam + b                                                   # ẇ = Λ x + e2
    M[:, 2, 3] = 1.0
    E = scipy.linalg.expm(M * h)
    return E[:, :3, :3], E[:, :3, 3:]


def _mul(a: Poly, b: Poly) -> Poly:
    out: Poly = defaultdict(lambda: 0.0)
    for da, A in a.items():
        for db, B in b.items():
            out[da + db] = out[da + db] + A @ B
    return dict(out)


def _add(into: Poly, term: Poly) -> None:
    for d, A in term.items():
        into[d] = into[d] + A if d in into else A


def _unit(N: int, i: int, j: int) -> np.ndarray:
    E = np.zeros((N, N))
    E[i, j] = 1.0
    return E


def input_polys(network: Network, *, steps: dict[tuple[int, int], int], model: str,
                joint: int) -> tuple[Poly, Poly]:
    """H_e, H_c (module doc) at link delays `steps` (periods, keyed (sender,
    receiver)) for joint `joint`: u_e = H_e(z) x, u_c = H_c(z) x."""
    N = network.n_robots
    paper = model != DelayModel.LOCAL
    He: Poly = {}
    for link in network.links:
        i, j, S = link.receiver, link.sender, steps[(link.sender, link.receiver)]
        beta = network.beta[i, j]
        _add(He, {S: beta * ((_unit(N, i, i) if paper else 0.0) - _unit(N, i, j))})      # (28)
    b = np.zeros(N) if paper else network.beta.sum(axis=1)
    message = {0: np.diag(b)} | {d + 1: A for d, A in He.items()}            # e2(t_k⁻) = b x + u_e(k − 1)
    Hc: Poly = {}
    for link in network.links:
        i, j, S = link.receiver, link.sender, steps[(link.sender, link.receiver)]
        K = network.K[i, j]
        _add(Hc, _mul({S: K * ((_unit(N, i, i) if paper else 0.0) - _unit(N, i, j))}, message))  # (29)
    if paper:
        for i in range(N):
            incoming = [steps[(link.sender, i)] for link in network.incoming(i)]
            if incoming:
                _add(Hc, _mul({max(incoming): network.lam[i, joint] * _unit(N, i, i)}, message))  # Λ_i e2_i
    return He, Hc


def _in_chunks(f, theta: np.ndarray, per_point: int) -> np.ndarray:
    """f(θ) (θ (M,) -> (M, ...)) in batches whose `per_point` complex values
    per point stay within the crossing search's CHUNK_BYTES (`spectral.theta_chunk`)."""
    step = theta_chunk(per_point)
    if len(theta) <= step:
        return f(theta)
    return np.concatenate([f(theta[a: a + step]) for a in range(0, len(theta), step)])


def _evaluate(poly: Poly, theta: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Σ_d A_d z^−d at z = e^{iθ} (θ (M,)); (M, *shape)."""
    if not poly:
        return np.zeros((len(theta), *shape), dtype=complex)
    powers = np.array(sorted(poly))
    coefs = np.array([np.broadcast_to(poly[d], shape) for d in powers], dtype=complex)
    return (np.exp(-1j * np.outer(theta, powers)) @ coefs.reshape(len(powers), -1)).reshape(-1, *shape)


@dataclasses.dataclass
class SampledLoop:
    """One joint's sampled loop at fixed link delays: the robots' period
    maps Φ (N, 3, 3), Γ (N, 3, 2) and the input polynomials (module doc);
    `modes`, where the loop splits, the per-mode scalar coefficients
    ({d: (N,)} for H_e and H_c in the Schur basis of the Laplacian)."""

    phi: np.ndarray
    gamma: np.ndarray
    He: Poly
    Hc: Poly
    modes: tuple[dict, dict] | None

    @property
    def n_robots(self) -> int:
        return self.phi.shape[0]

    @property
    def is_real(self) -> bool:
        """Real coefficients: the curve on the lower half circle mirrors the upper."""
        polys = [self.He, self.Hc] if self.modes is None else list(self.modes)
        return not any(np.iscomplexobj(A) and np.any(np.imag(A) != 0) for p in polys for A in p.values())

    @property
    def longest(self) -> int:
        return max([*self.He, *self.Hc, 0])

    def open_unstable(self) -> np.ndarray:
        """(N,): eigenvalues of each Φ_i on or outside the unit circle."""
        return np.sum(np.abs(np.linalg.eigvals(self.phi)) >= 1.0 - 1e-12, axis=1)

    def transfer(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """g_e, g_c (M, N): x_i's response to u_e,i and u_c,i at z (M,), by
        partial fractions over Φ_i's eigenvalues (a solve per point where Φ_i
        is too close to defective)."""
        lam, V = np.linalg.eig(self.phi)                                            # (N, 3), (N, 3, 3)
        if np.max(np.linalg.cond(V)) > 1e6:
            eye = np.eye(3)
            resolvent = z[:, None, None, None] * eye - self.phi[None]
            X = np.linalg.solve(resolvent, np.broadcast_to(self.gamma, resolvent.shape[:2] + (3, 2)))
            return X[..., 0, 0], X[..., 0, 1]
        residues = V[:, 0, :, None] * np.linalg.solve(V, self.gamma)               # (N, 3, 2): c V_k (V⁻¹Γ)_k
        poles = 1.0 / (z[:, None, None] - lam[None])                               # (M, N, 3)
        g = np.einsum("mnk,nkc->mnc", poles, residues)
        return g[..., 0], g[..., 1]

    def return_difference(self, theta: np.ndarray) -> np.ndarray:
        """det(I − diag(g_e) H_e − diag(g_c) H_c) at z = e^{iθ}: (M,), or
        (M, N) per mode where the loop splits; θ in batches (`_in_chunks`)."""
        N, powers = self.n_robots, len(self.He) + len(self.Hc)
        per_point = powers + (N if self.modes is not None else 4 * N * N)
        return _in_chunks(self._return_difference, theta, per_point)

    def _return_difference(self, theta: np.ndarray) -> np.ndarray:
        z = np.exp(1j * theta)
        ge, gc = self.transfer(z)
        N = self.n_robots
        if self.modes is not None:
            count = len(next(iter(self.modes[1].values())))
            he, hc = (_evaluate(p, theta, (count,)) for p in self.modes)
            return 1.0 - ge * he - gc * hc
        M = ge[:, :, None] * _evaluate(self.He, theta, (N, N)) + gc[:, :, None] * _evaluate(
            self.Hc, theta, (N, N))
        return np.linalg.det(np.eye(N) - M)[:, None]


def _split(phi: np.ndarray, gamma: np.ndarray, He: Poly, Hc: Poly, kc: np.ndarray) -> tuple | None:
    """The per-mode diagonal coefficients of H_e, H_c in the Schur basis of
    Kc, where every robot's period map is the same and every coefficient is
    upper triangular there (a polynomial in Kc: equal gains, β = K, one
    delay); None where the loop does not split."""
    if not (np.allclose(phi, phi[:1], rtol=0, atol=1e-14) and np.allclose(gamma, gamma[:1], rtol=0,
                                                                            atol=1e-14)):
        return None
    _, U = scipy.linalg.schur(np.asarray(kc, dtype=complex), output="complex")
    modes = []
    for poly in (He, Hc):
        diagonal = {}
        for d, A in poly.items():
            T = U.conj().T @ A @ U
            if np.abs(np.tril(T, -1)).max(initial=0.0) > MODAL_TOL * (1.0 + np.abs(A).max()):
                return None
            diagonal[d] = np.diagonal(T).copy()
        modes.append(diagonal)
    return tuple(modes)


def sampled_loop(network: Network, *, joint: int, model: str | None = None,
                 steps: dict[tuple[int, int], int] | None = None) -> SampledLoop:
    """The sampled loop of joint `joint` at link delays `steps` (periods,
    keyed (sender, receiver); default the network's own)."""
    model = model or network.model
    steps = steps or {(link.sender, link.receiver): link.steps for link in network.links}
    phi, gamma = robot_blocks(network, joint=joint, model=model)
    He, Hc = input_polys(network, steps=steps, model=model, joint=joint)
    modes = (_split(phi, gamma, He, Hc, laplacian(network.K)) if np.array_equal(network.K, network.beta)
             else None)
    if modes is not None:
        phi, gamma = phi[:1], gamma[:1]
    return SampledLoop(phi=phi, gamma=gamma, He=He, Hc=Hc, modes=modes)


def _winding(f, points: int, *, real: bool) -> np.ndarray | None:
    """Winding numbers about 0 of the closed curves θ ↦ f(θ) (θ ∈ [0, 2π];
    f: (M,) -> (M, c)), on a grid refined where a segment is not resolved
    (`CHORD`); None where a curve passes through 0 to rounding or the grid
    grows past MAX_POINTS.  `real`: f(−θ) = conj f(θ), so [0, π] is walked
    and its angle doubled."""
    theta = np.linspace(0.0, np.pi if real else 2.0 * np.pi, points + 1)
    values = f(theta)
    scale = np.max(np.abs(values), axis=0)
    while True:
        if np.any(np.abs(values) <= ZERO_TOL * scale):
            return None
        a, b = values[:-1], values[1:]
        open_ = np.any(np.abs(b - a) > CHORD * np.minimum(np.abs(a), np.abs(b)), axis=1)
        if not open_.any():
            turns = np.sum(np.angle(b / a), axis=0) / (np.pi if real else 2.0 * np.pi)
            return np.rint(turns).astype(int)
        if len(theta) + open_.sum() > MAX_POINTS or np.min(np.diff(theta)[open_]) < 1e-14:
            return None
        mid = 0.5 * (theta[:-1][open_] + theta[1:][open_])
        order = np.argsort(np.concatenate([theta, mid]), kind="stable")
        theta = np.concatenate([theta, mid])[order]
        values = np.concatenate([values, f(mid)])[order]


def unstable_roots(loop: SampledLoop) -> int | None:
    """The lifted map's characteristic roots on or outside the unit circle
    (module doc); None where undecided (a root on the circle to rounding)."""
    terms = max(1, loop.longest) * (1 if loop.modes is not None else loop.n_robots)
    wind = _winding(loop.return_difference, max(MIN_POINTS, POINTS_PER_TURN * terms) // 2,
                    real=loop.is_real)
    if wind is None:
        return None
    opens = loop.open_unstable()
    if loop.modes is not None:
        return int(np.sum(opens[0] - wind))
    return int(np.sum(opens) - wind[0])


def ray(network: Network) -> tuple[dict[tuple[int, int], int], int]:
    """Each link's delay as a multiple m_l of the ray's unit (the gcd of the
    links' steps; 1 where all are 0) and the scenario's own point n on the
    ray (that gcd; 0 where every link has no delay)."""
    steps = {(link.sender, link.receiver): link.steps for link in network.links}
    unit = math.gcd(*steps.values()) if steps else 0
    if unit == 0:
        return {key: 1 for key in steps}, 0
    return {key: s // unit for key, s in steps.items()}, unit


def distinct_gain_joints(network: Network) -> list[int]:
    """One joint per distinct set of gains (the loops of equal gains are equal)."""
    seen, joints = set(), []
    for k in range(network.n_joints):
        key = tuple(np.concatenate([g[:, k] for g in (network.kp, network.kd, network.lam)]))
        if key not in seen:
            seen.add(key)
            joints.append(k)
    return joints


def unstable_at(network: Network, n: int, *, model: str | None = None) -> int | None:
    """Roots outside the unit circle of the sampled loop at the point n of
    the `ray` (every link m_l·n periods), summed over the distinct joints;
    None where some joint is undecided."""
    mults, _ = ray(network)
    counts = [unstable_roots(sampled_loop(network, joint=k, model=model,
                                          steps={key: m * n for key, m in mults.items()}))
              for k in distinct_gain_joints(network)]
    return None if any(c is None for c in counts) else int(sum(counts))


def _w_coefficients(loop: SampledLoop, theta: np.ndarray) -> list[np.ndarray]:
    """C_α(θ), α = 0, 1, ...: det(Σ_α C_α w^α) is det(I − G H) at z = e^{iθ}
    with every power z^−(α·n + β) of the ray written z^−β w^α (w = z^−n);
    `loop` at the ray point TORUS_POINT, where α = round(d / TORUS_POINT).
    Each (M, K, K): K = N, or one scalar per mode ((M, modes, 1, 1))."""
    ge, gc = loop.transfer(np.exp(1j * theta))
    modal = loop.modes is not None
    coefs: dict[int, np.ndarray] = {}
    for poly, g in zip(loop.modes if modal else (loop.He, loop.Hc), (ge, gc)):
        for d, A in poly.items():
            alpha = int(round(d / TORUS_POINT))
            shift = np.exp(-1j * theta * (d - alpha * TORUS_POINT))
            term = ((g * A * shift[:, None])[..., None, None] if modal
                    else g[:, :, None] * A * shift[:, None, None])
            coefs[alpha] = coefs.get(alpha, 0.0) - term
    shape = next(iter(coefs.values())).shape
    coefs[0] = coefs.get(0, 0.0) + np.broadcast_to(np.eye(shape[-1]), shape)
    return [np.broadcast_to(coefs.get(a, 0.0), shape) for a in range(max(coefs) + 1)]


def _root_radius(C: list[np.ndarray]) -> np.ndarray:
    """max |μ| over the roots μ = 1/w of det(Σ_α C_α w^α) at each θ (block
    companion in μ); 0 where there is no delayed term."""
    K, top = C[0].shape[-1], len(C) - 1
    if top == 0:
        return np.zeros(C[0].shape[0])
    companion = np.zeros(C[0].shape[:-2] + (top * K, top * K), dtype=complex)
    for a in range(1, top + 1):
        companion[..., :K, (a - 1) * K: a * K] = -np.linalg.solve(C[0], C[a])
    for a in range(1, top):
        companion[..., a * K: (a + 1) * K, (a - 1) * K: a * K] = np.eye(K)
    radius = np.max(np.abs(np.linalg.eigvals(companion)), axis=-1)
    return radius.reshape(len(radius), -1).max(axis=1)


def _torus_size(loop: SampledLoop) -> int:
    """The side of `_root_radius`'s companion at the ray point TORUS_POINT."""
    return max(1, round(loop.longest / TORUS_POINT)) * (1 if loop.modes is not None else loop.n_robots)


def _torus_grid(loop: SampledLoop) -> np.ndarray:
    """θ for `torus_radius`: uniform, as fine as the companion's size
    allows (TORUS_FLOPS), geometric towards z = 1; [0, π] for a real loop
    (the roots at −θ are the conjugates of those at θ), else [0, 2π]."""
    count = int(np.clip(TORUS_FLOPS / _torus_size(loop)**3, 1_001, 20_001))
    near = np.geomspace(1e-7, 1e-2, 201)
    if loop.is_real:
        return np.unique(np.concatenate([np.linspace(0.0, np.pi, count), near]))
    return np.unique(np.concatenate([np.linspace(0.0, 2 * np.pi, 2 * count), near, 2 * np.pi - near]))


def _torus_copies(loop: SampledLoop) -> int:
    """Companions per θ point: one, or one per mode where the loop splits."""
    return 1 if loop.modes is None else len(next(iter(loop.modes[1].values())))


def _loop_torus_radius(loop: SampledLoop) -> float:
    """`torus_radius` of one joint's loop at the ray point TORUS_POINT, θ
    in batches (`_in_chunks`; the companion is size² per point)."""
    per_point = 4 * _torus_copies(loop) * _torus_size(loop) ** 2   # the companions, coefficients, eigvals
    radius = _in_chunks(lambda theta: _root_radius(_w_coefficients(loop, theta)), _torus_grid(loop),
                        per_point)
    return float(np.max(radius))


def torus_cost(loop: SampledLoop) -> float:
    """θ points × companions × size³ of `torus_radius` on `loop` (its flops
    up to a constant: 1e9 takes about 8 s on one core)."""
    return len(_torus_grid(loop)) * _torus_copies(loop) * float(_torus_size(loop)) ** 3


def torus_radius(network: Network, *, model: str | None = None) -> float | None:
    """A delay-independent test: the largest |1/w| over the roots w of
    det(Σ_α C_α(θ) w^α) (`_w_coefficients`), over θ and the distinct joints
    (inf where some Φ_i is not stable).  Below 1 the return difference
    F(θ, w) has no zero on the torus |z| = |w| = 1, so along the curve
    w = z^−n its winding number is wind(F(·, 1)) + n·0 (F's winding in w is
    0: every root lies outside): the loop at every point n of the `ray`
    has the root count of the point n = 0.  On a grid of θ (`_torus_grid`):
    evidence, not a proof, hence TORUS_MARGIN.  None (logged) where its
    cost (`torus_cost`) is over TORUS_MAX_COST: the eigenvalues of a
    companion of (longest delay / shortest) × N rows at a thousand θ."""
    mults, _ = ray(network)
    steps = {key: TORUS_POINT * m for key, m in mults.items()}
    loops = [sampled_loop(network, joint=k, model=model, steps=steps) for k in distinct_gain_joints(network)]
    if any(loop.open_unstable().any() for loop in loops):
        return math.inf
    cost = sum(torus_cost(loop) for loop in loops)
    if cost > TORUS_MAX_COST:
        logger.info(f"sampled loop: the delay-independent torus test is not run: companions of"
                    f" {max(_torus_size(loop) for loop in loops)} rows at {len(_torus_grid(loops[0]))} θ"
                    f" points ({cost:.1e} flops, limit {TORUS_MAX_COST:.0e}); the delays are scanned")
        return None
    return max(_loop_torus_radius(loop) for loop in loops)


@dataclasses.dataclass
class SampledMargin:
    """The sampled loop's margin along the `ray` (delays in periods of the
    longest link; seconds = periods·h): stable at every point up to
    `periods` (`tau` s), unstable at `unstable_periods`; both None with
    `stable_for_every_delay` (`torus_radius` below 1 − TORUS_MARGIN and the
    point n = 0 stable);
    `unstable_periods` None and `periods` = `scanned_periods` where the scan
    found no unstable delay up to its end.  `stable_at_scenario_delay` and
    `unstable_roots_at_scenario_delay` (the lifted map's roots outside the
    unit circle) at the scenario's own delays (None where undecided)."""

    periods: int | None
    tau: float | None
    unstable_periods: int | None
    scanned_periods: int
    stable_for_every_delay: bool
    torus_radius: float | None
    period: float
    stable_at_scenario_delay: bool | None
    unstable_roots_at_scenario_delay: int | None

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def _first_unstable(network: Network, last: int, *, model: str | None) -> tuple[int | None, int | None]:
    """The first point n ≤ last of the `ray` where the loop is not stable
    (unstable or undecided: never called stable) and its root count."""
    for n in range(1, last + 1):
        count = unstable_at(network, n, model=model)
        if count != 0:
            return n, count
    return None, None


def sampled_margin(network: Network, *, model: str | None = None,
                   guess: float | None = None) -> SampledMargin:
    """The largest whole number of periods (the longest link's) at which
    the sampled loop is stable for that delay and every shorter one on the
    `ray` (module doc): the delay-independent `torus_radius` test, else a
    scan n = 1, 2, ... up to the first point that is not stable, at most
    SCAN_CAP_S (or 2·`guess` s, e.g. the continuous margin, if larger).
    A network wired directly (no delay, nothing scheduled) runs no
    sampled loop: `Network.direct`, which the caller checks."""
    mults, own = ray(network)
    longest, h = max(mults.values(), default=1), network.period
    radius = torus_radius(network, model=model)
    if radius is not None and radius < 1.0 - TORUS_MARGIN and unstable_at(network, 0, model=model) == 0:
        return SampledMargin(None, None, None, 0, True, radius, h, True, 0)
    last = max(1, int(math.ceil(max(SCAN_CAP_S, 2.0 * (guess or 0.0)) / (longest * h))))
    first, count = _first_unstable(network, last, model=model)
    stable_n = (first or last + 1) - 1
    if 1 <= own < (first or last + 1):
        own_count = 0
    else:                                   # n = 0 (no delay, sampled), at the first unstable or beyond
        own_count = count if own == first else unstable_at(network, own, model=model)
    return SampledMargin(
        periods=stable_n * longest, tau=stable_n * longest * h,
        unstable_periods=None if first is None else first * longest, scanned_periods=last * longest,
        stable_for_every_delay=False, torus_radius=radius, period=h,
        stable_at_scenario_delay=None if own_count is None else own_count == 0,
        unstable_roots_at_scenario_delay=own_count)
