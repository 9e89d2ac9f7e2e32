"""Parameter faults: a model field changed at a time, restored at the end.

Keys: ``element`` (joint | dof | body | geom | actuator | tendon | option |
nominal), ``target`` (the element's name; absent for ``option``), ``field``
(e.g. damping, frictionloss, mass, gear, stiffness) and

* kind ``set``: ``value``, one number (every entry of the field) or a list
  with one number per entry;
* kind ``scale``: ``factor``, one number or a list, multiplying the value the
  field has at onset.

The change is made once, at the first active instant (the first
``apply(t)`` with start <= t < end), and the value read at that instant is
written back at the first ``apply(t)`` with t >= end (never if end is
infinite) or at ``restore()`` / ``reset()``, so a run never leaves a
modified model behind.

This module knows nothing about MuJoCo: the plant implements
:class:`ParameterAccess`, and raises ConfigError for an unknown element,
target or field; ``bind`` calls ``get_parameter`` once so that a bad table
fails when the injector is built, not when the fault starts.

``true_value`` while active is the change made on the field's first entry
(new - original); 0 outside the active window.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from mjfault.errors import ConfigError
from mjfault.spec import as_float, get_str

from .actuator import Fault, FaultCommon
from .registry import PORTS, register_fault

__all__ = ["ParameterAccess", "ParameterFault", "SetParameter", "ScaleParameter",
           "PARAMETER_KINDS"]

# Which elements exist is the plant's business (MuJoCo's model arrays, a nominal plant's
# named parameters, a plant's own such as the hydraulic slider's "hydraulic"): bind() asks it.

_PENDING, _APPLIED, _DONE = 0, 1, 2


class ParameterAccess(Protocol):
    """What a plant offers to parameter faults (``target`` is None for option)."""

    def get_parameter(self, element: str, target: str | None, field: str) -> np.ndarray: ...

    def set_parameter(self, element: str, target: str | None, field: str, value: np.ndarray) -> None: ...


class ParameterFault(Fault):
    value_key = ""

    def __init__(self, common: FaultCommon, spec: dict):
        super().__init__(common, spec)
        where = common.where
        self.element = get_str(spec, "element", where)
        if self.element == "option":
            if "target" in spec:
                raise ConfigError(f"{where}: key 'target' = {spec['target']!r} is not allowed for "
                                  "element 'option' (mjOption has no named instances)")
            self.target: str | None = None
        else:
            self.target = get_str(spec, "target", where)
        self.field = get_str(spec, "field", where)
        raw = spec[self.value_key]
        if isinstance(raw, list):
            if not raw:
                raise ConfigError(f"{where}: key '{self.value_key}' = [] must not be empty")
            self.amount: float | np.ndarray = np.array(
                [as_float(v, f"{self.value_key}[{k}]", where) for k, v in enumerate(raw)])
        else:
            self.amount = as_float(raw, self.value_key, where)
        self._plant: ParameterAccess | None = None
        self._clear()

    def _clear(self) -> None:
        self.field_changed = False
        self._state = _PENDING
        self._original: np.ndarray | None = None
        self._change = 0.0

    def _read(self, plant: ParameterAccess) -> np.ndarray:
        try:
            return np.array(plant.get_parameter(self.element, self.target, self.field), dtype=float)
        except (ConfigError, KeyError) as e:
            raise ConfigError(f"{self.where}: element = {self.element!r}, target = {self.target!r}, "
                              f"field = {self.field!r}: {e}") from None

    def _new_value(self, original: np.ndarray) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def _shaped(self, original: np.ndarray) -> np.ndarray:
        """``amount`` broadcast to the field's shape, or ConfigError if the sizes differ."""
        if isinstance(self.amount, float):
            return np.full(original.shape, self.amount)
        if self.amount.size != original.size:
            raise ConfigError(
                f"{self.where}: key '{self.value_key}' = {self.amount.tolist()!r} has {self.amount.size} "
                f"entries but {self.element} {self.target!r} field {self.field!r} has {original.size} "
                f"(value {original.ravel().tolist()!r}); give one number or {original.size}"
            )
        return self.amount.reshape(original.shape)

    def bind(self, plant: ParameterAccess) -> None:
        """Check element/target/field, the value's size and its physical range against the
        plant, before any run: a mass scaled by -1 is refused here, not mid-run."""
        new = self._new_value(self._read(plant))
        check = getattr(plant, "check_parameter", None)
        if check is not None:
            try:
                check(self.element, self.target, self.field, new)
            except ConfigError as e:
                raise ConfigError(f"{self.where}: {e}") from None
        self._plant = plant

    def apply(self, t: float) -> None:
        if t < self.start:
            self.active = False
            self.true_value = 0.0
        elif t < self.end:
            if self._state == _PENDING:
                plant = self._plant
                if plant is None:
                    raise ConfigError(f"{self.where}: parameter fault {self.name!r} has no plant bound")
                original = self._read(plant)
                new = self._new_value(original)
                plant.set_parameter(self.element, self.target, self.field, new)
                # read back: a plant that accepted the write but kept its value is an injection
                # that never acted (Session.injection)
                self.field_changed = not np.array_equal(self._read(plant), original)
                self._original = original
                self._change = float(new.flat[0] - original.flat[0])
                self._state = _APPLIED
            self.active = self._state == _APPLIED
            self.true_value = self._change if self.active else 0.0
        else:
            self.restore()
            self.active = False
            self.true_value = 0.0

    def restore(self) -> None:
        """Write the original value back if the change is in place."""
        if self._state == _APPLIED:
            self._plant.set_parameter(self.element, self.target, self.field, self._original)
            self._state = _DONE

    def reset(self, rng: np.random.Generator) -> None:
        self.restore()
        super().reset(rng)

    def restart(self) -> None:
        # a triggered fault's next episode changes the field again (field_changed: ever changed)
        if self._state == _DONE:
            self._state = _PENDING

    def __repr__(self) -> str:
        return (super().__repr__()[:-1]
                + f", element={self.element!r}, target={self.target!r}, field={self.field!r})")


class SetParameter(ParameterFault):
    keys = frozenset({"element", "target", "field", "value"})
    required = ("element", "field", "value")
    value_key = "value"

    def _new_value(self, original: np.ndarray) -> np.ndarray:
        return self._shaped(original).copy()


class ScaleParameter(ParameterFault):
    keys = frozenset({"element", "target", "field", "factor"})
    required = ("element", "field", "factor")
    value_key = "factor"

    def _new_value(self, original: np.ndarray) -> np.ndarray:
        return original * self._shaped(original)


register_fault("parameter", "set")(SetParameter)
register_fault("parameter", "scale")(ScaleParameter)
PARAMETER_KINDS = PORTS["parameter"]  # (kind -> class; the injector reads PORTS)
