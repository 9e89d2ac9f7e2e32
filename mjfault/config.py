"""Scenario files: TOML shipped in ``mjfault/scenarios``, validated on load.

A scenario is a plain dict after validation (so ``--set`` overrides can be
applied to the raw TOML and validated exactly like the file). The sections
that belong to other layers (``faults``, ``observers``, ``controller``) are
checked structurally here and in depth by the objects built from them, which
raise :class:`ConfigError` with the same ``where`` prefix.

Top-level keys
--------------
name, description : str
plant : str, one of ``mjfault.plants.plant_names()``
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
envelope : table (see ``mjfault.envelope``): the operating envelope; a run that leaves it
    stops with status ``lost_control``
thresholds : "scenario" (default: each detection entry's own), "calibrated" (the file shipped
    for the scenario), the path of a thresholds file (``mjfault calibrate``; relative to the
    scenario file) or a table {file, rule, far}: the detection thresholds, and the levels at
    which the run is scored at matched false-alarm rates (``mjfault.calibration``)
ftc : str or bool, the fault-tolerant control mode the controller applies
    (``mjfault.control.FTC_MODES``: each controller accepts its own; seed
    001's lane keeping is switched with true/false; default "none")
"""

from __future__ import annotations

import copy
import math
import os
import re
import tomllib
from importlib.resources import files
from pathlib import Path
from collections.abc import Mapping
from typing import Any

from mjfault.errors import ConfigError
from mjfault.kinds import PLANT_KINDS
from mjfault.limits import (MAX_CONTROL_STEPS, MAX_PHYSICS_STEPS, MAX_SEED, MAX_TOML_BYTES,
                            MAX_TOML_DEPTH)
from mjfault.metrics_config import validate_config as validate_metrics_config
from mjfault.spec import is_number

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
    "mismatch": dict,
    "envelope": dict,
    "thresholds": (str, dict),
}
_REQUIRED = ("name", "description", "plant", "duration", "physics_dt", "control_dt")
_NAME_MAX = 100
_NAME = re.compile(rf"[A-Za-z0-9][A-Za-z0-9_.-]{{0,{_NAME_MAX - 1}}}")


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


class _NotToml(ConfigError):
    """Text that is not TOML at all (a ``--set`` value then is a bare word)."""


def _parse_toml(text: str, where: str) -> dict:
    """tomllib with the project's limits: size and nesting are checked first (deeply nested
    input makes tomllib recurse until RecursionError)."""
    if len(text) > MAX_TOML_BYTES:
        raise ConfigError(f"{where}: {len(text)} characters; allowed: at most {MAX_TOML_BYTES}")
    depth = best = 0
    in_string, in_comment = None, False
    for ch in text:  # brackets outside strings and comments bound the nesting depth
        if in_comment:
            in_comment = ch != "\n"
        elif in_string:
            if ch == in_string or ch == "\n":
                in_string = None
        elif ch in "\"'":
            in_string = ch
        elif ch == "#":
            in_comment = True
        elif ch in "[{":
            depth += 1
            best = max(best, depth)
        elif ch in "]}":
            depth = max(depth - 1, 0)
    if best > MAX_TOML_DEPTH:
        raise ConfigError(f"{where}: arrays or tables nested {best} deep; allowed: at most "
                          f"{MAX_TOML_DEPTH}")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _NotToml(f"{where}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{where}: nested too deeply; allowed: at most {MAX_TOML_DEPTH} levels") from None
    # dotted keys and headers ([a.a.a...]) nest without brackets: measure the result too
    # (deeply nested data makes every later deepcopy or walk recurse until RecursionError)
    stack = [(data, 0)]
    while stack:
        value, level = stack.pop()
        if level > MAX_TOML_DEPTH:
            raise ConfigError(f"{where}: tables or arrays nested more than {MAX_TOML_DEPTH} deep; "
                              f"allowed: at most {MAX_TOML_DEPTH}")
        children = value.values() if isinstance(value, dict) else value if isinstance(value, list) else ()
        stack.extend((child, level + 1) for child in children)
    return data


def read_toml(path: Path) -> dict:
    """A user's TOML file: a regular file (a FIFO would block, a device never end), UTF-8 (as
    TOML requires), within the limits, or one ConfigError."""
    import stat

    try:
        with open(path, "rb", opener=lambda p, flags: os.open(p, flags | os.O_NONBLOCK)) as f:
            if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
                raise ConfigError(f"{path}: not a regular file; allowed: a TOML file")
            data = f.read(MAX_TOML_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if len(data) > MAX_TOML_BYTES:
        raise ConfigError(f"{path}: {len(data)} bytes; allowed: at most {MAX_TOML_BYTES}")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 (byte {exc.start}: {data[exc.start:exc.start + 1]!r}); "
                          "TOML files are UTF-8") from None
    return _parse_toml(text, str(path))


def load_scenario(name: str, overrides: list[str] = (), *, duration: float | None = None,
                  values: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Read, override (``KEY=VALUE`` dotted TOML paths) and validate a scenario.

    ``values``: more overrides as dotted path -> Python value (a sweep's cells), applied after
    ``overrides``.

    ``duration`` (benchmarks, quick looks): run that long. A run shorter than the file's, by
    this argument or by an override of ``duration``, has every metrics window and tracking
    period clipped to it (those that fall outside dropped); ``scenario["_clipped"]`` lists
    what was clipped, one line each, for the caller to say.
    """
    path = scenario_path(name)
    raw = read_toml(path)
    own = raw.get("duration")
    for item in overrides:
        shown = item if len(item) <= 80 else item[:77] + "..."
        apply_override(raw, item, where=f"{path.name} (--set {shown})")
    for key, value in (values or {}).items():
        set_path(raw, key, copy.deepcopy(value), where=f"{path.name} ({key} = {value!r})")
    if duration is not None:
        if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not (
                math.isfinite(duration) and duration > 0):
            raise ConfigError(f"{path.name}: duration = {duration!r}; allowed: a finite number > 0 [s]")
        raw["duration"] = float(duration)
    _check_integers(raw, path.name)
    clipped = []
    new = raw.get("duration")
    if (is_number(new) and is_number(own) and math.isfinite(new) and new > 0 and new < own):
        clipped = _clip_windows(raw, float(new))
    scenario = validate_scenario(raw, where=path.name)
    if clipped:
        scenario["_clipped"] = clipped
    if path.parent != scenario_dir():  # a file of one's own: what it names is relative to it
        scenario["_dir"] = str(path.parent.resolve())
    return scenario


INT64 = (-2**63, 2**63 - 1)


def _check_integers(raw, where: str) -> None:
    """Every integer of a scenario within TOML's 64-bit range (Python and --set values are not
    bounded; beyond a double's range they would overflow far from the key)."""
    stack = [(raw, "")]
    while stack:
        value, key = stack.pop()
        if isinstance(value, dict):
            stack.extend((v, f"{key}.{k}" if key else str(k)) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend((v, f"{key}[{i}]") for i, v in enumerate(value))
        elif isinstance(value, int) and not isinstance(value, bool) and not INT64[0] <= value <= INT64[1]:
            text = str(value)
            raise ConfigError(f"{where}: key {key!r} = {text[:20]}...{text[-4:]} ({len(text)} digits); allowed: "
                              "an integer of TOML's 64-bit range (-2**63 .. 2**63-1), or a float")


def _clip_windows(raw: dict, duration: float) -> list[str]:
    """Every [t0, t1] of the raw [metrics] table clipped to [0, duration]; one line per window
    changed or dropped."""
    said: list[str] = []
    metrics = raw.get("metrics")
    if not isinstance(metrics, dict):
        return said

    def clip(w, key):
        if isinstance(w, list) and len(w) == 2 and all(is_number(v) for v in w):
            t0, t1 = max(0.0, float(w[0])), min(duration, float(w[1]))
            if t0 > t1:
                said.append(f"{key} = {w} dropped (outside the run's {duration:g} s)")
                return None
            if [t0, t1] != [float(w[0]), float(w[1])]:
                said.append(f"{key} = {w} clipped to [{t0:g}, {t1:g}]")
            return [t0, t1]
        return w

    if "window" in metrics:
        window = clip(metrics["window"], "metrics.window")
        metrics["window"] = window if window is not None else [0.0, duration]
    for key in ("fault_windows", "disturbance_windows"):
        table = metrics.get(key)
        if isinstance(table, dict):
            metrics[key] = {k: c for k, v in table.items() if (c := clip(v, f"metrics.{key}.{k}")) is not None}
    table = metrics.get("output_windows")
    if isinstance(table, dict):
        out = {}
        for k, v in table.items():
            many = isinstance(v, list) and v and all(isinstance(x, list) for x in v)
            kept = [c for i, w in enumerate(v if many else [v])
                    if (c := clip(w, f"metrics.output_windows.{k}" + (f"[{i}]" if many else ""))) is not None]
            if kept:
                out[k] = kept
        metrics["output_windows"] = out
    tracking = metrics.get("tracking")
    if isinstance(tracking, dict) and isinstance(tracking.get("periods"), list):
        tracking["periods"] = [c for i, w in enumerate(tracking["periods"])
                               if (c := clip(w, f"metrics.tracking.periods[{i}]")) is not None]
        if not tracking["periods"]:
            metrics.pop("tracking")
            said.append("metrics.tracking dropped (no period left in the run)")
    return said


def parse_override_value(text: str, where: str = "--set") -> Any:
    """A ``--set`` value is a TOML value; a bare word is taken as a string."""
    try:
        return _parse_toml(f"v = {text}", where)["v"]
    except _NotToml:  # (a value beyond the limits is still an error)
        return text


def apply_override(raw: dict, item: str, where: str) -> None:
    key, sep, text = item.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"{where}: expected KEY=VALUE, got {item!r}")
    set_path(raw, key.strip(), parse_override_value(text.strip(), where), where)


def set_path(raw: dict, key: str, value: Any, where: str) -> None:
    """``raw[key] = value`` along a dotted path (``observers.0.delta``); tables on the way are
    made, array indices must exist, but an index may be one past the end: that appends
    (``faults.3={...}`` after three faults adds a fourth, as does ``faults.3.name=...``, whose
    table the next keys of ``faults.3`` fill). What the value may be is the validation's
    business."""
    parts = key.split(".")
    if not all(parts):
        raise ConfigError(f"{where}: {key!r} is not a dotted path of keys")
    node: Any = raw
    for depth, part in enumerate(parts[:-1]):
        node = _child(node, part, ".".join(parts[: depth + 1]), where)
    last = parts[-1]
    if isinstance(node, list):
        if last.isdigit() and int(last) == len(node):
            node.append(value)
            return
        index = _index(node, last, key, where, append=True)
        node[index] = value
    elif isinstance(node, dict):
        node[last] = value  # unknown keys are caught by validation, like in the file
    else:
        raise ConfigError(f"{where}: {key!r}: {'.'.join(parts[:-1])} is not a table")


def _child(node: Any, part: str, path: str, where: str) -> Any:
    if isinstance(node, list):
        if part.isdigit() and int(part) == len(node):  # a new element, its keys set one by one
            node.append({})
            return node[-1]
        return node[_index(node, part, path, where, append=True)]
    if isinstance(node, dict):
        if part not in node:
            node[part] = {}
        return node[part]
    raise ConfigError(f"{where}: {path!r} is not a table or an array")


def _index(node: list, part: str, path: str, where: str, append: bool = False) -> int:
    if not part.isdigit() or int(part) >= len(node):
        allowed = f"0..{len(node) - 1}" + (f", or {len(node)} to append" if append else "")
        raise ConfigError(f"{where}: {path!r}: array index must be {allowed}, got {part!r}")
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
        try:
            value = float(value)
        except OverflowError:  # an integer beyond a double's range
            raise ConfigError(f"{where}: key {key!r} = {str(value)[:30]}... ({len(str(value))} digits): "
                              "beyond a double's range; allowed: a finite number") from None
    if not isinstance(value, expected):
        raise ConfigError(
            f"{where}: key {key!r} = {value!r}: expected {expected.__name__}"
        )
    if expected is float and not math.isfinite(value):
        raise ConfigError(f"{where}: key {key!r} = {value!r}: must be finite")
    return value


def _not_ftc_modes(modes: list) -> tuple[list, str]:
    """The entries of ``modes`` that no registered controller takes (true/false only as
    booleans, not 1/0), and the allowed modes as a message lists them."""
    from mjfault.control import ftc_modes
    from mjfault.kinds import mode_label

    allowed = ftc_modes()
    bad = [m for m in modes if m not in allowed
           or (isinstance(m, bool) and not any(x is m for x in allowed))]
    return bad, ", ".join(mode_label(m) for m in allowed)


def validate_scenario(raw: dict[str, Any], where: str) -> dict[str, Any]:
    from mjfault.plants import plant_names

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
    name = scenario["name"]
    if not _NAME.fullmatch(name):
        raise ConfigError(f"{where}: key 'name' = {name!r}; allowed: 1-{_NAME_MAX} letters, digits, "
                          "'_', '-', '.', starting with a letter or digit (it names the output files)")
    if scenario["plant"] not in plant_names():
        raise ConfigError(
            f"{where}: key 'plant' = {scenario['plant']!r}; allowed: {', '.join(plant_names())}"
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
    if not steps <= MAX_CONTROL_STEPS:
        raise ConfigError(
            f"{where}: key 'duration' = {scenario['duration']!r}: {steps:.3g} control steps of "
            f"{scenario['control_dt']!r} s; allowed: at most {MAX_CONTROL_STEPS:.0e}")
    physics = scenario["duration"] / scenario["physics_dt"]
    if not physics <= MAX_PHYSICS_STEPS:
        raise ConfigError(
            f"{where}: key 'physics_dt' = {scenario['physics_dt']!r}: {physics:.3g} physics steps "
            f"over duration {scenario['duration']!r} s; allowed: at most {MAX_PHYSICS_STEPS:.0e}")
    if round(steps) < 1 or abs(steps - round(steps)) > 1e-9 * steps:
        raise ConfigError(
            f"{where}: key 'duration' = {scenario['duration']!r}: must be a positive integer "
            f"multiple of control_dt = {scenario['control_dt']!r}"
        )
    if "ftc" in scenario:
        bad, allowed = _not_ftc_modes([scenario["ftc"]])
        if bad:
            raise ConfigError(f"{where}: key 'ftc' = {scenario['ftc']!r}; allowed: {allowed}")
    if not 0 <= scenario.get("seed", 0) <= MAX_SEED:
        raise ConfigError(f"{where}: key 'seed' = {scenario['seed']!r}; allowed: 0..2**63-1")
    scenario.setdefault("seed", 0)
    scenario.setdefault("controller", {"kind": "none"})
    scenario.setdefault("observers", [])
    scenario.setdefault("faults", [])
    scenario.setdefault("disturbances", [])
    from mjfault.disturbances import validate_disturbances
    from mjfault.mismatch import check_mismatch_table

    if "mismatch" in scenario:  # which knobs exist is the plant's: checked when it is built
        scenario["mismatch"] = check_mismatch_table(scenario["mismatch"], where, PLANT_KINDS)

    if "thresholds" in scenario:
        from mjfault.thresholds import check_selection

        scenario["thresholds"] = check_selection(scenario["thresholds"], where)
    if "envelope" in scenario:
        from mjfault.envelope import validate_envelope

        scenario["envelope"] = validate_envelope(scenario["envelope"], where)
    validate_disturbances(scenario["disturbances"], where)
    scenario["metrics"] = validate_metrics_config(
        scenario.get("metrics", {}), f"{where}: metrics", duration=scenario["duration"]
    )
    if "tracking" in scenario["metrics"]:  # modes the controllers take (a recording is not rerun)
        bad, allowed = _not_ftc_modes(scenario["metrics"]["tracking"]["modes"])
        if bad:
            raise ConfigError(f"{where}: metrics.tracking.modes: {bad[0]!r} is not an FTC mode; "
                              f"allowed: {allowed}")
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
