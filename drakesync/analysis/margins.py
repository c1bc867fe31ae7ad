"""The exact delay margin of the continuous-delay model, and a file cache of them.

`exact_margin(systems, laplacian=)` is τ* (s) of the linearised closed loop
with continuous delays (linear_model.py), by three methods per distinct
joint loop: the certified crossing search on the whole loop, the same
search on each Laplacian mode where the loop splits (`modal_margin`; a
Laplacian that is not diagonalisable, a Jordan block, still splits: its
modes are the same eigenvalue's), and collocation.  Where they disagree the
smallest is reported: a method can miss a crossing (the whole loop's
characteristic matrix has a root of multiplicity m at a Jordan block, found
only to about eps^(1/m)), never invent one that makes the loop look more
stable.

`scenario_margin(scenario)` is that τ* for a scenario (the curve the sweep
pictures draw over their grid).  It takes a few seconds per scenario, so
`MarginCache` keeps the margins by scenario digest (a plain string the
caller computes) in a JSON file.  The margin does not depend on the
uniform delay: `zero_delay` gives the scenario a cache entry stands for.
`ExtraAgeCache` does the same for the interval LMI's largest certified
extra age (varying.py), which the Monte Carlo pictures draw.

The loop that runs is sampled (messages every h, delays whole periods);
its own margin, which is smaller, is `sampled.sampled_margin`.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from collections.abc import Hashable, Mapping
from pathlib import Path

import numpy as np

from drakesync.analysis import spectral, varying
from drakesync.analysis.linear_model import DelaySystem, distinct_joints, joint_systems, modal_systems
from drakesync.network import Network
from drakesync.results import atomic_write_text
from drakesync.scenario import LossModel, Scenario

logger = logging.getLogger(__name__)

NO_CROSSING_SCAN_S = 10.0    # collocation scan range where no crossing exists
COLLOCATION_STEPS = 20       # delays of the collocation scan (then refined by bisection)


def _difference(a: float | None, b: float | None) -> float:
    """|a − b| of two margins (s), None meaning stable for every delay."""
    if a is None or b is None:
        return 0.0 if a == b else math.inf
    return abs(a - b)


def modal_margin(system: DelaySystem, *, laplacian: np.ndarray, whole: float | None) -> dict:
    """The exact margin of `system` as the smallest over its Laplacian
    modes (`modal_systems`; κ complex on a directed graph), each mode's
    margin and crossing frequency (signed), and how far it lies from the
    whole loop's margin `whole` (s); `applicable` False where the loop does
    not split."""
    modes = modal_systems(system, laplacian=laplacian)
    if modes is None:
        return {"applicable": False, "reason": "the loop does not split into Laplacian modes (unequal"
                " gains, several delays, or β ≠ K)"}
    found = [(kappa, spectral.margin_by_crossings(mode)) for kappa, mode in modes]
    per_mode = [{"kappa": [kappa.real, kappa.imag], "tau": m.tau, "omega": m.omega} for kappa, m in found]
    finite = [(m.tau, m.omega) for _, m in found if m.tau is not None]
    tau, omega = min(finite) if finite else (None, None)
    return {"applicable": True, "tau": tau, "omega": omega, "per_mode": per_mode,
            "difference_to_whole_loop": _difference(tau, whole)}


def _smallest(candidates: list[tuple[float | None, float | None]]) -> tuple[float | None, float | None]:
    """The smallest finite (τ, ω) of the methods' answers, (None, None)
    where every method finds the loop stable for every delay."""
    finite = [c for c in candidates if c[0] is not None]
    return min(finite, key=lambda c: c[0]) if finite else (None, None)


def _joint_margin(system: DelaySystem, group: list[int], laplacian: np.ndarray | None,
                  collocation: bool) -> dict:
    """Every method's margin of one distinct joint loop and the smallest."""
    by_crossing, found = spectral.crossing_search(system)
    modal = (None if laplacian is None
             else modal_margin(system, laplacian=laplacian, whole=by_crossing.tau))
    answers = [(by_crossing.tau, by_crossing.omega)]
    if modal is not None and modal["applicable"]:
        answers.append((modal["tau"], modal["omega"]))
    entry = {"joints": [k + 1 for k in group], "stable_without_delay": by_crossing.stable_without_delay,
             "crossings": by_crossing.as_dict()}
    if collocation:
        guess = _smallest(answers)[0]
        by_colloc = spectral.margin_by_collocation(
            system, tau_max=2.0 * guess if guess else NO_CROSSING_SCAN_S, steps=COLLOCATION_STEPS)
        answers.append((by_colloc.tau, by_colloc.omega))
        entry["collocation"] = by_colloc.as_dict()
    entry["tau"], entry["omega"] = _smallest(answers)
    entry["difference"] = max(_difference(a[0], b[0]) for a in answers for b in answers)
    entry["all_crossings"] = [vars(c) for c in found[:6]] if by_crossing.tau else []
    if modal is not None:
        entry["modal"] = modal
    return entry


def exact_margin(systems: list[DelaySystem], *, laplacian: np.ndarray | None = None,
                 collocation: bool = True) -> dict:
    """τ* (s) of the continuous-delay closed loop over joints (`systems`,
    one per joint): per distinct joint loop every method's margin (crossing
    search, with `collocation` collocation and, with `laplacian` (N×N), the
    Laplacian modes), the smallest of them as that loop's `tau`, and how
    far the methods lie apart (`methods_agree_to`, s; inf where one finds
    a crossing and another none).  `tau` None: stable for every delay by
    every method."""
    per_joint = [_joint_margin(systems[g[0]], g, laplacian, collocation) for g in distinct_joints(systems)]
    finite = [p for p in per_joint if p["tau"] is not None]
    worst = min(finite, key=lambda p: p["tau"]) if finite else None
    return {
        "tau": worst["tau"] if worst else None,
        "omega": worst["omega"] if worst else None,
        "stable_for_every_delay": worst is None and all(p["stable_without_delay"] for p in per_joint),
        "methods_agree_to": max(p["difference"] for p in per_joint),
        "per_joint": per_joint,
    }


def scenario_margin(scenario: Scenario) -> float | None:
    """`exact_margin`'s τ* (s) of `scenario`'s continuous-delay loop, None
    where it is stable for every delay."""
    net = Network.from_scenario(scenario)
    tau = exact_margin(joint_systems(net), laplacian=net.Kc)["tau"]
    return None if tau is None else float(tau)


def zero_delay(scenario: Scenario) -> Scenario:
    """`scenario` with its uniform delay set to 0 (same margin)."""
    return dataclasses.replace(scenario, communication=dataclasses.replace(
        scenario.communication, delay=0.0))


class _JsonCache:
    """Values by scenario digest (a plain string the caller computes), kept
    in the JSON file `path` so that a rerun does not compute them again."""

    def __init__(self, path: Path):
        self._path = Path(path)
        try:
            known = json.loads(self._path.read_text())
        except (OSError, ValueError):
            known = {}
        self._known: dict = known if isinstance(known, dict) else {}

    def _values(self, items: Mapping[Hashable, tuple[str, Scenario]], compute) -> dict:
        """compute(scenario) per key of `items` (key -> (digest, scenario)):
        from the file where it has the digest, else computed, and the file
        updated (also when a later computation fails)."""
        result, changed = {}, False
        try:
            for key, (digest, scenario) in items.items():
                if digest not in self._known:
                    self._known[digest] = compute(scenario)
                    changed = True
                result[key] = self._known[digest]
        finally:
            if changed:
                atomic_write_text(self._path, json.dumps(self._known, indent=2) + "\n")
        return result


class MarginCache(_JsonCache):
    """Exact delay margins of the continuous-delay model (s; None: stable
    for every delay), `scenario_margin`, by scenario digest."""

    def margins(self, scenarios: Mapping[Hashable, tuple[str, Scenario]]
                ) -> dict[Hashable, float | None]:
        """τ* per key (any plain value) of `scenarios` (key -> (digest,
        scenario))."""
        return self._values(scenarios, scenario_margin)


def age_scenario(scenario: Scenario) -> Scenario:
    """`scenario` without its loss, jitter and seed: the largest certified
    extra age E (periods) depends on none of them."""
    return dataclasses.replace(scenario, communication=dataclasses.replace(
        scenario.communication, loss=None, jitter=None, seed=0,
        loss_model=LossModel.BERNOULLI.value, gilbert_elliott=None, schedule=None))


class ExtraAgeCache(_JsonCache):
    """The largest extra age E (periods; None: not even 0) the interval LMI
    certifies (`varying.largest_extra_periods`, minutes on the paper
    scenario), by the digest of the scenario's `age_scenario`."""

    def largest(self, digest: str, scenario: Scenario) -> int | None:
        """E of `age_scenario(scenario)`, whose digest is `digest`."""
        def compute(base: Scenario) -> int | None:
            logger.info("certifying the varying message ages (interval LMI, bisection)")
            try:
                return varying.largest_extra_periods(base)
            except varying.LmiNotSolved as why:
                logger.warning(f"no certified extra age drawn: the interval LMI is {why}")
                return None
        return self._values({None: (digest, age_scenario(scenario))}, compute)[None]
