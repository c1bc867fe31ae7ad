"""The grid of a sweep: `--set PATH=VALUES` axes, their product as validated
points, and the names and digests that identify a point on disk.

Every point is loaded and validated here, on the client, before anything is
submitted: a bad value stops the sweep with one line and nothing started.
The engine of a point is chosen by `drakesync.simulate` (the one
dispatcher): the scenario's own where it names one, else the fastest that is
faithful.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import hashlib
import itertools
import json
import math
import re
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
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
    varying_links,
)
from drakesync.simulate import check_runnable, choose_engine

MAX_GRID = 100_000          # points in a grid (and values in one range)


SEED = "communication.seed"
SEED_LIMIT = 2**63          # communication.seed lies in [0, 2^63)


@dataclasses.dataclass(frozen=True)
class Axis:
    """One swept key path, its values (as YAML reads them) and `texts`,
    each value as the user spelled it (the CSV prints these; default: as
    `format_value` writes it)."""

    path: str
    values: tuple
    texts: tuple = ()

    @functools.cached_property
    def _texts(self) -> dict[str, str]:
        return dict(zip(map(value_key, self.values), self.texts))

    def spell(self, value) -> str:
        """`value` (one of `values`) as the user gave it."""
        return self._texts.get(value_key(value)) or format_value(value)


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


_INTEGER = re.compile(r"^\s*[+-]?\d+\s*$")


def _range_values(text: str, where: str) -> list[int | float]:
    """`start:stop:step`, stop included when it lies on the grid (to 1e-9
    steps); whole numbers exactly where start, stop and step are written as
    whole numbers (seeds up to 2^63), else values rounded to 12 significant
    digits (0.1 + 0.2 is 0.3)."""
    start, stop, step = _RANGE.match(text).groups()
    if all(_INTEGER.match(part) for part in (start, stop, step)):
        return _integer_range(int(start), int(stop), int(step), text, where)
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


def _integer_range(start: int, stop: int, step: int, text: str, where: str) -> list[int]:
    """`start:stop:step` of whole numbers, exactly."""
    if step == 0 or (stop - start) * step < 0:
        raise UsageError(f"{where}: the range {text} is empty"
                         " (start:stop:step, with step > 0 for stop > start)")
    count = (stop - start) // step + 1
    if count > MAX_GRID:
        raise UsageError(f"{where}: the range {text} has {count} values (at most {MAX_GRID})")
    return list(range(start, stop + (1 if step > 0 else -1), step))


def _refuse_repeats(values: list, texts: list[str], where: str) -> None:
    """UsageError where two values are one grid value (1 and 1.0 are)."""
    seen = {}
    for value, text in zip(values, texts):
        key = value_key(value)
        if key in seen:
            same = "" if seen[key] == text else f" (as {seen[key]})"
            raise UsageError(f"{where}: the value {text} is given twice{same}; every grid point must"
                             " differ (give each value once)")
        seen[key] = text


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
        texts = [format_value(v) for v in values]
    else:
        texts = _split_top_level(text)
        if any(not p for p in texts):
            raise UsageError(f"{where}: an empty value in the list '{text}'")
        values = [_yaml_value(p, where) for p in texts]   # an explicit null clears a key
    _refuse_repeats(values, texts, where)
    return Axis(path=path, values=tuple(values), texts=tuple(texts))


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


_EXACT_FLOATS = 2**53       # whole floats below this are exact integers


def canonical(value):
    """Grid values in one form: whole numbers as ints (1 and 1.0 are one
    grid value; an int stays exact however large), other numbers as
    floats, lists recursively."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return int(value) if value.is_integer() and abs(value) < _EXACT_FLOATS else value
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
        return repr(value)
    if isinstance(value, (int, str)):
        return str(value)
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
    bad point and what is wrong with it, in one line).  A sweep over
    `communication.seed` validates the scenario once per value of the other
    keys and each seed as a value (`SeedGroup`); a group whose runs the seed
    does not change (no lossy or jittery link, or a replayed schedule) keeps
    its first seed only, with a warning."""
    grid = _GridSource(Path(scenario_path), axes)
    groups: dict[tuple, SeedGroup] = {}
    points = []
    others = [k for k, a in enumerate(axes) if a.path != SEED]
    for combo in itertools.product(*(range(len(a.values)) for a in axes)):
        values = {a.path: a.values[k] for a, k in zip(axes, combo)}
        if SEED not in values:
            scenario = grid.scenario(values)
            points.append(Point(index=len(points), values=values, name=point_name(values),
                                scenario=scenario, digest=scenario_digest(scenario)))
            continue
        key = tuple(combo[k] for k in others)       # the other keys' values
        if key not in groups:
            groups[key] = SeedGroup.of(grid, values)
        point = groups[key].point(values, index=len(points))
        if point is not None:
            points.append(point)
    for group in groups.values():
        group.warn_if_fixed()
    return points


@dataclasses.dataclass
class _GridSource:
    """The scenario file, read once, and how each point's copy is made."""

    path: Path
    axes: list[Axis]

    def __post_init__(self):
        self.raw = read_raw(self.path)            # read once; each point is a copy
        self.file_engine = isinstance(self.raw, dict) and isinstance(self.raw.get("simulation"), dict) \
            and "engine" in self.raw["simulation"]

    def scenario(self, values: dict[str, Any], *, point: dict[str, Any] | None = None) -> Scenario:
        """The validated scenario of grid values `values`, with its engine
        (an error names `point`, default `values`)."""
        try:
            try:
                point_raw = apply_overrides(self.raw, values)
            except ScenarioError as e:
                raise ScenarioError(f"{self.path}: {e}") from None
            # As load_scenario does, from the data read once.
            scenario = scenario_from_dict(point_raw, origin=str(self.path),
                                          base_dir=self.path.parent.resolve())
            explicit = self.file_engine or "simulation.engine" in values
            scenario.simulation.engine = _engine(scenario, explicit=explicit)
        except ScenarioError as e:
            raise ScenarioError(f"grid point {describe(point or values)}: {e}") from None
        return scenario


@dataclasses.dataclass
class SeedGroup:
    """The points of one value of the other keys of a seed sweep: the
    scenario validated once (without the swept seed), each point a copy
    with its seed.
    `random`: whether the seed changes the runs (some link lossy or jittery
    and the schedule drawn, not replayed)."""

    path: Path
    others: dict[str, Any]
    scenario: Scenario
    digest: str
    random: bool
    varied: tuple[str, ...] = ()            # the other keys with more than one value
    seeds: list[int] = dataclasses.field(default_factory=list)

    @classmethod
    def of(cls, grid: _GridSource, values: dict[str, Any]) -> SeedGroup:
        """The group of the point `values` (its values but the seed's)."""
        others = {p: v for p, v in values.items() if p != SEED}
        scenario = grid.scenario(others, point=values)
        comm = scenario.communication
        random = comm.schedule is None and bool(np.any(varying_links(comm, scenario.n_robots)))
        return cls(path=grid.path, others=others, scenario=scenario, digest=scenario_digest(scenario),
                   random=random, varied=tuple(a.path for a in grid.axes if len(a.values) > 1))

    def point(self, values: dict[str, Any], *, index: int) -> Point | None:
        """The point of `values` (None: a further seed of a group the seed
        does not change)."""
        seed = self._seed(values)
        if self.seeds and not self.random:
            self.seeds.append(seed)
            return None
        self.seeds.append(seed)
        scenario = copy.copy(self.scenario)           # shares every part but the seed's
        scenario.communication = copy.copy(scenario.communication)
        scenario.communication.seed = seed
        digest = hashlib.sha256(f"{self.digest}:{SEED}={seed}".encode()).hexdigest()
        return Point(index=index, values=values, name=point_name(values), scenario=scenario, digest=digest)

    def _seed(self, values: dict[str, Any]) -> int:
        """The seed of `values`, checked as a value: a whole number in
        [0, 2^63) (ScenarioError naming the point)."""
        seed = canonical(values[SEED])
        if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < SEED_LIMIT:
            raise ScenarioError(f"grid point {describe(values)}: {self.path}: {SEED}: must be a whole"
                                f" number in [0, 2^63), got {format_value(values[SEED])}")
        return seed

    def warn_if_fixed(self) -> None:
        """Warns (one line) where the seed does not change the runs: the
        group then has one run, not one per seed."""
        if self.random or len(self.seeds) < 2:
            return
        comm = self.scenario.communication
        why = (f"communication.schedule replays {comm.schedule}" if comm.schedule is not None
               else "no link is lossy or jittery (communication.loss, communication.jitter,"
                    " loss_model gilbert_elliott)")
        swept = {p: v for p, v in self.others.items() if p in self.varied}
        where = f" at {describe(swept)}" if swept else ""
        warnings.warn(f"{self.path}: {SEED}: {len(self.seeds)} seeds give one run{where}: {why};"
                      f" running seed {format_value(self.seeds[0])} only (summary.csv counts 1 run)",
                      stacklevel=2)
