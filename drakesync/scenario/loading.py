"""Reading scenario files: YAML with duplicate keys refused, `--set`
overrides, and the one typed constructor.

A scenario is read once, at the door: `load_scenario(path, overrides=...)`
reads the file (refusing a key given twice in one mapping, with both line
numbers: YAML itself keeps the later one without a word), applies the
overrides (key path -> value), checks every field against the schema
(naming the file and the key path of anything wrong) while building the
typed `Scenario`, then validates the values (`checks.validate`).  Anything
wrong raises `ScenarioError` with a one-line message; nothing past this
package has to doubt a `Scenario`.

A uniform delay override (`communication.delay` through `apply_overrides`:
`--delay`, `--compare-delays`, a delay sweep) is refused on a scenario with
`communication.link_delays`, which set every link's delay themselves.
"""

import dataclasses
import math
import typing
from pathlib import Path

import yaml

from drakesync.errors import ScenarioError
from drakesync.scenario.checks import validate
from drakesync.scenario.schema import (
    MAX_JITTER_PERIODS,
    Gains,
    Scenario,
    as_number,
    field_types,
    is_finite,
    is_number,
    known_paths,
    optional_of,
    show,
    yaml_fields,
)


def construct(schema, value, path: str = ""):
    """The typed value of `schema` (a schema dataclass, `X | None`,
    `list[X]`, float, int, bool or str) built from raw YAML data `value` at
    key path `path`, checked on the way: ScenarioError naming the key path
    of the first mismatch.  Numbers written as text (`1e-4`, which YAML 1.1
    reads as text) become numbers, whole numbers in a float field floats:
    the types that `pydrake.common.yaml.yaml_load_typed` gives (a test holds
    the two equal), without its YAML text round trip (minutes for an N×N
    matrix at N = 1000)."""
    optional = optional_of(schema)
    if optional is not None:
        return None if value is None else construct(optional, value, path)
    if dataclasses.is_dataclass(schema):
        return _construct_dataclass(schema, value, path)
    if typing.get_origin(schema) is list:
        return _construct_list(schema, value, path)
    return _construct_scalar(schema, value, path or "the file")


def _construct_dataclass(schema, value, path: str):
    """A schema dataclass from a mapping of its YAML keys; absent keys take
    the defaults, except `required` ones (absent sections are built from
    an empty mapping, so that their required keys are asked for too)."""
    fields = yaml_fields(schema)
    if not isinstance(value, dict):
        raise ScenarioError(f"{path or 'the file'}: expected a mapping with {', '.join(fields)},"
                            f" got {show(value)}")
    prefix = f"{path}." if path else ""
    for key in value:
        if key not in fields:
            name = key if isinstance(key, str) and key.isprintable() and key else show(key)
            raise ScenarioError(f"{prefix}{name}: unknown key (known here: {', '.join(fields)})")
    built = {}
    for key, (name, schema_type) in fields.items():
        if key in value:
            built[name] = construct(schema_type, value[key], f"{prefix}{key}")
        elif _required(schema, name):
            raise ScenarioError(f"{prefix}{key}: missing key ({_required(schema, name)})")
        elif dataclasses.is_dataclass(schema_type):
            built[name] = construct(schema_type, {}, f"{prefix}{key}")
    return schema(**built)


def _required(schema, name: str) -> str | None:
    """The hint of a required field (`required` metadata), else None."""
    return schema.__dataclass_fields__[name].metadata.get("required")


def _construct_list(schema, value, path: str) -> list:
    (item_schema,) = typing.get_args(schema)
    if not isinstance(value, list):
        raise ScenarioError(f"{path or 'the file'}: expected a list, got {show(value)}")
    if item_schema is float:
        row = _float_row(value)
        if row is not None:
            return row
    return [construct(item_schema, item, f"{path}[{k}]") for k, item in enumerate(value)]


def _float_row(values: list) -> list[float] | None:
    """`values` as floats where all are finite ints and floats (the fast
    path of an N×N matrix's rows); None otherwise (the item by item path
    then names the entry that is wrong)."""
    if not all(type(v) is float or type(v) is int for v in values):
        return None
    try:
        row = [float(v) for v in values]
    except OverflowError:              # an int past the float range
        return None
    return row if math.isfinite(sum(row)) else None


def _construct_scalar(schema, value, where: str):
    if schema is float:
        value = as_number(value)
        if not is_number(value):
            raise ScenarioError(f"{where}: expected a number, got {show(value)}")
        if not is_finite(value):
            raise ScenarioError(f"{where}: must be finite, got {show(value)}")
        return float(value)
    if schema is int:
        value = as_number(value)
        if is_number(value) and is_finite(value) and value == int(value):
            return int(value)
        raise ScenarioError(f"{where}: expected a whole number, got {show(value)}")
    expected = {bool: (bool, "true or false"), str: (str, "text")}.get(schema)
    if expected is None:
        raise AssertionError(f"schema type {schema} at {where} is not handled")
    if not isinstance(value, expected[0]):
        raise ScenarioError(f"{where}: expected {expected[1]}, got {show(value)}")
    return str(value) if schema is str else value          # a StrEnum member: its plain text


# Short forms: the schema stores every gain as N lists of n numbers (or
# [[x]]), the loss as an N×N matrix (or [[p]]), the trajectory as lists.

def _normalise_gain(value, path: str):
    """One number -> [[x]]; a list of numbers -> [[x1], ...]; nested lists
    stay as they are."""
    value = as_number(value)
    if is_number(value):
        return [[value]]
    if isinstance(value, list) and all(is_number(as_number(v)) for v in value):
        return [[as_number(v)] for v in value]
    if isinstance(value, list) and all(isinstance(v, list) for v in value):
        return value
    raise ScenarioError(
        f"{path}: expected a number, a list of N numbers or N lists of n"
        f" numbers, got {show(value)}"
    )


def _normalise_loss(value):
    """One probability p -> [[p]] (every link); an N×N matrix stays."""
    number = as_number(value)
    if is_number(number):
        return [[number]]
    if value is None or (isinstance(value, list) and all(isinstance(row, list) for row in value)):
        return value
    raise ScenarioError(
        "communication.loss: expected a probability (one number for every link) or an N×N matrix"
        f" of probabilities (row the sender, column the receiver), got {show(value)}")


def _uniform_jitter(value) -> list[float]:
    """`communication.jitter: J` -> J + 1 equal probabilities of 0 ... J
    extra periods."""
    value = as_number(value)
    if not (is_number(value) and is_finite(value) and value == int(value)
            and 0 <= value <= MAX_JITTER_PERIODS):
        raise ScenarioError(
            f"communication.jitter: expected a whole number of periods J (0 ... {MAX_JITTER_PERIODS})"
            f" or a list of probabilities of 0, 1, ... extra periods, got {show(value)}")
    return [1.0 / (int(value) + 1)] * (int(value) + 1)


def _normalise(raw: dict) -> dict:
    """The raw data with the short forms written out (a copy of the
    sections it changes; `raw` is left as it is)."""
    raw = dict(raw)
    if isinstance(raw.get("gains"), dict):
        gains = raw["gains"] = dict(raw["gains"])
        for key in field_types(Gains):
            if key in gains:
                gains[key] = _normalise_gain(gains[key], f"gains.{key}")
    if isinstance(raw.get("communication"), dict):
        comm = raw["communication"] = dict(raw["communication"])
        if "loss" in comm:
            comm["loss"] = _normalise_loss(comm["loss"])
        if "jitter" in comm and not isinstance(comm["jitter"], list | None):
            comm["jitter"] = _uniform_jitter(comm["jitter"])
    if isinstance(raw.get("trajectory"), dict):
        raw["trajectory"] = {key: [as_number(value)] if is_number(as_number(value)) else value
                             for key, value in raw["trajectory"].items()}
    return raw


def apply_overrides(raw: dict, overrides: dict[str, typing.Any]) -> dict:
    """Sets `overrides` (key path -> YAML value) in a copy of raw scenario
    data (the mappings on each path are copied, the rest is shared with
    `raw`: treat both as read-only).  Unknown paths, data that is not a
    mapping where a path goes through, and a uniform `communication.delay`
    on a scenario with `communication.link_delays` raise ScenarioError."""
    if not isinstance(raw, dict):
        raise ScenarioError(f"expected a mapping of keys at the top level, got {show(raw)}")
    raw = dict(raw)
    valid = known_paths()
    for path, value in overrides.items():
        if path not in valid and not any(p.startswith(path + ".") for p in valid):
            raise ScenarioError(
                f"{path}: unknown key path (e.g. communication.delay,"
                f" gains.lambda, network.weights)"
            )
        _set_path(raw, path, value)
    if "communication.delay" in overrides and raw["communication"].get("link_delays") is not None:
        raise ScenarioError(
            "communication.delay: a uniform delay (--delay, --compare-delays, a delay sweep) does"
            " not apply to a scenario with communication.link_delays, which set every link's delay;"
            " change link_delays instead, or drop them with --set communication.link_delays=null")
    return raw


def _set_path(raw: dict, path: str, value) -> None:
    """`raw[a][b]... = value` for `path` "a.b...", copying each mapping on
    the way (an absent or empty section becomes a new mapping)."""
    *parents, leaf = path.split(".")
    node = raw
    for depth, part in enumerate(parents):
        child = node.get(part)
        if child is None:
            child = {}
        if not isinstance(child, dict):
            raise ScenarioError(f"{'.'.join(parents[:depth + 1])}: expected a mapping of keys,"
                                f" got {show(child)} (setting {path})")
        node[part] = node = dict(child)
    node[leaf] = value


def scenario_from_dict(raw: dict, *, origin: str = "<scenario>", base_dir: str = ".") -> Scenario:
    """Builds (`construct`) and validates a Scenario from raw YAML data (a
    dict), as `load_scenario` does from a file's.  `origin` (the file, or a
    label) starts every message and becomes `Scenario.source`."""
    try:
        if not isinstance(raw, dict):
            raise ScenarioError(f"expected a mapping of keys at the top level, got {show(raw)}")
        scenario = construct(Scenario, _normalise(raw))
        if not scenario.name:
            scenario.name = Path(origin).stem
        scenario.base_dir = str(base_dir)
        scenario.source = str(origin)
        validate(scenario)
    except ScenarioError as e:
        raise ScenarioError(f"{origin}: {e}") from None
    return scenario


class _UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's SafeLoader (as `pydrake.common.yaml.yaml_load` uses) that
    refuses a key given twice in one mapping instead of keeping the later."""

    def construct_mapping(self, node, deep=False):
        first_line = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=True)
            line = key_node.start_mark.line + 1
            try:
                seen = first_line.setdefault(key, line)
            except TypeError:           # an unhashable key: SafeLoader's own error follows
                continue
            if seen != line:
                raise ScenarioError(f"line {line}: duplicate key '{key}' (first at line {seen});"
                                    " YAML would silently keep the later one: remove one")
        return super().construct_mapping(node, deep=deep)


def read_raw(path: str | Path) -> dict:
    """The raw YAML data of a scenario file: ScenarioError for a missing
    file, a directory, a YAML syntax error or a duplicate key.  Top-level
    keys starting with `_` (YAML anchors, templates) are dropped, as
    `pydrake.common.yaml.yaml_load` does."""
    path = Path(path)
    if path.is_dir():
        raise ScenarioError(f"{path}: is a directory, not a scenario file (give a .yaml file)")
    if not path.is_file():
        raise ScenarioError(f"{path}: no such scenario file")
    try:
        raw = yaml.load(path.read_text(encoding="utf-8"), Loader=_UniqueKeyLoader)
    except ScenarioError as e:
        raise ScenarioError(f"{path}: {e}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"{path}: cannot read the file: {e}") from None
    except yaml.YAMLError as e:
        message = " ".join(str(e).split())
        raise ScenarioError(f"{path}: YAML syntax error: {message}") from None
    if isinstance(raw, dict):
        raw = {k: v for k, v in raw.items() if not (isinstance(k, str) and k.startswith("_"))}
    return raw if raw is not None else {}


def load_scenario(
    path: str | Path, *, overrides: dict[str, typing.Any] | None = None
) -> Scenario:
    """Loads, overrides (key path -> value) and validates a scenario file."""
    path = Path(path)
    raw = read_raw(path)
    if overrides:
        try:
            raw = apply_overrides(raw, overrides)
        except ScenarioError as e:
            raise ScenarioError(f"{path}: {e}") from None
    return scenario_from_dict(raw, origin=str(path), base_dir=path.parent)


def scenario_to_dict(scenario: Scenario) -> dict:
    """The scenario as YAML-ready data under the file's key names
    (`construct`'s inverse: `scenario_from_dict(scenario_to_dict(s))` is
    `s`)."""
    return _to_data(scenario)


def _to_data(value):
    if dataclasses.is_dataclass(value):
        return {key: _to_data(getattr(value, name))
                for key, (name, _) in yaml_fields(type(value)).items()}
    if isinstance(value, list):
        nested = value and (isinstance(value[0], list) or dataclasses.is_dataclass(value[0]))
        return [_to_data(item) for item in value] if nested else list(value)
    return value


def with_overrides(scenario: Scenario, overrides: dict[str, typing.Any]) -> Scenario:
    """A validated copy of `scenario` with key paths overridden (messages
    name the scenario's file)."""
    origin = scenario.source or scenario.name
    try:
        raw = apply_overrides(scenario_to_dict(scenario), overrides)
    except ScenarioError as e:
        raise ScenarioError(f"{origin}: {e}") from None
    return scenario_from_dict(raw, origin=origin, base_dir=scenario.base_dir)
