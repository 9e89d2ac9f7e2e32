"""Scenario ``[[observers]]`` tables -> runtime observers, by looking kinds up.

Common keys: ``name`` (str, unique in the scenario; prefixes every estimate, e.g.
``smo/fa``), ``kind``, ``enabled`` (bool, default true: a disabled observer is not built,
which is how benchmarks leave a baseline out). Every other key belongs to the kind, which
registers itself where it is defined (:func:`mjfault.observers.base.register_observer`) with
its keys, its build function (whose docstring documents them) and its design:

* ``flexible_link_smo`` (:mod:`mjfault.observers.descriptor_smo`): seed 004's adaptive
  descriptor sliding-mode observer (10)-(14) with the adaptive super-twisting observer (21)-(25);
* ``flexible_link_kf`` (:mod:`mjfault.observers.kalman`): the baseline augmented-state
  (extended) Kalman filter, faults as random walks;
* ``hydraulic_smo`` / ``hydraulic_uio`` (:mod:`mjfault.observers.hydraulic_smo`,
  :mod:`~mjfault.observers.hydraulic_uio`): seed 000's sliding-mode observer of the actuator
  fault (section 3) and unknown-input observer of the sensor faults (section 4);
* ``uav_fdo_do`` (:mod:`mjfault.observers.uav_composite`): seed 003's fault diagnosis
  observer (2) and disturbance observer (7)-(8);
* ``car_4ws_hinf`` (:mod:`mjfault.observers.car_4ws`): seed 002's H-infinity observer (18);
  ``car_lane_keeping`` (:mod:`mjfault.observers.car_lane_keeping`): seed 001's Takagi-Sugeno
  descriptor observer (20).

The built-in kinds are the modules of this package, imported on the first lookup; a kind
defined elsewhere registers when its module is imported.
"""

from __future__ import annotations

import numpy as np

from mjfault.errors import ConfigError, InfeasibleDesign
from mjfault.observers.base import COMMON_KEYS, OBSERVERS, ObserverKind

def observer_kinds() -> dict[str, ObserverKind]:
    """Every registered kind, the built-in ones imported first."""
    return OBSERVERS.load()


def _checked(spec: dict, where: str) -> ObserverKind:
    kinds = observer_kinds()
    kind = spec.get("kind")
    if not isinstance(kind, str) or kind not in kinds:
        raise ConfigError(f"{where}: key 'kind' = {kind!r}; allowed: {', '.join(sorted(kinds))}")
    allowed = COMMON_KEYS | kinds[kind].keys
    unknown = sorted(set(spec) - allowed)
    if unknown:
        raise ConfigError(
            f"{where}: unknown key {unknown[0]!r} for kind {kind!r}; allowed: {', '.join(sorted(allowed))}"
        )
    name = spec.get("name")
    if not isinstance(name, str) or not name or "/" in name:
        raise ConfigError(f"{where}: key 'name' = {name!r}: expected a non-empty string without '/'")
    if not isinstance(spec.get("enabled", True), bool):
        raise ConfigError(f"{where}: key 'enabled' = {spec['enabled']!r}: expected true or false")
    return kinds[kind]


def make_observer(spec: dict, where: str, context):
    """Build one observer, or return None when ``enabled = false``. A design that fails
    (InfeasibleDesign) is reported with the scenario key that asked for it."""
    try:
        return _make_observer(spec, where, context)
    except InfeasibleDesign as exc:
        raise InfeasibleDesign(f"{where} (kind {spec.get('kind')!r}): {exc}", residual=exc.residual) from None
    except ConfigError as exc:  # an observer class's own check: name the scenario key too
        if str(exc).startswith(where):
            raise
        raise ConfigError(f"{where}: {exc}") from None


def _make_observer(spec: dict, where: str, context):
    kind = _checked(spec, where)
    if not spec.get("enabled", True):
        return None
    if context.plant != kind.plant:
        raise ConfigError(f"{where}: observer kind {spec['kind']!r} is for plant {kind.plant!r}, "
                          f"not {context.plant!r}")
    observer = kind.build(spec, where, context)
    observer.name = spec["name"]
    return observer


def _plain(value):
    """JSON-ready: arrays as nested lists, non-finite numbers (an unbounded certificate
    figure) as None."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return str(value)
    if array.ndim == 0:
        return float(array) if np.isfinite(array) else None
    rounded = np.where(np.isfinite(array), array.round(6), np.nan).tolist()

    def clean(item):
        return [clean(x) for x in item] if isinstance(item, list) else (None if item != item else item)

    return clean(rounded)


def design_summaries(scenario: dict, plant_kind: str, identify=None) -> dict:
    """What ``mjfault design`` prints: every LMI design of a scenario, rechecked. ``identify``
    (:func:`mjfault.sim.runner.identifier`) lets a ``design_model = "identified"`` be solved."""
    out = {}
    for i, spec in enumerate(scenario["observers"]):
        where = f"{scenario.get('_where', scenario['name'])}: observers[{i}]"
        kind = _checked(spec, where)
        if kind.design is None:
            variant, design = spec.get("design", "auto"), None
        else:
            variant, design = kind.design(spec, where, plant_kind, identify)
        if design is None:
            out[spec["name"]] = {"kind": spec["kind"], "design": variant, "lmi": None}
            continue
        summary = design.summary()
        out[spec["name"]] = {
            "kind": spec["kind"],
            "design": variant,
            "design_hash": summary["design_hash"],
            "solver_status": design.solver_status,
            "solves": [{k: _plain(v) if isinstance(v, float) else v for k, v in r.items()}
                       for r in summary["solves"]],
            "fallback": summary["fallback"],
            "checks": {k: {f: _plain(v) for f, v in c.items()} for k, c in summary["checks"].items()},
            "margin": _plain(design.margin),
            "residuals": {k: _plain(v) for k, v in design.residuals.items()},
            "gains": {k: _plain(v) for k, v in design.gains.items()},
            "certificate": {k: _plain(v) for k, v in design.certificate.items()},
        }
    return out
