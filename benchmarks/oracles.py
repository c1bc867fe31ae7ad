"""Two independent oracles of the sampled closed loop: fixed-step RK4 in
vectorised NumPy and the same loop compiled with Numba.

They integrate the controller's equations as docs/specification.md writes them, in the
robots' own coordinates (q, q̇, z1, z2), with q̈_i = v̇_des_i (7) (the
controller's model is the arm, so inverse dynamics cancels it), and sample
and hold the messages exactly as the Diagram does: the message sampled at
t_k is [q_j(t_k), e2_j(t_k⁻)], a link of S periods delivers the message of
t_{k−S} on (t_k, t_{k+1}], and every message before t = 0 is the initial
message.  They share no code with `drakesync.exact` (no matrix exponentials,
no error coordinates): only the scenario's numbers, through `Network`.

`prepare(scenario)` turns a scenario into arrays; `run_numpy(problem,
substeps=m)` and `run_numba(problem, substeps=m)` return (t, q) at the
logging instants, t (T,) s and q (T, N, n) rad, with m RK4 steps per
communication period.
"""

from __future__ import annotations

import dataclasses

import numba
import numpy as np
import scipy.sparse

from drakesync.network import Network
from drakesync.scenario import Scenario, is_multiple
from drakesync.trajectory import trajectory_parameters


@dataclasses.dataclass
class Problem:
    """The sampled closed loop as arrays (N robots, n joints, L links)."""

    h: float                 # communication period, s
    n_steps: int             # periods simulated
    log_every: int           # periods between logged samples
    local: bool              # `local` delay model (else `paper`)
    kp: np.ndarray           # (N, n)
    kd: np.ndarray           # (N, n)
    lam: np.ndarray          # (N, n) Λ
    receiver: np.ndarray     # (L,) int64
    sender: np.ndarray       # (L,) int64
    steps: np.ndarray        # (L,) int64, delay in periods
    beta: np.ndarray         # (L,) β_ij of each link (5)
    weight: np.ndarray       # (L,) K_ij of each link (7)
    own_max: np.ndarray      # (N,) int64, τ̄_i in periods (29)
    q0: np.ndarray           # (N, n) rad
    v0: np.ndarray           # (N, n) rad/s
    m0: np.ndarray           # (N, 2n) initial messages [q, e2]
    traj: np.ndarray         # (4, n): offset, amplitude, ω, φ

    @property
    def depth(self) -> int:
        """Messages kept per robot (longest delay + 1)."""
        return int(self.steps.max()) + 1

    @property
    def n_logs(self) -> int:
        return self.n_steps // self.log_every + 1


def prepare(scenario: Scenario) -> Problem:
    """The arrays of a scenario's sampled network (some link delayed)."""
    net = Network.from_scenario(scenario)
    if net.direct:
        raise ValueError("the oracles integrate the sampled network (some delay > 0)")
    sim = scenario.simulation
    if not is_multiple(sim.log_period, net.period):
        raise ValueError("the oracles log at whole communication periods")
    p = trajectory_parameters(scenario)
    links = net.links
    return Problem(
        h=net.period,
        n_steps=int(np.floor(sim.duration / net.period + 1e-9)),
        log_every=int(round(sim.log_period / net.period)),
        local=net.model == "local",
        kp=net.kp, kd=net.kd, lam=net.lam,
        receiver=np.array([l.receiver for l in links], dtype=np.int64),
        sender=np.array([l.sender for l in links], dtype=np.int64),
        steps=np.array([l.steps for l in links], dtype=np.int64),
        beta=np.array([net.beta[l.receiver, l.sender] for l in links]),
        weight=np.array([net.K[l.receiver, l.sender] for l in links]),
        own_max=np.array([net.own_history_steps(i)[-1] for i in range(net.n_robots)],
                         dtype=np.int64),
        q0=net.q0, v0=net.v0, m0=net.initial_messages(),
        traj=np.stack([p["offset"], p["amplitude"], p["frequency"], p["phase"]]),
    )


# --- NumPy ------------------------------------------------------------------


def run_numpy(problem: Problem, *, substeps: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Fixed-step RK4, vectorised over robots: (t (T,), q (T, N, n))."""
    p = problem
    N, n = p.q0.shape
    L, depth = len(p.receiver), p.depth
    # Sums a per-link quantity (L, n) into its receiver (N, n).
    to_receiver = scipy.sparse.csr_matrix(
        (np.ones(L), (p.receiver, np.arange(L))), shape=(N, L))
    beta_sum = (to_receiver @ p.beta)[:, None]
    gain_sum = (to_receiver @ p.weight)[:, None] + p.lam          # Σ_j K_ij + Λ_i
    offset, amp, omega, phase = p.traj
    q_hist = np.repeat(p.m0[None, :, :n], depth, axis=0)
    e2_hist = np.repeat(p.m0[None, :, n:], depth, axis=0)
    robots = np.arange(N)

    def held_inputs(k):
        """What the delay lines deliver on (t_k, t_{k+1}]: (e2, coupling)
        for `paper`, (Σ β q_j, Σ K e2_j) for `local`."""
        slot = (k - p.steps) % depth
        q_from, e2_from = q_hist[slot, p.sender], e2_hist[slot, p.sender]
        if p.local:
            return (to_receiver @ (p.beta[:, None] * q_from),
                    to_receiver @ (p.weight[:, None] * e2_from))
        q_own, e2_own = q_hist[slot, p.receiver], e2_hist[slot, p.receiver]
        e2 = to_receiver @ (p.beta[:, None] * (q_own - q_from))               # (28)
        coupling = (to_receiver @ (p.weight[:, None] * (e2_own - e2_from))
                    + p.lam * e2_hist[(k - p.own_max) % depth, robots])       # (29)
        return e2, coupling

    def e2_and_coupling(q, held):
        if p.local:
            e2 = beta_sum * q - held[0]                                       # local (28)
            return e2, gain_sum * e2 - held[1]                                # local (29)
        return held

    def derivative(t, x, held):
        q, v, z1, z2 = x
        angle = omega * t + phase
        q_d = offset + amp * np.sin(angle)
        qd_dot = amp * omega * np.cos(angle)
        qd_ddot = -amp * omega**2 * np.sin(angle)
        e2, coupling = e2_and_coupling(q, held)
        e = (q - q_d) + p.lam * z1 + z2                                       # (4), (6)
        e_dot = (v - qd_dot) + p.lam * (q - q_d) + e2
        vdot = (qd_ddot - p.kp * e - p.kd * e_dot - p.lam * (v - qd_dot)
                + coupling)                                                   # (7)
        return np.stack([v, vdot, q - q_d, e2])

    x = np.stack([p.q0, p.v0, np.zeros((N, n)), np.zeros((N, n))])
    logs = np.empty((p.n_logs, N, n))
    dt = p.h / substeps
    held = held_inputs(-1)
    for k in range(p.n_steps + 1):
        slot = k % depth
        q_hist[slot] = x[0]
        e2_hist[slot] = e2_and_coupling(x[0], held)[0]       # e2 in force just before t_k
        if k % p.log_every == 0:
            logs[k // p.log_every] = x[0]
        if k == p.n_steps:
            break
        held = held_inputs(k)
        for m in range(substeps):
            t = k * p.h + m * dt
            k1 = derivative(t, x, held)
            k2 = derivative(t + dt / 2, x + dt / 2 * k1, held)
            k3 = derivative(t + dt / 2, x + dt / 2 * k2, held)
            k4 = derivative(t + dt, x + dt * k3, held)
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.arange(p.n_logs) * p.log_every * p.h, logs


# --- Numba ------------------------------------------------------------------


def run_numba(problem: Problem, *, substeps: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The same RK4 loop compiled with Numba: (t (T,), q (T, N, n))."""
    p = problem
    order = np.argsort(p.receiver, kind="stable")
    ptr = np.searchsorted(p.receiver[order], np.arange(len(p.q0) + 1))
    logs = np.empty((p.n_logs,) + p.q0.shape)
    _rk4_loop(p.h, p.n_steps, p.log_every, substeps, p.local, p.kp, p.kd, p.lam, ptr,
              p.sender[order], p.steps[order], p.beta[order], p.weight[order], p.own_max,
              p.q0, p.v0, p.m0, p.traj, p.depth, logs)
    return np.arange(p.n_logs) * p.log_every * p.h, logs


def compile_numba() -> None:
    """Compiles (or loads from Numba's cache) the loop on a one-link toy."""
    z, one = np.zeros, np.ones
    _rk4_loop(0.01, 1, 1, 1, False, one((2, 1)), one((2, 1)), one((2, 1)),
              np.array([0, 1, 1]), z(1, np.int64), z(1, np.int64), one(1), one(1),
              z(2, np.int64), z((2, 1)), z((2, 1)), z((2, 2)), z((4, 1)), 1, z((2, 2, 1)))


@numba.njit(cache=True)
def _derivative(t, x, dx, held, local, kp, kd, lam, beta_sum, gain_sum, traj):
    """dx = f(t, x) for x (4, N, n) = (q, q̇, z1, z2); held (2, N, n)."""
    N, n = kp.shape
    for j in range(n):
        offset, amp, omega, phase = traj[0, j], traj[1, j], traj[2, j], traj[3, j]
        s, c = np.sin(omega * t + phase), np.cos(omega * t + phase)
        q_d, qd_dot, qd_ddot = offset + amp * s, amp * omega * c, -amp * omega * omega * s
        for i in range(N):
            q, v, z1, z2 = x[0, i, j], x[1, i, j], x[2, i, j], x[3, i, j]
            if local:
                e2 = beta_sum[i] * q - held[0, i, j]                                 # local (28)
                coupling = (gain_sum[i] + lam[i, j]) * e2 - held[1, i, j]            # local (29)
            else:
                e2, coupling = held[0, i, j], held[1, i, j]                          # (28)-(29)
            e = (q - q_d) + lam[i, j] * z1 + z2                                      # (4), (6)
            e_dot = (v - qd_dot) + lam[i, j] * (q - q_d) + e2
            dx[0, i, j] = v
            dx[1, i, j] = (qd_ddot - kp[i, j] * e - kd[i, j] * e_dot
                           - lam[i, j] * (v - qd_dot) + coupling)                    # (7)
            dx[2, i, j] = q - q_d
            dx[3, i, j] = e2


@numba.njit(cache=True)
def _held_inputs(k, local, lam, ptr, sender, steps, beta, weight, own_max,
                 q_hist, e2_hist, held):
    N, n = lam.shape
    depth = q_hist.shape[0]
    for i in range(N):
        for j in range(n):
            held[0, i, j] = 0.0
            held[1, i, j] = 0.0
        for link in range(ptr[i], ptr[i + 1]):
            src, slot = sender[link], (k - steps[link]) % depth
            for j in range(n):
                if local:
                    held[0, i, j] += beta[link] * q_hist[slot, src, j]
                    held[1, i, j] += weight[link] * e2_hist[slot, src, j]
                else:
                    held[0, i, j] += beta[link] * (q_hist[slot, i, j] - q_hist[slot, src, j])
                    held[1, i, j] += weight[link] * (e2_hist[slot, i, j] - e2_hist[slot, src, j])
        if not local:
            slot = (k - own_max[i]) % depth
            for j in range(n):
                held[1, i, j] += lam[i, j] * e2_hist[slot, i, j]


@numba.njit(cache=True)
def _rk4_loop(h, n_steps, log_every, substeps, local, kp, kd, lam, ptr, sender, steps,  # noqa: C901 (one Numba loop)
              beta, weight, own_max, q0, v0, m0, traj, depth, logs):
    N, n = kp.shape
    beta_sum = np.zeros(N)
    gain_sum = np.zeros(N)
    for i in range(N):
        for link in range(ptr[i], ptr[i + 1]):
            beta_sum[i] += beta[link]
            gain_sum[i] += weight[link]
    q_hist = np.empty((depth, N, n))
    e2_hist = np.empty((depth, N, n))
    for d in range(depth):
        q_hist[d] = m0[:, :n]
        e2_hist[d] = m0[:, n:]
    x = np.zeros((4, N, n))
    x[0] = q0
    x[1] = v0
    held = np.empty((2, N, n))
    stage = np.empty((4, 4, N, n))
    trial = np.empty((4, N, n))
    dt = h / substeps
    _held_inputs(-1, local, lam, ptr, sender, steps, beta, weight, own_max,
                 q_hist, e2_hist, held)
    for k in range(n_steps + 1):
        slot = k % depth
        for i in range(N):
            for j in range(n):
                q = x[0, i, j]
                q_hist[slot, i, j] = q
                e2_hist[slot, i, j] = (beta_sum[i] * q - held[0, i, j]) if local else held[0, i, j]
        if k % log_every == 0:
            logs[k // log_every] = x[0]
        if k == n_steps:
            break
        _held_inputs(k, local, lam, ptr, sender, steps, beta, weight, own_max,
                     q_hist, e2_hist, held)
        for m in range(substeps):
            t = k * h + m * dt
            for r in range(4):
                if r > 0:
                    _advanced(trial, x, dt if r == 3 else dt / 2, stage[r - 1])
                _derivative(t + (0.0, dt / 2, dt / 2, dt)[r], x if r == 0 else trial,
                            stage[r], held, local, kp, kd, lam, beta_sum, gain_sum, traj)
            for a in range(4):
                for i in range(N):
                    for j in range(n):
                        x[a, i, j] += dt / 6 * (stage[0, a, i, j] + 2 * stage[1, a, i, j]
                                                + 2 * stage[2, a, i, j] + stage[3, a, i, j])


@numba.njit(cache=True)
def _advanced(out, x, step, slope):
    """out = x + step · slope, elementwise over (4, N, n)."""
    for a in range(x.shape[0]):
        for i in range(x.shape[1]):
            for j in range(x.shape[2]):
                out[a, i, j] = x[a, i, j] + step * slope[a, i, j]
