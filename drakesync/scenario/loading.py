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

import copy
import dataclasses
import typing
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_dump, yaml_load_typed

from drakesync.errors import ScenarioError
from drakesync.scenario.checks import validate
from drakesync.scenario.schema import (
    MAX_JITTER_PERIODS,
    Scenario,
    as_number,
    field_types,
    is_finite,
    is_number,
    known_paths,
    optional_of,
    show,
    yaml_key,
)

# The schema stores every gain as a nested list; `_GAIN_KEYS` are normalised
# on the way in (one number -> [[x]], N numbers -> [[x1], ..., [xN]]).
_GAIN_KEYS = ("kp", "kd", "lambda")


# Keys that must be present in the file (key path -> hint).
_REQUIRED = {
    "robots": "a list of robots, each with name and q0",
    "gains.kp": "a number, N numbers or N lists of n numbers",
    "gains.kd": "a number, N numbers or N lists of n numbers",
    "network.weights": "the N×N coupling matrix K (K_ij > 0: robot i listens to robot j)",
}


def _conform(value, schema, path: str):
    """Checks raw YAML data against a schema type, raising ScenarioError with
    the key path of the first mismatch; returns the data with numbers written
    as text (`1e-4`) turned into numbers."""
    optional = optional_of(schema)
    if optional is not None:
        return None if value is None else _conform(value, optional, path)
    if dataclasses.is_dataclass(schema):
        return _conform_mapping(value, schema, path)
    if typing.get_origin(schema) is list:
        (item_schema,) = typing.get_args(schema)
        if not isinstance(value, list):
            raise ScenarioError(f"{path or 'the file'}: expected a list, got {show(value)}")
        return [_conform(item, item_schema, f"{path}[{k}]") for k, item in enumerate(value)]
    return _conform_scalar(value, schema, path or "the file")


def _conform_mapping(value, schema, path: str) -> dict:
    if not isinstance(value, dict):
        raise ScenarioError(f"{path or 'the file'}: expected a mapping of keys, got {show(value)}")
    known = field_types(schema)
    prefix = f"{path}." if path else ""
    for key in value:
        if key not in known:
            raise ScenarioError(f"{prefix}{key}: unknown key (known here: {', '.join(known)})")
    return {key: _conform(item, known[key], f"{prefix}{key}") for key, item in value.items()}


def _conform_scalar(value, schema, where: str):
    if schema is float:
        value = as_number(value)
        if not is_number(value):
            raise ScenarioError(f"{where}: expected a number, got {show(value)}")
        if not is_finite(value):
            raise ScenarioError(f"{where}: must be finite, got {show(value)}")
        return value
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
    return value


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
    """Brings the raw YAML data to the schema's shapes (see module doc)."""
    raw = copy.deepcopy(raw)
    gains = raw.get("gains")
    if isinstance(gains, dict):
        for key in _GAIN_KEYS:
            if key in gains:
                gains[key] = _normalise_gain(gains[key], f"gains.{key}")
    communication = raw.get("communication")
    if isinstance(communication, dict):
        if is_number(as_number(communication.get("loss"))):
            communication["loss"] = [[as_number(communication["loss"])]]
        if "jitter" in communication and not isinstance(communication["jitter"], list | None):
            communication["jitter"] = _uniform_jitter(communication["jitter"])
    trajectory = raw.get("trajectory")
    if isinstance(trajectory, dict):
        for key, value in trajectory.items():
            if is_number(as_number(value)):
                trajectory[key] = [as_number(value)]
    return raw


def _check_required(raw: dict) -> None:
    """Every key of `_REQUIRED` is present, under sections that are mappings."""
    for path, hint in _REQUIRED.items():
        node, schema, walked = raw, Scenario, []
        for part in path.split("."):
            if not isinstance(node, dict):
                keys = ", ".join(field_types(schema))
                raise ScenarioError(f"{'.'.join(walked)}: expected a mapping with {keys},"
                                    f" got {show(node)}")
            if part not in node:
                raise ScenarioError(f"{path}: missing key ({hint})")
            node, schema = node[part], field_types(schema)[part]
            walked.append(part)


def apply_overrides(raw: dict, overrides: dict[str, typing.Any]) -> dict:
    """Sets `overrides` (key path -> YAML value) in a copy of raw scenario
    data.  Unknown paths, data that is not a mapping where a path goes
    through, and a uniform `communication.delay` on a scenario with
    `communication.link_delays` raise ScenarioError."""
    if not isinstance(raw, dict):
        raise ScenarioError(f"expected a mapping of keys at the top level, got {show(raw)}")
    raw = copy.deepcopy(raw)
    valid = known_paths()
    for path, value in overrides.items():
        if path not in valid and not any(p.startswith(path + ".") for p in valid):
            raise ScenarioError(
                f"{path}: unknown key path (e.g. communication.delay,"
                f" gains.lambda, network.weights)"
            )
        *parents, leaf = path.split(".")
        node = raw
        for depth, part in enumerate(parents):
            if node.get(part) is None:
                node[part] = {}
            node = node[part]
            if not isinstance(node, dict):
                raise ScenarioError(f"{'.'.join(parents[:depth + 1])}: expected a mapping of keys,"
                                    f" got {show(node)} (setting {path})")
        node[leaf] = value
    if "communication.delay" in overrides and raw["communication"].get("link_delays") is not None:
        raise ScenarioError(
            "communication.delay: a uniform delay (--delay, --compare-delays, a delay sweep) does"
            " not apply to a scenario with communication.link_delays, which set every link's delay;"
            " change link_delays instead, or drop them with --set communication.link_delays=null")
    return raw


def _build(schema, data):
    """An instance of `schema` from data that `_conform` has checked."""
    if dataclasses.is_dataclass(schema):
        types_ = {f.name: t for f, t in zip(dataclasses.fields(schema),
                                            typing.get_type_hints(schema).values())}
        return schema(**{name: _build(types_[name], data[yaml_key(name)])
                         for name in types_ if yaml_key(name) in data})
    optional = optional_of(schema)
    if optional is not None:
        return None if data is None else _build(optional, data)
    if typing.get_origin(schema) is list:
        (item_schema,) = typing.get_args(schema)
        return [_build(item_schema, item) for item in data]
    return float(data) if schema is float else data


def _typed(raw: dict, *, via_yaml: bool) -> Scenario:
    """A Scenario from raw data: through `yaml_load_typed` (scenario files),
    or built directly from the checked data (scenarios made in memory, where
    a YAML round trip of an N×N matrix costs minutes for N = 1000)."""
    data = _conform(_normalise(raw), Scenario, "")
    if not via_yaml:
        return _build(Scenario, data)
    gains = data.get("gains", {})
    if "lambda" in gains:
        gains["lam"] = gains.pop("lambda")
    try:
        return yaml_load_typed(schema=Scenario, data=yaml_dump(data))
    except (RuntimeError, ValueError, TypeError) as e:
        raise ScenarioError(str(e).splitlines()[0]) from None


def scenario_from_dict(
    raw: dict, *, origin: str = "<scenario>", base_dir: str = ".", via_yaml: bool = False
) -> Scenario:
    """Builds and validates a Scenario from raw YAML data (a dict);
    `via_yaml` loads it with `yaml_load_typed` (as scenario files are).
    `origin` (the file, or a label) starts every message and becomes
    `Scenario.source`."""
    try:
        if not isinstance(raw, dict):
            raise ScenarioError(f"expected a mapping of keys at the top level, got {show(raw)}")
        _check_required(raw)
        scenario = _typed(raw, via_yaml=via_yaml)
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
    return scenario_from_dict(raw, origin=str(path), base_dir=path.parent, via_yaml=True)


def scenario_to_dict(scenario: Scenario) -> dict:
    """The scenario as YAML-ready data (the file's key names)."""
    data = dataclasses.asdict(scenario)
    data.pop("base_dir")
    data.pop("source")
    data["gains"]["lambda"] = data["gains"].pop("lam")
    return data


def with_overrides(scenario: Scenario, overrides: dict[str, typing.Any]) -> Scenario:
    """A validated copy of `scenario` with key paths overridden (messages
    name the scenario's file)."""
    origin = scenario.source or scenario.name
    try:
        raw = apply_overrides(scenario_to_dict(scenario), overrides)
    except ScenarioError as e:
        raise ScenarioError(f"{origin}: {e}") from None
    return scenario_from_dict(raw, origin=origin, base_dir=scenario.base_dir)
