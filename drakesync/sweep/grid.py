"""The grid of a sweep: `--set PATH=VALUES` axes, their product as validated
points, and the names and digests that identify a point on disk.

Every point is loaded and validated here, on the client, before anything is
submitted: a bad value stops the sweep with one line and nothing started.
The engine of a point is chosen by `drakesync.simulate` (the one
dispatcher): the scenario's own where it names one, else the fastest that is
faithful.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import re
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from pydrake.common.yaml import yaml_load

from drakesync.errors import DrakesyncError, ScenarioError, UsageError
from drakesync.limits import check_limits
from drakesync.plan import prepare
from drakesync.scenario import Engine as EngineName
from drakesync.scenario import (
    Scenario,
    apply_overrides,
    read_raw,
    scenario_from_dict,
    scenario_to_dict,
)
from drakesync.simulate import check_runnable, choose_engine

MAX_GRID = 100_000          # points in a grid (and values in one range)


@dataclasses.dataclass(frozen=True)
class Axis:
    """One swept key path and its values (as YAML reads them)."""

    path: str
    values: tuple


def _split_top_level(text: str) -> list[str]:
    """Splits on commas outside brackets: `[[0,1],[1,0]],[[0,2],[2,0]]` is
    two values."""
    parts, depth, start = [], 0, 0
    for k, ch in enumerate(text):
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:k])
            start = k + 1
    parts.append(text[start:])
    return [p.strip() for p in parts]


def _yaml_value(text: str, where: str):
    try:
        return yaml_load(data=f"value: {text}")["value"]
    except Exception:
        raise UsageError(f"{where}: cannot read value '{text}'") from None


_RANGE = re.compile(r"^\s*([^:\[\]{},]+):([^:\[\]{},]+):([^:\[\]{},]+)\s*$")


def _range_values(text: str, where: str) -> list[float]:
    """`start:stop:step`, stop included when it lies on the grid (to 1e-9
    steps); values rounded to 12 significant digits (0.1 + 0.2 is 0.3)."""
    start, stop, step = _RANGE.match(text).groups()
    try:
        start, stop, step = float(start), float(stop), float(step)
    except ValueError:
        raise UsageError(f"{where}: '{text}' is not start:stop:step with numbers") from None
    if not all(map(math.isfinite, (start, stop, step))):
        raise UsageError(f"{where}: '{text}' must be finite numbers")
    if step == 0 or (stop - start) / step < -1e-9:
        raise UsageError(f"{where}: the range {text} is empty"
                         " (start:stop:step, with step > 0 for stop > start)")
    count = int(math.floor((stop - start) / step + 1e-9)) + 1
    if count > MAX_GRID:
        raise UsageError(f"{where}: the range {text} has {count} values (at most {MAX_GRID})")
    return [float(f"{start + k * step:.12g}") for k in range(count)]


def parse_axis(item: str) -> Axis:
    """`PATH=V1,V2,...` or `PATH=start:stop:step` -> Axis (UsageError for a
    malformed item; paths and values are checked with the grid)."""
    path, sep, text = item.partition("=")
    path = path.strip()
    where = f"--set {item}"
    if not sep or not path:
        raise UsageError(f"{where}: expected PATH=VALUES, e.g. communication.delay=0,0.5,1"
                         " or communication.delay=0:2:0.1")
    if not text.strip():
        raise UsageError(f"{where}: no values after '='")
    if _RANGE.match(text):
        values = _range_values(text, where)
    else:
        pieces = _split_top_level(text)
        if any(not p for p in pieces):
            raise UsageError(f"{where}: an empty value in the list '{text}'")
        values = [_yaml_value(p, where) for p in pieces]
        if any(v is None for v in values):
            raise UsageError(f"{where}: an empty value in the list '{text}'")
    return Axis(path=path, values=tuple(values))


def parse_axes(items: Iterable[str] | None) -> list[Axis]:
    """The axes of `--set` items (UsageError: none, a path given twice, a
    grid of more than MAX_GRID points)."""
    axes = [parse_axis(item) for item in items or []]
    if not axes:
        raise UsageError("sweep: give at least one --set PATH=VALUES")
    seen = set()
    for axis in axes:
        if axis.path in seen:
            raise UsageError(f"--set {axis.path}: given twice (put every value in one --set)")
        seen.add(axis.path)
    size = math.prod(len(a.values) for a in axes)
    if size > MAX_GRID:
        raise UsageError(f"sweep: the grid has {size} points (at most {MAX_GRID})")
    return axes


def canonical(value):
    """Numbers as floats (1 and 1.0 are one grid value), lists recursively."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, (list, tuple)):
        return [canonical(v) for v in value]
    if isinstance(value, dict):
        return {str(k): canonical(v) for k, v in value.items()}
    return str(value)


def value_key(value) -> str:
    """A grid value as a plain, hashable key (canonical JSON)."""
    return json.dumps(canonical(value))


def format_value(value) -> str:
    """A grid value as the CSV and point names spell it."""
    value = canonical(value)
    if isinstance(value, float):
        return str(int(value)) if value.is_integer() and abs(value) < 1e15 else repr(value)
    if isinstance(value, str):
        return value
    return json.dumps(value, separators=(",", ":"))


def point_name(values: dict[str, Any]) -> str:
    """A folder name: readable leaf=value parts and a hash of the values."""
    readable = "_".join(f"{p.rsplit('.', 1)[-1]}={format_value(v)}" for p, v in values.items())
    readable = re.sub(r"[^A-Za-z0-9.=+-]+", "_", readable).strip("_")[:80]
    digest = hashlib.sha1(json.dumps({p: canonical(v) for p, v in values.items()},
                                     sort_keys=True).encode()).hexdigest()[:8]
    return f"{readable}-{digest}"


def describe(values: dict[str, Any]) -> str:
    """Grid values as one line: `communication.delay=0.5, gains.lambda=2`."""
    return ", ".join(f"{p}={format_value(v)}" for p, v in values.items())


def scenario_digest(scenario: Scenario) -> str:
    """A hex SHA-256 of the scenario as run (and the folder its model paths
    are relative to): equal digests, equal runs."""
    data = {"scenario": scenario_to_dict(scenario), "base_dir": str(scenario.base_dir)}
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()


@dataclasses.dataclass
class Point:
    """One grid point: its values (path -> value), folder name, validated
    scenario (with the engine it will run on) and that scenario's digest."""

    index: int
    values: dict[str, Any]
    name: str
    scenario: Scenario
    digest: str

    def describe(self) -> str:
        return describe(self.values)


def _engine(scenario: Scenario, *, explicit: bool) -> EngineName:
    """The engine a point runs on: the scenario's own where it names one
    (checked), else `choose_engine`'s; a point past the size limits is
    refused either way."""
    plan = prepare(scenario)
    if explicit:
        check_runnable(plan)
        return scenario.simulation.engine
    check_limits(plan)
    try:
        return choose_engine(plan)
    except DrakesyncError:
        raise
    except Exception:
        # Not a mistake the check knows (a model file that Drake cannot
        # parse): the run itself fails and its failed.json says why.
        return EngineName.DIAGRAM


def make_grid(scenario_path: str | Path, axes: list[Axis]) -> list[Point]:
    """Every grid point, loaded and validated (ScenarioError naming the first
    bad point and what is wrong with it, in one line)."""
    scenario_path = Path(scenario_path)
    raw = read_raw(scenario_path)            # read once; each point is a copy
    file_engine = isinstance(raw, dict) and isinstance(raw.get("simulation"), dict) \
        and "engine" in raw["simulation"]
    points = []
    for index, combo in enumerate(itertools.product(*(a.values for a in axes))):
        values = {a.path: v for a, v in zip(axes, combo)}
        try:
            try:
                point_raw = apply_overrides(raw, values)
            except ScenarioError as e:
                raise ScenarioError(f"{scenario_path}: {e}") from None
            # As load_scenario does, from the data read once.
            scenario = scenario_from_dict(point_raw, origin=str(scenario_path),
                                          base_dir=scenario_path.parent.resolve())
            explicit = file_engine or "simulation.engine" in values
            scenario.simulation.engine = _engine(scenario, explicit=explicit)
        except ScenarioError as e:
            raise ScenarioError(f"grid point {describe(values)}: {e}") from None
        points.append(Point(index=index, values=values, name=point_name(values),
                            scenario=scenario, digest=scenario_digest(scenario)))
    return points
