"""Arrival schedules of many seeds in one call: `draw_held(plan, seeds)`,
the (B, n_periods, L) held send periods of every seed, each equal to
`drakesync.schedule.make_schedule`'s for that seed (docs/specification.md:
lost and late messages).

The draw is `drakesync.schedule`'s, compiled with Numba: link j -> i reads
Philox4x64-10 with key [seed, 2^32 j + i] and counter [0, 0, 0, stream]
exactly as `numpy.random.Generator(numpy.random.Philox(...)).random`
(`drakesync/native/schedule.c` describes NumPy's buffer and counter
order; this is the same algorithm).  Streams a draw does not need (the
chain without Gilbert–Elliott, the jitter without jitter) are skipped: the
counters make every stream independent of the others.
"""

from __future__ import annotations

import dataclasses

import numba
import numpy as np

from drakesync.plan import Plan
from drakesync.scenario import LossModel, jitter_probabilities, loss_matrix
from drakesync.schedule import INITIAL, JITTER_STREAM, LOSS_STREAM, STATE_STREAM

_M0, _M1 = np.uint64(0xD2E7470EE14C6C93), np.uint64(0xCA5A826395121157)    # round multipliers
_W0, _W1 = np.uint64(0x9E3779B97F4A7C15), np.uint64(0xBB67AE8584CAA73B)    # key increments
_LOW, _32, _11 = np.uint64(0xFFFFFFFF), np.uint64(32), np.uint64(11)
_ONE, _ZERO = np.uint64(1), np.uint64(0)
_ROUNDS = 10
_TO_DOUBLE = 1.0 / 9007199254740992.0           # 2^-53


@numba.njit(cache=True, inline="always")
def _mulhilo(a, b):
    """(hi, lo) of the 128-bit product a · b of two uint64."""
    a0, a1, b0, b1 = a & _LOW, a >> _32, b & _LOW, b >> _32
    p00, p01, p10, p11 = a0 * b0, a0 * b1, a1 * b0, a1 * b1
    mid = (p00 >> _32) + (p01 & _LOW) + (p10 & _LOW)
    return p11 + (p01 >> _32) + (p10 >> _32) + (mid >> _32), (mid << _32) | (p00 & _LOW)


@numba.njit(cache=True)
def _uniforms(seed, sender, receiver, stream, out):
    """out (M,) ← the uniform doubles of link sender -> receiver's `stream`,
    one per message in send order (`drakesync.schedule.uniforms`)."""
    key0 = seed
    key1 = (np.uint64(sender) << _32) + np.uint64(receiver)
    counter = np.zeros(4, dtype=np.uint64)
    counter[3] = np.uint64(stream)
    for m in range(0, out.shape[0], 4):
        for w in range(4):                  # NumPy adds 1 first, carrying upwards
            counter[w] += _ONE
            if counter[w] != _ZERO:
                break
        c0, c1, c2, c3 = counter[0], counter[1], counter[2], counter[3]
        k0, k1 = key0, key1
        for r in range(_ROUNDS):
            if r:
                k0 += _W0
                k1 += _W1
            hi0, lo0 = _mulhilo(_M0, c0)
            hi1, lo1 = _mulhilo(_M1, c2)
            c0, c1, c2, c3 = hi1 ^ c1 ^ k0, lo1, hi0 ^ c3 ^ k1, lo0
        block = (c0, c1, c2, c3)
        for w in range(min(4, out.shape[0] - m)):
            out[m + w] = np.float64(block[w] >> _11) * _TO_DOUBLE


@numba.njit(cache=True)
def _lost(seed, sender, receiver, p_loss, chain, u, v):
    """u ← the loss draws; u[m] < 0 marks message m lost (Bernoulli
    p_loss, or the Gilbert–Elliott `chain` (good_to_bad, bad_to_good,
    loss_good, loss_bad) when it has four entries; v scratch)."""
    if chain.shape[0] == 0 and p_loss <= 0.0:
        u[:] = 1.0                      # never lost: u < 0 for no u in [0, 1), the stream not drawn
        return
    _uniforms(seed, sender, receiver, LOSS_STREAM, u)
    if chain.shape[0] == 0:
        for m in range(u.shape[0]):
            if u[m] < p_loss:
                u[m] = -1.0
        return
    _uniforms(seed, sender, receiver, STATE_STREAM, v)
    bad = False
    for m in range(u.shape[0]):
        if m == 0:
            bad = v[0] < chain[0] / (chain[0] + chain[1])
        else:
            bad = v[m] >= chain[1] if bad else v[m] < chain[0]
        if u[m] < (chain[3] if bad else chain[2]):
            u[m] = -1.0


@numba.njit(cache=True, inline="always")
def _jitter_periods(cumulative, u):
    """The count of `cumulative` (non-decreasing) entries ≤ u, at most
    len − 1 (numpy.searchsorted(cumulative, u, side="right") clipped)."""
    lo, hi = 0, cumulative.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if cumulative[mid] <= u:
            lo = mid + 1
        else:
            hi = mid
    return min(lo, cumulative.shape[0] - 1)


@numba.njit(cache=True)
def _draw_link(seed, sender, receiver, steps, p_loss, chain, cumulative, u, v, held):
    """held (n_periods,) ← one scheduled link's held send periods
    (`drakesync.schedule.draw_link`); u, v (n_periods,) scratch."""
    n_periods = held.shape[0]
    _lost(seed, sender, receiver, p_loss, chain, u, v)
    jitter = cumulative.shape[0] > 1
    if jitter:
        _uniforms(seed, sender, receiver, JITTER_STREAM, v)
    held[:] = INITIAL
    for m in range(n_periods):
        arrival = m + steps
        if jitter:
            arrival += _jitter_periods(cumulative, v[m])
        if u[m] >= 0.0 and arrival < n_periods:
            held[arrival] = m           # messages arrive in send order: the last is the newest
    newest = INITIAL
    for k in range(n_periods):
        newest = max(newest, held[k])
        held[k] = newest


@numba.njit(cache=True, nogil=True)
def _draw_all(seeds, sender, receiver, steps, scheduled, p_loss, chain, cumulative, held):
    """held (B, n_periods, L) ← every seed's schedule."""
    n_periods = held.shape[1]
    u, v, column = np.empty(n_periods), np.empty(n_periods), np.empty(n_periods, dtype=np.int64)
    for b in range(seeds.shape[0]):
        for link in range(sender.shape[0]):
            if scheduled[link]:
                _draw_link(seeds[b], sender[link], receiver[link], steps[link], p_loss[link], chain,
                           cumulative, u, v, column)
                held[b, :, link] = column
            else:
                for k in range(n_periods):
                    held[b, k, link] = max(k - steps[link], INITIAL)


@dataclasses.dataclass(frozen=True)
class DrawSpec:
    """What the draw of a plan's schedules reads: the link table's arrays,
    each link's Bernoulli loss probability p_loss (L,), the chain (4,)
    (good_to_bad, bad_to_good, loss_good, loss_bad; (0,) without
    Gilbert–Elliott) and the cumulative jitter probabilities (J + 1,)."""

    p_loss: np.ndarray
    chain: np.ndarray
    cumulative: np.ndarray

    @classmethod
    def of(cls, plan: Plan) -> DrawSpec:
        comm, table = plan.scenario.communication, plan.network.table
        chain = np.zeros(0)
        if comm.loss_model == LossModel.GILBERT_ELLIOTT:
            ge = comm.gilbert_elliott
            chain = np.array([ge.good_to_bad, ge.bad_to_good, ge.loss_good, ge.loss_bad], dtype=float)
        return cls(p_loss=loss_matrix(comm, plan.network.n_robots)[table.sender, table.receiver],
                   chain=chain, cumulative=np.cumsum(jitter_probabilities(comm)))


def draw_held(plan: Plan, seeds: np.ndarray) -> np.ndarray:
    """(B, n_periods, L) int64: the held send periods of the plan's drawn
    schedule for each of `seeds` (B,) (a plan whose schedule is drawn, not
    replayed)."""
    table, spec = plan.network.table, DrawSpec.of(plan)
    held = np.empty((len(seeds), plan.grid.n_periods, len(table.sender)), dtype=np.int64)
    _draw_all(np.asarray(seeds, dtype=np.uint64), table.sender, table.receiver, table.steps,
              table.scheduled, spec.p_loss, spec.chain, spec.cumulative, held)
    return held


def extra_periods(held: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """(B,) int64: per schedule of held (B, n_periods, L), the largest
    number of periods beyond its own delay `steps` (L,) by which any link's
    held message is late (`drakesync.analysis.varying.schedule_extra_periods`
    of each seed's scenario; the initial message counts as sent at t_{−1})."""
    periods = np.arange(held.shape[1], dtype=np.int64)[None, :, None]
    late = periods - held - np.asarray(steps, dtype=np.int64)[None, None, :]
    return np.max(late, axis=(1, 2), initial=0)
