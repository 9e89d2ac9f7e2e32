"""Reading the tables of a scenario file: every error names the place (``where``), the key,
the offending value and what is allowed.

A leaf: the fault, disturbance and controller modules all read their TOML tables with these,
so one wording of every error holds throughout.
"""

from __future__ import annotations

import math
from typing import Any

from mjfault.errors import ConfigError

__all__ = ["MISSING", "is_number", "check_keys", "as_float", "get_float", "get_int", "get_str", "get_float_list"]


MISSING: Any = object()


def check_keys(spec: Any, where: str, allowed: set[str] | frozenset[str], required=()) -> None:
    """The table is a dict, has no unknown key and has every required key."""
    if not isinstance(spec, dict):
        raise ConfigError(f"{where}: must be a table, got {spec!r}")
    unknown = sorted(set(spec) - set(allowed))
    if unknown:
        raise ConfigError(
            f"{where}: unknown key '{unknown[0]}' = {spec[unknown[0]]!r}; "
            f"allowed: {', '.join(sorted(allowed))}"
        )
    for key in required:
        if key not in spec:
            raise ConfigError(f"{where}: missing key '{key}'")


def is_number(value: Any) -> bool:
    # bool is an int subclass; `true` in a TOML file is never meant as 1.
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def as_float(value: Any, key: str, where: str, *, lo: float | None = None, lo_open: bool = False,
             hi: float | None = None, hi_open: bool = False, allow_inf: bool = False) -> float:
    """Validate one number; ``key`` is used in the message (may be 'times[3]')."""
    if not is_number(value):
        raise ConfigError(f"{where}: key '{key}' = {value!r} must be a number")
    try:
        x = float(value)
    except OverflowError:  # an integer beyond a double's range
        raise ConfigError(f"{where}: key '{key}' = {str(value)[:30]}... ({len(str(value))} digits) is beyond "
                          "a double's range; allowed: a finite number") from None
    if math.isnan(x) or (math.isinf(x) and not allow_inf):
        raise ConfigError(f"{where}: key '{key}' = {value!r} must be finite")
    if lo is not None and (x <= lo if lo_open else x < lo):
        raise ConfigError(f"{where}: key '{key}' = {value!r} must be {'>' if lo_open else '>='} {lo:g}")
    if hi is not None and (x >= hi if hi_open else x > hi):
        raise ConfigError(f"{where}: key '{key}' = {value!r} must be {'<' if hi_open else '<='} {hi:g}")
    return x


def get_float(spec: dict, key: str, where: str, default: Any = MISSING, **bounds) -> float:
    if key not in spec:
        if default is MISSING:
            raise ConfigError(f"{where}: missing key '{key}'")
        return default
    return as_float(spec[key], key, where, **bounds)


def get_int(spec: dict, key: str, where: str, default: Any = MISSING, *, lo: int | None = None) -> int:
    if key not in spec:
        if default is MISSING:
            raise ConfigError(f"{where}: missing key '{key}'")
        return default
    value = spec[key]
    if not isinstance(value, int) or isinstance(value, bool):
        raise ConfigError(f"{where}: key '{key}' = {value!r} must be an integer")
    if lo is not None and value < lo:
        raise ConfigError(f"{where}: key '{key}' = {value!r} must be >= {lo}")
    return value


def get_str(spec: dict, key: str, where: str, default: Any = MISSING, choices=None) -> str:
    if key not in spec:
        if default is MISSING:
            raise ConfigError(f"{where}: missing key '{key}'"
                              + (f"; allowed: {', '.join(choices)}" if choices else ""))
        return default
    value = spec[key]
    if not isinstance(value, str):
        raise ConfigError(f"{where}: key '{key}' = {value!r} must be a string")
    if choices is not None and value not in choices:
        raise ConfigError(f"{where}: key '{key}' = {value!r} is not allowed; allowed: {', '.join(choices)}")
    return value


def get_float_list(spec: dict, key: str, where: str, default: Any = MISSING, *, min_len: int = 1,
                   **bounds) -> list[float]:
    if key not in spec:
        if default is MISSING:
            raise ConfigError(f"{where}: missing key '{key}'")
        return default
    value = spec[key]
    if not isinstance(value, list) or len(value) < min_len:
        raise ConfigError(f"{where}: key '{key}' = {value!r} must be a list of at least {min_len} number(s)")
    return [as_float(v, f"{key}[{i}]", where, **bounds) for i, v in enumerate(value)]
