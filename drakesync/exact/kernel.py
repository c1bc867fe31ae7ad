"""The exact engine's update loop over the sampled network, compiled with
Numba (cached on disk; the entry points release the GIL, so that a sweep
worker's event loop answers while a batch runs): one exact period update per (robot, joint) block,
inputs read from per-sender message histories: at the send time k − S of a
fixed link, or at the one an arrival schedule says (`held`, the switched
inputs of lost and late messages, `drakesync.schedule`)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def _sent(k, link, steps, held):
    """The send period of the message link `link` holds on (t_k, t_{k+1}]:
    k − S, or the schedule's (held has rows when scheduled); −1 (the
    initial message) before t = 0."""
    if held.shape[0] == 0:
        return k - steps[link]
    return held[k, link] if k >= 0 else -1


@numba.njit(cache=True)
def _sampled_inputs(k, ptr, sender, steps, held, beta, weight, max_steps, lam, local,
                    bsum_offset, q_hist, e2_hist, u):
    """The held inputs u (N, n, 2) = (u_e, u_c) of period (t_k, t_{k+1}]
    from the message history (slot m mod depth holds the message of t_m).
    With a schedule the Λ_i e2_i term (29) reads the oldest held send time
    of robot i's links (else k − S̄_i)."""
    depth = q_hist.shape[0]
    N, n = lam.shape
    for i in range(N):
        oldest = k - max_steps[i]
        for j in range(n):
            u[i, j, 0] = bsum_offset[i, j]
            u[i, j, 1] = 0.0
        for link in range(ptr[i], ptr[i + 1]):
            src = sender[link]
            sent = _sent(k, link, steps, held)
            if held.shape[0] > 0 and (link == ptr[i] or sent < oldest):
                oldest = sent
            slot = sent % depth
            for j in range(n):
                if local:
                    u[i, j, 0] -= beta[link] * q_hist[slot, src, j]           # local (28)
                    u[i, j, 1] -= weight[link] * e2_hist[slot, src, j]        # local (29)
                else:
                    u[i, j, 0] += beta[link] * (q_hist[slot, i, j] - q_hist[slot, src, j])  # (28)
                    u[i, j, 1] += weight[link] * (e2_hist[slot, i, j] - e2_hist[slot, src, j])  # (29)
        if not local:
            slot = oldest % depth
            for j in range(n):
                u[i, j, 1] += lam[i, j] * e2_hist[slot, i, j]                 # Λ_i e2_i(t − τ̄_i) (29)


@numba.njit(cache=True)
def _log_sample(out, q, e2, s, y, u, acc, amp, omega):
    """One joint's logged q, q̇, e2, q̈ into out (4,): q̈ = q̈_d + ẍ from the
    row `acc` (8,) over the error state s (4,), y (2,) and the inputs u (2,)."""
    out[0] = q
    out[1] = s[1] + amp * omega * y[1]
    out[2] = e2
    qdd = -amp * omega * omega * y[0]
    for c in range(4):
        qdd += acc[c] * s[c]
    for c in range(2):
        qdd += acc[4 + c] * y[c] + acc[6 + c] * u[c]
    out[3] = qdd


@numba.njit(cache=True, nogil=True)
def run_sampled(phi, phi_y, gamma, acc, e2_coef, ptr, sender, steps, held, beta, weight,
                 max_steps, lam, local, bsum_offset, traj, oscillator, n_steps, log_every,
                 s, q_hist, e2_hist, logs, divergence, u, k_start, k_stop, logged):
    """Runs periods k_start ≤ k < k_stop of a run of n_steps periods from
    t = 0 (k_stop ≤ n_steps + 1; the whole run is 0, n_steps + 1): at each
    period the messages of t_k are sampled and logged, then the network
    advances to t_{k+1} (but after the last).  A run in several calls (a
    signal is handled between two) is the same run.

    held (n_periods ≥ n_steps, n_links) the schedule's held send periods, or
    (0, n_links) for fixed links; s (N, n, 4) the error state, updated in place; q_hist, e2_hist
    (depth, N, n) the message ring, filled with the initial messages; traj
    (4, n) offset, amplitude, ω, φ; logs (4, T, N, n) receives q, q̇, e2, q̈ at
    every log_every-th instant; oscillator (k_stop − k_start, n, 2) the
    trajectory's y = (sin, cos)(ω t_k + φ) of this call's periods; u (N, n, 2) the held inputs,
    kept between calls; `logged` the samples logged before this call.
    Returns (samples logged, step at which a joint passed `divergence` or
    −1).
    """
    s_next = np.empty(4)
    if k_start == 0:
        # Before t = 0 every delay line outputs the initial message.
        _sampled_inputs(-1, ptr, sender, steps, held, beta, weight, max_steps, lam, local,
                        bsum_offset, q_hist, e2_hist, u)
    for k in range(k_start, k_stop):
        y = oscillator[k - k_start]
        log = k % log_every == 0
        diverged = _sample(k, s, y, u, traj, e2_coef, acc, q_hist, e2_hist,
                           logs, logged if log else -1, divergence)
        if log:
            logged += 1
        if diverged:
            return logged, k
        if k == n_steps:
            break
        _sampled_inputs(k, ptr, sender, steps, held, beta, weight, max_steps, lam, local,
                        bsum_offset, q_hist, e2_hist, u)
        _advance(phi, phi_y, gamma, s, y, u, s_next)
    return logged, -1


@numba.njit(cache=True, inline="always")
def _sample(k, s, y, u, traj, e2_coef, acc, q_hist, e2_hist, logs, row, divergence):
    """Period k's messages m_i = [q_i(t_k), e2_i(t_k⁻)] into slot k mod
    depth of the ring, and the logged sample into logs[:, row] (row −1:
    not logged); True where a joint passed `divergence`."""
    slot = k % q_hist.shape[0]
    N, n = s.shape[0], s.shape[1]
    diverged = False
    for i in range(N):
        for j in range(n):
            amp, omega = traj[1, j], traj[2, j]
            q = s[i, j, 0] + traj[0, j] + amp * y[j, 0]
            e2 = e2_coef[i, j, 0] * s[i, j, 0] + e2_coef[i, j, 1] * y[j, 0] + u[i, j, 0]
            q_hist[slot, i, j] = q
            e2_hist[slot, i, j] = e2
            if not abs(q) <= divergence:
                diverged = True
            if row >= 0:
                _log_sample(logs[:, row, i, j], q, e2, s[i, j], y[j], u[i, j], acc[i, j], amp, omega)
    return diverged


@numba.njit(cache=True, inline="always")
def _advance(phi, phi_y, gamma, s, y, u, s_next):
    """The exact period update s ← Φ s + Φ_y y + Γ u of every (robot, joint)
    block, in place."""
    N, n = s.shape[0], s.shape[1]
    for i in range(N):
        for j in range(n):
            for r in range(4):
                s_next[r] = (phi[i, j, r, 0] * s[i, j, 0] + phi[i, j, r, 1] * s[i, j, 1]
                             + phi[i, j, r, 2] * s[i, j, 2] + phi[i, j, r, 3] * s[i, j, 3]
                             + phi_y[i, j, r, 0] * y[j, 0] + phi_y[i, j, r, 1] * y[j, 1]
                             + gamma[i, j, r, 0] * u[i, j, 0] + gamma[i, j, r, 1] * u[i, j, 1])
            for r in range(4):
                s[i, j, r] = s_next[r]


def compile_kernel() -> None:
    """Compiles (or loads from Numba's cache) the kernel on a tiny network,
    so that compilation counts as build time, never as run time."""
    N, n = 1, 1
    z = np.zeros
    run_sampled(z((N, n, 4, 4)), z((N, n, 4, 2)), z((N, n, 4, 2)), z((N, n, 8)),
                 z((N, n, 2)), np.zeros(N + 1, np.int64), z(0, np.int64), z(0, np.int64),
                 z((0, 0), np.int64), z(0), z(0), z(N, np.int64), z((N, n)), False, z((N, n)), z((4, n)),
                 z((1, n, 2)), 0, 1, z((N, n, 4)), z((1, N, n)), z((1, N, n)),
                 z((4, 1, N, n)), 1e3, z((N, n, 2)), 0, 1, 0)
    run_seeds(z((N, n, 4, 4)), z((N, n, 4, 2)), z((N, n, 4, 2)), z((N, n, 8)),
              z((N, n, 2)), np.zeros(N + 1, np.int64), z(0, np.int64), z(0, np.int64),
              z((1, 1, 0), np.int64), z(0), z(0), z(N, np.int64), z((N, n)), False, z((N, n)), z((4, n)),
              z((1, n, 2)), 0, 1, z((N, n, 4)), z((N, 2 * n)), 1, z((1, n)), 1e3, z((1, 1)), z((1, 1)),
              z(1, np.int64), z(1, np.int64))


@numba.njit(cache=True, nogil=True)
def run_seeds(phi, phi_y, gamma, acc, e2_coef, ptr, sender, steps, held, beta, weight,
              max_steps, lam, local, bsum_offset, traj, oscillator, n_steps, log_every,
              s0, m0, depth, q_d, divergence, track, sync, n_logged, diverged):
    """`run_sampled` over a batch of B arrival schedules: the same network,
    matrices and initial state, one held (B, n_periods, n_links) schedule
    per run, each run the one `run_sampled` gives alone.

    s0 (N, n, 4) the initial error state; m0 (N, 2n) the initial messages;
    depth the message ring's slots (at least every run's `ring_depth`);
    q_d (T, n) the desired joints at the logged instants.  Fills, per run
    b: track[b], sync[b] (T,) rad the tracking and synchronisation errors
    of its logged samples (`drakesync.results.tracking_error`,
    `sync_error`; NaN where a joint is NaN), n_logged[b] its samples and
    diverged[b] the step at which it passed `divergence` (−1: never).
    """
    N, n = s0.shape[0], s0.shape[1]
    logs = np.empty((4, track.shape[1], N, n))
    s, u = np.empty((N, n, 4)), np.empty((N, n, 2))
    q_hist, e2_hist = np.empty((depth, N, n)), np.empty((depth, N, n))
    for b in range(held.shape[0]):
        s[:] = s0
        for slot in range(depth):
            for i in range(N):
                for j in range(n):
                    q_hist[slot, i, j] = m0[i, j]
                    e2_hist[slot, i, j] = m0[i, n + j]
        n_logged[b], diverged[b] = run_sampled(
            phi, phi_y, gamma, acc, e2_coef, ptr, sender, steps, held[b], beta, weight, max_steps,
            lam, local, bsum_offset, traj, oscillator, n_steps, log_every, s, q_hist, e2_hist, logs,
            divergence, u, 0, n_steps + 1, 0)
        _errors(logs[0], q_d, n_logged[b], track[b], sync[b])


@numba.njit(cache=True, inline="always")
def _errors(q, q_d, count, track, sync):
    """track, sync (T,) ← max |q_i − q_d| and max_j (max_i q − min_i q)
    over the first `count` samples of q (T, N, n) (NaN propagates, as
    NumPy's max)."""
    N, n = q.shape[1], q.shape[2]
    for t in range(count):
        worst_track, worst_sync = 0.0, 0.0
        for j in range(n):
            high, low = q[t, 0, j], q[t, 0, j]
            for i in range(N):
                x = q[t, i, j]
                e = abs(x - q_d[t, j])
                worst_track = e if (e > worst_track or e != e) else worst_track
                high = x if (x > high or x != x) else high
                low = x if (x < low or x != x) else low
            spread = high - low
            worst_sync = spread if (spread > worst_sync or spread != spread) else worst_sync
        track[t], sync[t] = worst_track, worst_sync
