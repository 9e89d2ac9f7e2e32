"""Validation of a scenario's ``[metrics]`` table (the keys are documented in
:mod:`mjfault.metrics`): the scenario loader checks it with the run's duration, and
:func:`mjfault.metrics.compute_metrics` and the recording readers check a stored one again.
Whether a tracking mode is one the controllers take is the loader's check (it knows them).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mjfault.errors import ConfigError
from mjfault.kinds import PLANT_KINDS, mode_label

CONFIG_KEYS = frozenset({"window", "band", "detection", "fault_windows", "disturbance_windows",
                         "output_windows", "tracking"})
TRACKING_KEYS = frozenset({"state", "output", "periods", "modes"})
DETECTION_KEYS = frozenset({"residual", "fault", "threshold"})
DEFAULT_BAND = 0.1


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)


def _parse_window(value: Any, where: str, duration: float | None = None) -> tuple[float, float]:
    if (
        not isinstance(value, Sequence)
        or isinstance(value, str)
        or len(value) != 2
        or not all(_is_number(v) and math.isfinite(float(v)) for v in value)
    ):
        raise ConfigError(
            f"{where} = {value!r} is not a window; expected [t0, t1], two finite "
            "numbers in seconds"
        )
    t0, t1 = float(value[0]), float(value[1])
    if not t0 <= t1:
        raise ConfigError(f"{where} = {value!r} has t0 > t1; expected t0 <= t1")
    if duration is not None and not (0.0 <= t0 and t1 <= duration * (1 + 1e-12)):
        raise ConfigError(f"{where} = {value!r} is not inside the run; allowed: 0 <= t0 <= t1 <= "
                          f"duration = {duration!r} s")
    return t0, t1


def detection_thresholds(config: Mapping, residuals) -> dict[str, float]:
    """residual key -> its detection threshold, for the residuals a run has (a validated
    ``config``: the run's ``metrics_config``)."""
    residuals = set(residuals)
    return {d["residual"]: float(d["threshold"]) for d in (config or {}).get("detection", [])
            if d["residual"] in residuals}


def validate_config(config: Any, where: str = "metrics", duration: float | None = None) -> dict:
    """Check a ``[metrics]`` table and fill in its defaults.

    The scenario loader calls it with the file's name in ``where`` (and the
    scenario duration as the default window); :func:`compute_metrics` calls it
    again on whatever it is given, so a recording's stored config is checked
    the same way. Returns a new dict with ``window`` (when known), ``band``,
    ``fault_windows`` and ``detection`` (thresholds as floats).
    """
    if config is None:
        config = {}
    if not isinstance(config, Mapping):
        raise ConfigError(f"{where}: the [metrics] table is {config!r}; expected a table")
    unknown = sorted(set(config) - CONFIG_KEYS)
    if unknown:
        raise ConfigError(
            f"{where}: unknown key {unknown[0]!r}; allowed: {', '.join(sorted(CONFIG_KEYS))}"
        )
    out: dict[str, Any] = {}
    if "window" in config:
        out["window"] = list(_parse_window(config["window"], f"{where}.window", duration))
    elif duration is not None:
        out["window"] = [0.0, float(duration)]
    band = config.get("band", DEFAULT_BAND)
    if not _is_number(band) or not (math.isfinite(float(band)) and float(band) > 0.0):
        raise ConfigError(f"{where}.band = {band!r}; expected a number > 0 (fraction of range)")
    out["band"] = float(band)
    for key, what in (("fault_windows", "fault"), ("disturbance_windows", "disturbance")):
        table = config.get(key, {})
        if not isinstance(table, Mapping):
            raise ConfigError(f"{where}.{key} = {table!r}; expected a table {what} name -> [t0, t1]")
        out[key] = {str(k): list(_parse_window(v, f"{where}.{key}.{k}", duration))
                    for k, v in table.items()}
    ow_cfg = config.get("output_windows", {})
    if not isinstance(ow_cfg, Mapping):
        raise ConfigError(f"{where}.output_windows = {ow_cfg!r}; expected a table output name -> "
                          "[t0, t1] or a list of them")
    out["output_windows"] = {}
    for k, v in ow_cfg.items():
        many = isinstance(v, Sequence) and v and all(isinstance(x, Sequence) and not isinstance(x, str) for x in v)
        windows = v if many else [v]
        out["output_windows"][str(k)] = [list(_parse_window(w, f"{where}.output_windows.{k}[{i}]",
                                                            duration))
                                         for i, w in enumerate(windows)]
    det_cfg = config.get("detection", [])
    if not isinstance(det_cfg, Sequence) or isinstance(det_cfg, str):
        raise ConfigError(f"{where}.detection = {det_cfg!r}; expected an array of tables")
    detection, seen = [], set()
    for i, entry in enumerate(det_cfg):
        ewhere = f"{where}.detection[{i}]"
        if not isinstance(entry, Mapping):
            raise ConfigError(f"{ewhere} = {entry!r}; expected a table")
        unknown = sorted(set(entry) - DETECTION_KEYS)
        missing = sorted(DETECTION_KEYS - set(entry))
        if unknown or missing:
            raise ConfigError(
                f"{ewhere} has unknown key(s) {unknown} / missing key(s) {missing}; "
                f"expected exactly {sorted(DETECTION_KEYS)}"
            )
        res_key, fault, thr = entry["residual"], entry["fault"], entry["threshold"]
        if not isinstance(res_key, str) or not res_key:
            raise ConfigError(f"{ewhere}.residual = {res_key!r}; expected '<observer>/<residual>'")
        if not isinstance(fault, str):
            raise ConfigError(f"{ewhere}.fault = {fault!r}; expected a fault name")
        if isinstance(thr, Mapping):  # one per plant kind; the run resolves it (per_plant_value)
            if set(thr) != set(PLANT_KINDS) or not all(_is_number(v) and math.isfinite(float(v))
                                                        and float(v) > 0 for v in thr.values()):
                raise ConfigError(f"{ewhere}.threshold = {thr!r}; expected a finite number > 0 or a "
                                  f"table with one for each of {', '.join(PLANT_KINDS)}")
            thr = {k: float(v) for k, v in thr.items()}
        elif not _is_number(thr) or not math.isfinite(float(thr)) or not float(thr) > 0:
            raise ConfigError(f"{ewhere}.threshold = {thr!r}; expected a finite number > 0 or a table "
                              f"{{{' = ..., '.join(PLANT_KINDS)} = ...}}")
        else:
            thr = float(thr)
        if res_key in seen:
            raise ConfigError(f"{ewhere}.residual = {res_key!r} is listed twice")
        seen.add(res_key)
        detection.append({"residual": res_key, "fault": fault, "threshold": thr})
    out["detection"] = detection
    if "tracking" in config:
        out["tracking"] = _validate_tracking(config["tracking"], f"{where}.tracking", duration)
    return out


def _validate_tracking(spec: Any, where: str, duration: float | None = None) -> dict:
    """``tracking = {state | output, periods, modes}``: the comparison of FTC modes.

    ``state`` is the plant state that tracks the controller's reference
    (seed 000 Table 2), or ``output`` a clean plant output that should stay
    at 0 (seed 001: the lateral deviation from the path); ``periods`` a list
    of [t0, t1], ``modes`` the FTC modes to compare (names, or true/false);
    the first mode is the baseline of eq. (86).
    """
    if not isinstance(spec, Mapping):
        raise ConfigError(f"{where} = {spec!r}; expected a table with {sorted(TRACKING_KEYS)}")
    unknown = sorted(set(spec) - TRACKING_KEYS)
    missing = sorted({"periods", "modes"} - set(spec))
    if unknown or missing or ("state" in spec) == ("output" in spec):
        raise ConfigError(f"{where}: unknown key(s) {unknown} / missing key(s) {missing}; expected "
                          "periods, modes and exactly one of state, output")
    key = "state" if "state" in spec else "output"
    if not isinstance(spec[key], str):
        raise ConfigError(f"{where}.{key} = {spec[key]!r}; expected a {key} name")
    periods = spec["periods"]
    if not isinstance(periods, Sequence) or isinstance(periods, str) or not periods:
        raise ConfigError(f"{where}.periods = {periods!r}; expected a list of [t0, t1]")
    modes = spec["modes"]
    if (not isinstance(modes, Sequence) or isinstance(modes, str) or len(modes) < 2
            or not all(isinstance(m, (str, bool)) for m in modes)
            or len({mode_label(m) for m in modes}) != len(modes)):
        raise ConfigError(f"{where}.modes = {modes!r}; expected at least two distinct mode names "
                          "(or true/false), the baseline first")
    return {key: spec[key],
            "periods": [list(_parse_window(p, f"{where}.periods[{i}]", duration))
                        for i, p in enumerate(periods)],
            "modes": list(modes)}
