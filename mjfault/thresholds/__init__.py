"""Calibrated thresholds: the files shipped with mjfault and how a run reads one.

The files are written by ``mjfault calibrate`` (:mod:`mjfault.calibration`, which says what their
guarantees are); one per scenario ships here (``thresholds = "calibrated"``; ``make robustness``
makes them). A scenario selects ``thresholds = "scenario" | "calibrated" | FILE`` or
``{file = FILE, rule = "sample" | "run", far = 0.01}``; :func:`resolve_thresholds` checks the file
(an untrusted input: every key) against the session: the scenario, the mjfault version and each
observer's fingerprint (its table and design hash) must be the calibration's.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path

from mjfault.errors import ConfigError

__all__ = ["FORMAT", "RULES", "check_selection", "file_hash", "load_thresholds", "observer_fingerprint",
           "resolve_thresholds", "shipped_thresholds"]

RULES = ("sample", "run")
FORMAT = "mjfault-thresholds"
MAX_FILE_BYTES = 10_000_000


def observer_fingerprint(spec: dict, observer) -> str:
    """What a calibration is of: the observer's table and its design (hash), not its run."""
    from mjfault.hashing import fingerprint

    design = getattr(getattr(observer, "design", None), "design_hash", None)
    return fingerprint(dict(spec), design)[:16]


def file_hash(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def shipped_thresholds(scenario_name: str) -> Path:
    """The calibration file shipped for a scenario (``thresholds = "calibrated"``)."""
    from importlib.resources import files

    folder = Path(str(files(__name__)))
    path = folder / f"{scenario_name}.json"
    if not path.is_file():
        have = sorted(p.stem for p in folder.glob("*.json"))
        raise ConfigError(f"thresholds = 'calibrated': no shipped calibration for scenario {scenario_name!r}; "
                          f"shipped: {', '.join(have) or 'none'} (or give a file of mjfault calibrate)")
    return path


def load_thresholds(path: str | os.PathLike) -> dict:
    """A thresholds file, checked for its shape (untrusted input: every key)."""
    path = Path(path)
    try:
        if not path.is_file():
            raise ConfigError(f"thresholds file {path}: no such file")
        if path.stat().st_size > MAX_FILE_BYTES:
            raise ConfigError(f"thresholds file {path}: larger than {MAX_FILE_BYTES} bytes")
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as exc:
        raise ConfigError(f"thresholds file {path}: not readable as JSON ({type(exc).__name__})") from None
    where = f"thresholds file {path}"
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ConfigError(f"{where}: not an mjfault thresholds file (format {FORMAT!r})")
    for key, kind in (("scenario", str), ("kinds", dict), ("observers", dict), ("seeds", list),
                      ("mjfault", str)):
        if not isinstance(doc.get(key), kind):
            raise ConfigError(f"{where}: key {key!r} = {str(doc.get(key))[:60]}; allowed: a {kind.__name__}")
    for kind, rules in doc["kinds"].items():
        if not isinstance(rules, dict) or set(rules) - set(RULES):
            raise ConfigError(f"{where}: kinds.{kind}: allowed: a table of the rules {', '.join(RULES)}")
        for rule, levels in rules.items():
            for level, residuals in (levels or {}).items():
                for key, entry in (residuals or {}).items():
                    tau = entry.get("threshold") if isinstance(entry, dict) else None
                    if isinstance(tau, bool) or not isinstance(tau, (int, float)) or not math.isfinite(tau):
                        raise ConfigError(f"{where}: kinds.{kind}.{rule}.{level}.{key}.threshold = {tau!r}; "
                                          "allowed: a finite number")
    default = doc.get("default", {})
    if not (isinstance(default, dict) and default.get("rule") in RULES and isinstance(default.get("far"), str)):
        raise ConfigError(f"{where}: key 'default' = {default!r}; allowed: {{rule = sample|run, far = level}}")
    doc["_path"], doc["_hash"] = str(path), file_hash(path)
    return doc


def check_selection(value, where: str):
    """The scenario key ``thresholds``: "scenario", "calibrated", a path, or a table
    {file, rule, far} (its shape; the file is read when a session is built)."""
    if isinstance(value, str) and value:
        return value
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - {"file", "rule", "far"})
        if unknown or not isinstance(value.get("file"), str) or not value["file"]:
            raise ConfigError(f"{where}: key 'thresholds' = {dict(value)!r}; allowed: a table with 'file' "
                              "(a thresholds file, or 'calibrated'), optional 'rule' (sample | run) and 'far'")
        if value.get("rule", "sample") not in RULES:
            raise ConfigError(f"{where}: key 'thresholds.rule' = {value['rule']!r}; allowed: {', '.join(RULES)}")
        far = value.get("far")
        if far is not None and (isinstance(far, bool) or not isinstance(far, (int, float)) or not 0 < far < 1):
            raise ConfigError(f"{where}: key 'thresholds.far' = {far!r}; allowed: a rate 0 < far < 1")
        return dict(value)
    raise ConfigError(f"{where}: key 'thresholds' = {value!r}; allowed: 'scenario', 'calibrated', the path "
                      "of a thresholds file (mjfault calibrate), or {file = ..., rule = ..., far = ...}")


def thresholds_path(selection, scenario: dict) -> Path | None:
    """The thresholds file a scenario's ``thresholds`` selects (the shipped one for
    "calibrated", a relative path from the scenario's folder), or None for its own."""
    name = selection.get("file") if isinstance(selection, dict) else selection
    if name in (None, "scenario"):
        return None
    if name == "calibrated":
        return shipped_thresholds(scenario["name"])
    path = Path(name)
    return Path(scenario["_dir"]) / path if not path.is_absolute() and scenario.get("_dir") else path


def resolve_thresholds(selection, scenario: dict, plant_kind: str, observers, specs, where: str,
                       other_kind: bool = False):
    """(the detection thresholds to use, residual -> threshold; the matched levels, rule -> level
    -> residual -> threshold; the record for the run's JSON) of a session, or (None, None,
    {"source": "scenario"}) for the scenario's own thresholds. ``other_kind``: the session only
    checks the scenario for a run on another plant kind, so this kind need not be calibrated."""
    from mjfault.metrics import level_key

    if selection in (None, "scenario"):
        return None, None, {"source": "scenario"}
    table = selection if isinstance(selection, dict) else {"file": selection}
    name = table["file"]
    path = thresholds_path(selection, scenario)
    doc = load_thresholds(path)
    here = f"{where}: thresholds file {path}"
    if doc["scenario"] != scenario["name"]:
        raise ConfigError(f"{here}: calibrated for scenario {doc['scenario']!r}, not {scenario['name']!r}")
    import mjfault

    if doc["mjfault"] != mjfault.__version__:
        raise ConfigError(f"{here}: calibrated by mjfault {doc['mjfault']}, this is {mjfault.__version__}; "
                          "calibrate again")
    mine = {o.name: observer_fingerprint(spec, o) for o, spec in zip(observers, specs)}
    for name_, fp in mine.items():
        known = doc["observers"].get(f"{name_}@{plant_kind}", doc["observers"].get(name_))
        if known is None:
            raise ConfigError(f"{here}: observer {name_!r} was not calibrated (the file knows "
                              f"{', '.join(doc['observers']) or 'none'})")
        if known != fp:
            raise ConfigError(f"{here}: observer {name_!r} was calibrated with other settings or another "
                              f"design ({known}, here {fp}); calibrate again")
    rules = doc["kinds"].get(plant_kind)
    if not rules and other_kind:  # (a kind only checked for a run on another: not its calibration)
        return None, None, {"source": "scenario"}
    if not rules:
        raise ConfigError(f"{here}: no calibration for the {plant_kind} plant; it has "
                          f"{', '.join(doc['kinds']) or 'none'}")
    rule = table.get("rule", doc["default"]["rule"])
    far = level_key(table["far"]) if table.get("far") is not None else doc["default"]["far"]
    chosen = rules.get(rule, {}).get(far)
    if chosen is None:
        have = [f"{r} {lv}" for r, levels in rules.items() for lv in levels]
        raise ConfigError(f"{here}: no level {rule} {far} on the {plant_kind} plant; it has {', '.join(have)}")
    thresholds = {key: float(entry["threshold"]) for key, entry in chosen.items()}
    matched = {r: {lv: {key: float(e["threshold"]) for key, e in residuals.items()}
                   for lv, residuals in levels.items()} for r, levels in rules.items()}
    record = {"source": "calibrated" if name == "calibrated" else "file", "file": str(path),
              "sha256": doc["_hash"], "rule": rule, "far": far, "seeds": doc["seeds"],
              "guarantee": {key: e["guarantee"] for key, e in chosen.items()}}
    return thresholds, matched, record
