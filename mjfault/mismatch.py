"""Model mismatch: named knobs that perturb the *true* plant only, from t = 0.

Faults are what an observer should detect; mismatch is what it should tolerate. A scenario's
``[mismatch]`` table sets knobs by name, e.g. ``mass = 1.2`` (a factor) or
``coulomb_friction = 5.0`` (newtons); a value may be given per plant kind,
``servo_lag = { mujoco = 0.08 }``, and a kind without it keeps its model. Each plant class
declares its knobs (``mismatch_knobs``) and its model README documents them; a knob is a list
of parameter changes through the plant's own parameter interface (the fields a parameter fault
reaches, checked the same way), applied once when the run's plant is built. The observers
keep their design models: nothing of this reaches them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from mjfault.errors import ConfigError

__all__ = ["Knob", "GENERIC_KNOBS", "apply_mismatch", "check_mismatch_table"]

MODES = ("scale", "set")


@dataclass(frozen=True)
class Knob:
    """One named mismatch: ``mode`` "scale" multiplies each target by the value (unit "x"),
    "set" writes the value (in ``unit``). ``targets`` are ``(element, target, field, index)``
    of the plant's parameter interface, ``index`` None for the whole field or the component
    (the Coulomb part of the hydraulic friction pair). ``minimum``: the value must exceed it
    (``inclusive``: or equal it)."""

    doc: str
    unit: str
    mode: str
    targets: tuple[tuple[str, str | None, str, int | None], ...]
    minimum: float = 0.0
    inclusive: bool = False

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"Knob.mode = {self.mode!r}; allowed: {', '.join(MODES)}")


# Knobs of every plant: they act around the plant model rather than in it (no targets: what they
# change is what the runner uses); a plant's own knobs may not take these names.
GENERIC_KNOBS = {
    "sensor_noise": Knob("the std of every sensor noise fault of the scenario (the true sensors' "
                         "noise; what an observer assumes stays)", "x", "scale", (), inclusive=True),
    "actuator_delay": Knob("a transport delay between the actuator port and the plant, a whole "
                           "number of control periods (the first command is held until the "
                           "delayed one arrives)", "s", "set", (), inclusive=True),
}


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where} = {value!r}; allowed: a finite number, or a table "
                          "{mujoco = ..., nominal = ...}")
    return float(value)


def check_mismatch_table(table, where: str, plant_kinds) -> dict:
    """The ``[mismatch]`` table's shape (knob -> number or per-kind table); which knobs exist is
    the plant's, checked when it is built (:func:`apply_mismatch`)."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: key 'mismatch' = {table!r}; allowed: a table knob -> value")
    out = {}  # numbers as floats: 1 and 1.0 are one run (and one sweep cell)
    for name, value in table.items():
        here = f"{where}: mismatch.{name}"
        if isinstance(value, Mapping):
            unknown = sorted(set(value) - set(plant_kinds))
            if unknown or not value:
                raise ConfigError(f"{here} = {dict(value)!r}; allowed: a table with keys among "
                                  f"{', '.join(plant_kinds)}")
            out[name] = {kind: _number(v, f"{here}.{kind}") for kind, v in value.items()}
        else:
            out[name] = _number(value, here)
    return out


def apply_mismatch(plant, table: Mapping, where: str, control_dt: float, faults: list,
                   skip_foreign: bool = False):
    """Turn the knobs of ``table`` for ``plant``'s kind: the plant's own on ``plant``, the
    generic ones on what the runner uses. Returns (the knobs applied -> value, the actuator delay
    in control periods, ``faults`` with every noise fault's std scaled by ``sensor_noise``).

    ``skip_foreign``: the plant is only checked for a run on another plant kind, so a knob given
    for every kind that this one lacks or cannot feel is left out (it is that kind's); a knob
    given for this kind by name (``{nominal = ...}``) is still checked.

    Raises ConfigError naming the scenario key, the value and what is allowed (the plant's
    knobs and their ranges, or the plant's own parameter check, done by ``set_parameter``).
    """
    knobs = plant.mismatch_knobs
    clash = sorted(set(knobs) & set(GENERIC_KNOBS))
    if clash:
        raise ValueError(f"{type(plant).__name__}: knob {clash[0]!r} is a generic knob's name")
    applied, delay = {}, 0
    for name, here, value in _values(table, plant.kind, where):
        if skip_foreign and not here.endswith(f".{plant.kind}") and (
                name in plant.inert_knobs or (name not in knobs and name not in GENERIC_KNOBS)):
            continue
        if name not in knobs and name not in GENERIC_KNOBS:
            allowed = ", ".join(sorted({*knobs, *GENERIC_KNOBS}))
            raise ConfigError(f"{here}: no such knob on plant {plant.plant_name!r} ({plant.kind}); "
                              f"allowed: {allowed}")
        if name in plant.inert_knobs:
            raise ConfigError(f"{here} = {value!r}: plant {plant.plant_name!r} ({plant.kind}) cannot feel "
                              f"knob {name!r}: {plant.inert_knobs[name]}; give it for the other plant "
                              "kind only ({mujoco = ...}) or use another knob")
        knob = knobs.get(name) or GENERIC_KNOBS[name]
        if not (value >= knob.minimum if knob.inclusive else value > knob.minimum):
            raise ConfigError(f"{here} = {value!r}; allowed: {'>=' if knob.inclusive else '>'} "
                              f"{knob.minimum} [{knob.unit}]")
        if name == "sensor_noise":  # the true sensors' noise level
            faults = [dict(f, std=f["std"] * value) if f.get("kind") == "noise"
                      and isinstance(f.get("std"), (int, float)) and not isinstance(f.get("std"), bool)
                      else f for f in faults]
        elif name == "actuator_delay":
            delay = round(value / control_dt)
            if abs(value / control_dt - delay) > 1e-9 * max(1.0, delay):
                raise ConfigError(f"{here} = {value!r}; allowed: a whole number of control periods "
                                  f"(control_dt = {control_dt!r} s)")
        for element, target, field, index in knob.targets:
            original = np.array(plant.get_parameter(element, target, field), dtype=float)
            new = original.copy()
            part = slice(None) if index is None else index
            new[part] = original[part] * value if knob.mode == "scale" else value
            try:
                plant.set_parameter(element, target, field, new)
            except ConfigError as exc:
                raise ConfigError(f"{here} = {value!r}: {exc}") from None
        applied[name] = value
    return applied, int(delay), faults


def _values(table: Mapping, plant_kind: str, where: str):
    """(knob, scenario key, value) of the knobs set for ``plant_kind``."""
    for name, raw in table.items():
        here = f"{where}: mismatch.{name}"
        if isinstance(raw, Mapping):
            if plant_kind not in raw:
                continue  # given for the other kind only: this one keeps its model
            raw, here = raw[plant_kind], f"{here}.{plant_kind}"
        yield name, here, _number(raw, here)
