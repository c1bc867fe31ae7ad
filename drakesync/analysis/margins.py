"""The exact delay margin of a scenario, and a file cache of them.

`exact_margin(scenario)` is τ* (s) of the linearised closed loop (the
smallest over the distinct joint systems), the curve the sweep pictures draw
over their grid.  It takes a few seconds per scenario, so `MarginCache` keeps
the margins by scenario digest (a plain string the caller computes) in a
JSON file.  The margin does not depend on the uniform delay: `zero_delay`
gives the scenario a cache entry stands for.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Hashable, Mapping
from pathlib import Path

from drakesync.analysis.linear_model import distinct_joints, joint_systems
from drakesync.analysis.spectral import margin_by_crossings
from drakesync.network import Network
from drakesync.results import atomic_write_text
from drakesync.scenario import Scenario


def exact_margin(scenario: Scenario) -> float | None:
    """The exact delay margin τ* (s) of the linearised closed loop, None
    where it is stable for every delay."""
    systems = joint_systems(Network.from_scenario(scenario))
    margins = [margin_by_crossings(systems[g[0]]).tau for g in distinct_joints(systems)]
    finite = [float(m) for m in margins if m is not None]
    return min(finite) if finite else None


def zero_delay(scenario: Scenario) -> Scenario:
    """`scenario` with its uniform delay set to 0 (same margin)."""
    return dataclasses.replace(scenario, communication=dataclasses.replace(
        scenario.communication, delay=0.0))


class MarginCache:
    """Exact delay margins (s; None: stable for every delay) by scenario
    digest, kept in the JSON file `path` so that a rerun does not compute
    them again."""

    def __init__(self, path: Path):
        self._path = Path(path)
        try:
            known = json.loads(self._path.read_text())
        except (OSError, ValueError):
            known = {}
        self._known: dict[str, float | None] = known if isinstance(known, dict) else {}

    def margins(self, scenarios: Mapping[Hashable, tuple[str, Scenario]]
                ) -> dict[Hashable, float | None]:
        """τ* per key (any plain value) of `scenarios` (key -> (digest,
        scenario)): from the file where it has the digest, else computed,
        and the file updated."""
        result, changed = {}, False
        try:
            for key, (digest, scenario) in scenarios.items():
                if digest not in self._known:
                    self._known[digest] = exact_margin(scenario)
                    changed = True
                result[key] = self._known[digest]
        finally:
            if changed:
                atomic_write_text(self._path, json.dumps(self._known, indent=2) + "\n")
        return result
