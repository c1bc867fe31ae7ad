"""Arrival schedules of lost and late messages: which send time each
receiver holds at each communication period (docs/specification.md: lost and late
messages).

`Schedule.held` is a plain (n_periods, n_links) integer array over
`Network.links` (sorted by receiver, then sender): `held[k, l]` is the
period m whose message m_j(t_m) the receiver of link l holds throughout
(t_k, t_{k+1}]; INITIAL (−1) stands for the initial message that every robot
sent before t = 0.  A fixed link of S periods holds k − S (INITIAL while
k < S).  A scheduled link holds the newest message by send time among those
that have arrived: message m, unless lost, arrives at period m + S + d_m
(d_m its jitter), older messages arriving later are dropped, and a loss
keeps the newest one held.  Every engine reads this one array.

The draws are counter-based, so that every engine, the FMUs and a rerun see
the same realisation, whatever the order links are drawn in: link j -> i
(0-based) draws from `numpy.random.Philox(key=[seed, 2**32·j + i])`, one
stream per use (the Philox counter's highest word: LOSS_STREAM,
JITTER_STREAM, STATE_STREAM), one uniform double per message and use, in
send order.  A longer run's schedule starts with a shorter one's.

`schedule.npz` (`Schedule.save`, `load_schedule`) holds `held`, the links'
`sender`, `receiver` and `steps` (0-based robots, periods) and `period`
(s); `communication.schedule` replays such a file.
"""

from __future__ import annotations

import dataclasses
import zipfile
import zlib
from pathlib import Path
from typing import BinaryIO, NoReturn

import numpy as np

from drakesync import timegrid
from drakesync.errors import ScenarioError
from drakesync.network import Link, Network
from drakesync.scenario import LossModel, Scenario, jitter_probabilities, loss_matrix, schedule_path

SCHEDULE_FILE = "schedule.npz"
INITIAL = -1                   # the held send period of the initial message
LOSS_STREAM, JITTER_STREAM, STATE_STREAM = 0, 1, 2
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)      # a fixed time stamp: the same schedule, the same bytes


@dataclasses.dataclass(frozen=True)
class Schedule:
    """Held send periods of every link (module doc).

    held (n_periods, n_links) int64; sender, receiver, steps (n_links,)
    int64, in `Network.links` order; period h in seconds.
    """

    held: np.ndarray
    sender: np.ndarray
    receiver: np.ndarray
    steps: np.ndarray
    period: float

    @property
    def n_periods(self) -> int:
        return self.held.shape[0]

    def column(self, links: tuple[Link, ...]) -> np.ndarray:
        """(n_periods,): the oldest send time that `links` hold at each
        period (one link: its own column)."""
        index = {(s, r): k for k, (s, r) in enumerate(zip(self.sender.tolist(), self.receiver.tolist()))}
        return self.held[:, [index[link.sender, link.receiver] for link in links]].min(axis=1)

    def save(self, file: str | Path | BinaryIO) -> None:
        """Writes the arrays as `schedule.npz` (module doc), byte for byte
        the same for the same schedule (`np.savez` stamps the time)."""
        arrays = {"held": self.held, "sender": self.sender, "receiver": self.receiver,
                  "steps": self.steps, "period": np.float64(self.period)}
        with zipfile.ZipFile(file, "w", compression=zipfile.ZIP_DEFLATED) as archive:
            for name, array in arrays.items():
                with archive.open(zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_TIME), "w") as f:
                    np.lib.format.write_array(f, np.asarray(array), allow_pickle=False)


def ring_depth(held: np.ndarray) -> int:
    """The fewest slots of a ring of sent messages (slot m mod depth holds
    the message of t_m, filled with the initial message) from which every
    held message can be read: 1 + the largest age k − held[k, ·], INITIAL
    counting as sent at t_{−1}."""
    if held.size == 0:
        return 1
    periods = np.arange(held.shape[0]).reshape((-1,) + (1,) * (held.ndim - 1))
    return int(np.max(periods - held)) + 1


def held_send_periods(*, lost: np.ndarray, extra: np.ndarray, steps: int, n_periods: int) -> np.ndarray:
    """The arrival rule of one link: (n_periods,) held send periods.

    lost (M,) bool and extra (M,) int are message m's loss and jitter (d_m
    periods), for the messages sent at t_0 ... t_{M−1}; message m, unless
    lost, arrives at period m + steps + d_m; the receiver holds the newest
    arrived send time, INITIAL before the first.
    """
    sent = np.flatnonzero(~np.asarray(lost, dtype=bool))
    arrival = sent + steps + np.asarray(extra, dtype=np.int64)[sent]
    keep = arrival < n_periods
    newest = np.full(n_periods, INITIAL, dtype=np.int64)
    np.maximum.at(newest, arrival[keep], sent[keep])
    return np.maximum.accumulate(newest)


def fixed_send_periods(*, steps: int, n_periods: int) -> np.ndarray:
    """(n_periods,): a fixed link of `steps` periods holds k − steps."""
    return np.maximum(np.arange(n_periods, dtype=np.int64) - steps, INITIAL)


def uniforms(*, seed: int, sender: int, receiver: int, stream: int, size: int) -> np.ndarray:
    """(size,) uniform doubles in [0, 1) of link sender -> receiver
    (0-based), one per message in send order (module doc)."""
    # uint64 arrays: a list holding a word ≥ 2**63 would become float64 in NumPy.
    bits = np.random.Philox(key=np.array([seed, (sender << 32) + receiver], dtype=np.uint64),
                            counter=np.array([0, 0, 0, stream], dtype=np.uint64))
    return np.random.Generator(bits).random(size)


def gilbert_elliott_states(*, good_to_bad: float, bad_to_good: float, u: np.ndarray) -> np.ndarray:
    """(M,) bool, True in the bad state: the chain in its stationary
    distribution at message 0 (bad when u[0] < π_bad), then moving at each
    message (good -> bad when u[m] < good_to_bad, bad -> good when u[m] <
    bad_to_good)."""
    bad = np.empty(len(u), dtype=bool)
    state = bool(len(u)) and u[0] < good_to_bad / (good_to_bad + bad_to_good)
    for m in range(len(u)):
        if m:
            state = u[m] >= bad_to_good if state else u[m] < good_to_bad
        bad[m] = state
    return bad


def draw_link(scenario: Scenario, link: Link, n_periods: int) -> np.ndarray:
    """(n_periods,) held send periods of one scheduled link, drawn from
    `communication.seed`."""
    comm = scenario.communication
    seed, draw = comm.seed, dict(sender=link.sender, receiver=link.receiver, size=n_periods)
    u_loss = uniforms(seed=seed, stream=LOSS_STREAM, **draw)
    if comm.loss_model == LossModel.GILBERT_ELLIOTT:
        chain = comm.gilbert_elliott
        bad = gilbert_elliott_states(good_to_bad=chain.good_to_bad, bad_to_good=chain.bad_to_good,
                                     u=uniforms(seed=seed, stream=STATE_STREAM, **draw))
        lost = u_loss < np.where(bad, chain.loss_bad, chain.loss_good)
    else:
        lost = u_loss < loss_matrix(comm, scenario.n_robots)[link.sender, link.receiver]
    cumulative = np.cumsum(jitter_probabilities(comm))
    extra = np.minimum(np.searchsorted(cumulative, uniforms(seed=seed, stream=JITTER_STREAM, **draw),
                                       side="right"), len(cumulative) - 1)
    return held_send_periods(lost=lost, extra=extra, steps=link.steps, n_periods=n_periods)


def make_schedule(scenario: Scenario, network: Network, *, n_periods: int | None = None) -> Schedule | None:
    """The scenario's arrival schedule over `n_periods` periods (default:
    the run's, periods 0 … floor(duration / h)): replayed from `communication.schedule`, or
    drawn; None when no link is scheduled (every engine then runs exactly as
    without a schedule)."""
    if not network.scheduled:
        return None
    if n_periods is None:
        n_periods = timegrid.instants(scenario.simulation.duration, scenario.communication.period)
    path = schedule_path(scenario)
    if path is not None:
        return load_schedule(path, network=network, n_periods=n_periods,
                             where=f"{scenario.source}: communication.schedule")
    held = np.stack([draw_link(scenario, link, n_periods) if link.scheduled
                     else fixed_send_periods(steps=link.steps, n_periods=n_periods)
                     for link in network.links], axis=1)
    return _schedule(held, network)


def _schedule(held: np.ndarray, network: Network) -> Schedule:
    links = network.links
    return Schedule(
        held=np.ascontiguousarray(held, dtype=np.int64),
        sender=np.array([link.sender for link in links], dtype=np.int64),
        receiver=np.array([link.receiver for link in links], dtype=np.int64),
        steps=np.array([link.steps for link in links], dtype=np.int64),
        period=network.period)


_SCHEDULE_ARRAYS = ("held", "sender", "receiver", "steps", "period")


def _read_schedule_file(path: str | Path, where: str) -> dict[str, np.ndarray]:
    """The arrays of a `schedule.npz` (module doc), `period` as one float;
    ScenarioError "not a schedule file: ..." (one line starting with
    `where`) for a file that is not one: damaged, truncated, empty, a single
    `.npy`, an array missing, a `period` that is not one number."""
    def refuse(why: str) -> NoReturn:
        raise ScenarioError(f"{where}: not a schedule file: {path} ({why})") from None

    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, EOFError, ValueError, zipfile.BadZipFile) as e:
        refuse("empty or cut short" if isinstance(e, EOFError) else f"{type(e).__name__}: {e}")
    if not isinstance(data, np.lib.npyio.NpzFile):
        refuse(f"one {type(data).__name__}, not an .npz archive of {', '.join(_SCHEDULE_ARRAYS)}")
    with data:
        missing = [key for key in _SCHEDULE_ARRAYS if key not in data.files]
        if missing:
            refuse(f"no {', '.join(missing)} in it")
        try:
            arrays = {key: data[key] for key in _SCHEDULE_ARRAYS}
        except (OSError, EOFError, ValueError, zipfile.BadZipFile, zlib.error) as e:
            refuse(f"damaged: {type(e).__name__}: {' '.join(str(e).split())}")
    period = arrays["period"]
    if period.shape != () or period.dtype.kind not in "fiu":
        refuse(f"period must be one number in seconds, got {period.dtype} of shape {period.shape}")
    arrays["period"] = float(period)
    return arrays


def load_schedule(path: str | Path, *, network: Network, n_periods: int, where: str) -> Schedule:
    """A `schedule.npz` for `network`, cut to `n_periods`; ScenarioError
    (one line starting with `where`) unless its links, period and length fit
    and every column is a schedule: INITIAL ≤ held[k] ≤ k − S, never
    decreasing."""
    arrays = _read_schedule_file(path, where)
    expected = _schedule(np.zeros((0, len(network.links))), network)
    held = arrays["held"]
    for key in ("sender", "receiver", "steps"):
        if not np.array_equal(arrays[key], getattr(expected, key)):
            raise ScenarioError(f"{where}: {path}: its links ({key}) are not this scenario's")
    if not np.isclose(arrays["period"], network.period, rtol=1e-12):
        raise ScenarioError(f"{where}: {path}: period {arrays['period']:g} s, the scenario's"
                            f" is {network.period:g} s")
    if held.ndim != 2 or held.shape[1] != len(network.links) or held.shape[0] < n_periods \
            or not np.issubdtype(held.dtype, np.integer):
        raise ScenarioError(f"{where}: {path}: held must be whole numbers, at least {n_periods}"
                            f" periods × {len(network.links)} links, got {held.dtype} {held.shape}")
    held = held[:n_periods].astype(np.int64)
    latest = np.arange(n_periods)[:, None] - expected.steps[None, :]
    bad = ((held < INITIAL) | (held > np.maximum(latest, INITIAL))
           | (np.diff(held, axis=0, prepend=INITIAL) < 0))
    if bad.any():
        k, link = np.argwhere(bad)[0]
        raise ScenarioError(f"{where}: {path}: held[{k}, {link}] = {held[k, link]} is not a send period"
                            f" that {network.links[link].name} can hold at period {k}"
                            " (at least -1, at most k - S, never decreasing)")
    return _schedule(held, network)
