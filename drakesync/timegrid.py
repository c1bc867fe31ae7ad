"""The one place for time-grid arithmetic: counting instants on a grid,
whole numbers of periods, and moving a time onto the communication grid.

Every run samples its messages at t_k = k·h (the communication period h,
docs/specification.md) and logs at 0, p, 2p, … ≤ duration (the log period
p).  Durations and periods are decimal numbers in a scenario (0.3, 0.01):
their quotients miss whole numbers by rounding (0.3 / 0.01 =
29.999999999999996), so every count here allows a relative slack of
TOLERANCE.

This module imports nothing of drakesync: the scenario's checks (floor 1)
use it as well as the plan and the engines.
"""

from __future__ import annotations

import math

import numpy as np

TOLERANCE = 1e-9          # relative slack of a quotient that should be whole


def instants(duration: float, step: float) -> int:
    """How many instants 0, step, 2·step, … lie in [0, duration]: the
    communication periods k = 0 … floor(duration / h) of a run, or the logged
    samples of a log period."""
    return math.floor(duration / step + TOLERANCE) + 1


def covering_steps(length: float, step: float) -> int:
    """The fewest steps of `step` that cover `length` (a rounding miss does
    not add a step): the integrator steps per period for a largest step, the
    periods that hold external torques over a run."""
    return max(math.ceil(length / step - TOLERANCE), 0)


def whole_periods(value, period: float):
    """`value` (s, a number or an array) in whole periods, rounded to the
    nearest (a delay of τ seconds is round(τ / h) periods)."""
    return np.round(np.asarray(value, dtype=float) / period).astype(np.int64)


def is_multiple(value, period: float):
    """True where `value` (a number or an array) is a whole number of
    periods (to TOLERANCE relative)."""
    value = np.asarray(value, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):
        steps = np.round(value / period)
        return np.abs(steps * period - value) <= TOLERANCE * np.maximum(1.0, np.abs(value))


def snap(t, period: float):
    """`t` (s, a number or an array) moved onto the grid k·period where it is
    within rounding of it.  The delay lines update at k·period exactly; a
    time that misses by rounding (3 × 0.1 = 0.30000000000000004 ≠ 30 × 0.01)
    makes Drake's AdvanceTo stop a hair off the event and take an extra
    integrator step of 1e-17 s, and the C core's logging miss a period."""
    t = np.asarray(t, dtype=float)
    k = np.round(t / period)
    snapped = np.where(np.abs(t - k * period) <= TOLERANCE * period, k * period, t)
    return float(snapped) if snapped.ndim == 0 else snapped


def sample_times(duration: float, step: float, *, period: float) -> np.ndarray:
    """(T,) s: the instants 0, step, … ≤ duration, each snapped onto the
    communication grid of `period`."""
    return snap(np.arange(instants(duration, step)) * step, period)
