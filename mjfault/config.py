"""Scenario files: TOML shipped in ``mjfault/scenarios``, validated on load.

A scenario is a plain dict after validation (so ``--set`` overrides can be
applied to the raw TOML and validated exactly like the file). The sections
that belong to other layers (``faults``, ``observers``, ``controller``) are
checked structurally here and in depth by the objects built from them, which
raise :class:`ConfigError` with the same ``where`` prefix.

Top-level keys
--------------
name, description : str
plant : str, one of ``mjfault.plants.PLANT_NAMES``
plant_options : table of the plant class's keyword options (e.g. bicycle_car's
    vehicle, speed, mu, road); sub-tables ``mujoco`` / ``nominal`` hold the
    options of one plant kind only (``plant_options_for``)
duration : float > 0 [s]
physics_dt : float > 0 [s]
control_dt : float, an integer multiple of physics_dt [s]
seed : int >= 0 (default seed of the run; ``--seed`` overrides)
initial_state : list of floats, one per plant state (default: the model keyframe),
    or a table state name -> value (the rest at the operating point; a plant
    may accept its paper's state names, e.g. uav_longitudinal's airspeed,
    alpha, pitch_rate, pitch, so that one table serves both plants)
controller : table (see ``mjfault.control``)
observers : array of tables (see the plant module's observer factories)
faults : array of tables (see ``mjfault.faults``)
disturbances : array of tables (see ``mjfault.disturbances``): exogenous
    signals such as seed 003's exosystem (4), and how each reaches each plant
metrics : table (see ``mjfault.metrics``)
ftc : str or bool, the fault-tolerant control mode the controller applies
    (``mjfault.control.FTC_MODES``: each controller accepts its own; seed
    001's lane keeping is switched with true/false; default "none")
"""

from __future__ import annotations

import copy
import math
import tomllib
from importlib.resources import files
from pathlib import Path
from typing import Any

from mjfault.errors import ConfigError
from mjfault.metrics import validate_config as validate_metrics_config

_TOP_LEVEL = {
    "name": str,
    "description": str,
    "plant": str,
    "plant_options": dict,
    "duration": float,
    "physics_dt": float,
    "control_dt": float,
    "seed": int,
    "initial_state": (list, dict),
    "controller": dict,
    "observers": list,
    "faults": list,
    "disturbances": list,
    "metrics": dict,
    "ftc": (str, bool),
}
_REQUIRED = ("name", "description", "plant", "duration", "physics_dt", "control_dt")


def plant_options_for(scenario: dict, plant_kind: str) -> dict:
    """The keyword options of ``make_plant`` for one plant kind: the shared
    entries of ``plant_options`` updated with its ``mujoco`` / ``nominal`` table."""
    options = dict(scenario.get("plant_options", {}))
    per_kind = {k: options.pop(k) for k in ("mujoco", "nominal") if k in options}
    for kind, table in per_kind.items():
        if not isinstance(table, dict):
            raise ConfigError(f"key 'plant_options.{kind}' = {table!r}: expected a table of options")
    options.update(per_kind.get(plant_kind, {}))
    return options


def scenario_dir() -> Path:
    return Path(str(files("mjfault.scenarios")))


def scenario_names() -> list[str]:
    return sorted(p.stem for p in scenario_dir().glob("*.toml"))


def scenario_path(name: str) -> Path:
    """A shipped scenario by name, or a path to a TOML file."""
    candidate = Path(name)
    if candidate.suffix == ".toml" and candidate.is_file():
        return candidate
    path = scenario_dir() / f"{name}.toml"
    if not path.is_file():
        raise ConfigError(
            f"unknown scenario {name!r}; available: {', '.join(scenario_names())} "
            "(or a path to a .toml file)"
        )
    return path


def load_scenario(name: str, overrides: list[str] = ()) -> dict[str, Any]:
    """Read, override (``KEY=VALUE`` dotted TOML paths) and validate a scenario."""
    path = scenario_path(name)
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    for item in overrides:
        apply_override(raw, item, where=f"{path.name} (--set {item})")
    return validate_scenario(raw, where=path.name)


def parse_override_value(text: str) -> Any:
    """A ``--set`` value is a TOML value; a bare word is taken as a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_override(raw: dict, item: str, where: str) -> None:
    key, sep, text = item.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"{where}: expected KEY=VALUE, got {item!r}")
    parts = key.strip().split(".")
    node: Any = raw
    for depth, part in enumerate(parts[:-1]):
        node = _child(node, part, ".".join(parts[: depth + 1]), where)
    last = parts[-1]
    value = parse_override_value(text.strip())
    if isinstance(node, list):
        index = _index(node, last, key, where)
        node[index] = value
    elif isinstance(node, dict):
        node[last] = value  # unknown keys are caught by validation, like in the file
    else:
        raise ConfigError(f"{where}: {key!r}: {'.'.join(parts[:-1])} is not a table")


def _child(node: Any, part: str, path: str, where: str) -> Any:
    if isinstance(node, list):
        return node[_index(node, part, path, where)]
    if isinstance(node, dict):
        if part not in node:
            node[part] = {}
        return node[part]
    raise ConfigError(f"{where}: {path!r} is not a table or an array")


def _index(node: list, part: str, path: str, where: str) -> int:
    if not part.isdigit() or int(part) >= len(node):
        raise ConfigError(
            f"{where}: {path!r}: array index must be 0..{len(node) - 1}, got {part!r}"
        )
    return int(part)


def _check_type(value: Any, expected, key: str, where: str) -> Any:
    if isinstance(expected, tuple):  # one of several container types
        if not isinstance(value, expected):
            raise ConfigError(f"{where}: key {key!r} = {value!r}: expected "
                              f"{' or '.join(e.__name__ for e in expected)}")
        return value
    if isinstance(value, bool) and expected is not bool:
        raise ConfigError(f"{where}: key {key!r} = {value!r}: expected {expected.__name__}")
    if expected is float and isinstance(value, int):
        value = float(value)
    if not isinstance(value, expected):
        raise ConfigError(
            f"{where}: key {key!r} = {value!r}: expected {expected.__name__}"
        )
    if expected is float and not math.isfinite(value):
        raise ConfigError(f"{where}: key {key!r} = {value!r}: must be finite")
    return value


def validate_scenario(raw: dict[str, Any], where: str) -> dict[str, Any]:
    from mjfault.plants import PLANT_NAMES

    scenario = copy.deepcopy(raw)
    unknown = sorted(set(scenario) - set(_TOP_LEVEL))
    if unknown:
        raise ConfigError(
            f"{where}: unknown key {unknown[0]!r}; allowed: {', '.join(sorted(_TOP_LEVEL))}"
        )
    for key in _REQUIRED:
        if key not in scenario:
            raise ConfigError(f"{where}: missing required key {key!r}")
    for key, expected in _TOP_LEVEL.items():
        if key in scenario:
            scenario[key] = _check_type(scenario[key], expected, key, where)
    if scenario["plant"] not in PLANT_NAMES:
        raise ConfigError(
            f"{where}: key 'plant' = {scenario['plant']!r}; allowed: {', '.join(PLANT_NAMES)}"
        )
    for key in ("duration", "physics_dt", "control_dt"):
        if scenario[key] <= 0:
            raise ConfigError(f"{where}: key {key!r} = {scenario[key]!r}: must be > 0")
    ratio = scenario["control_dt"] / scenario["physics_dt"]
    if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
        raise ConfigError(
            f"{where}: key 'control_dt' = {scenario['control_dt']!r}: must be an integer "
            f"multiple (>= 1) of physics_dt = {scenario['physics_dt']!r}"
        )
    steps = scenario["duration"] / scenario["control_dt"]
    if round(steps) < 1 or abs(steps - round(steps)) > 1e-9 * steps:
        raise ConfigError(
            f"{where}: key 'duration' = {scenario['duration']!r}: must be a positive integer "
            f"multiple of control_dt = {scenario['control_dt']!r}"
        )
    if "ftc" in scenario:
        from mjfault.control import FTC_MODES

        if scenario["ftc"] not in FTC_MODES:
            raise ConfigError(f"{where}: key 'ftc' = {scenario['ftc']!r}; allowed: "
                              f"{', '.join(str(m).lower() if isinstance(m, bool) else m for m in FTC_MODES)}")
    if scenario.get("seed", 0) < 0:
        raise ConfigError(f"{where}: key 'seed' = {scenario['seed']!r}: must be >= 0")
    scenario.setdefault("seed", 0)
    scenario.setdefault("controller", {"kind": "none"})
    scenario.setdefault("observers", [])
    scenario.setdefault("faults", [])
    scenario.setdefault("disturbances", [])
    from mjfault.disturbances import validate_disturbances

    validate_disturbances(scenario["disturbances"], where)
    scenario["metrics"] = validate_metrics_config(
        scenario.get("metrics", {}), f"{where}: metrics", duration=scenario["duration"]
    )
    if isinstance(scenario.get("initial_state"), dict):
        for k, v in scenario["initial_state"].items():
            scenario["initial_state"][k] = _check_type(v, float, f"initial_state.{k}", where)
    elif "initial_state" in scenario:
        for i, v in enumerate(scenario["initial_state"]):
            _check_type(v, float, f"initial_state[{i}]", where)
        scenario["initial_state"] = [float(v) for v in scenario["initial_state"]]
    for i, table in enumerate(scenario["faults"]):
        if not isinstance(table, dict):
            raise ConfigError(f"{where}: faults[{i}] must be a table, got {table!r}")
    for i, table in enumerate(scenario["observers"]):
        if not isinstance(table, dict):
            raise ConfigError(f"{where}: observers[{i}] must be a table, got {table!r}")
    scenario["_where"] = where
    return scenario
