"""Observer factories: scenario ``[[observers]]`` tables -> runtime observers.

Common keys: ``name`` (str, unique in the scenario; prefixes every estimate,
e.g. ``smo/fa``), ``kind``, ``enabled`` (bool, default true: a disabled
observer is not built, which is how benchmarks leave a baseline out).

``kind = "flexible_link_smo"`` — seed 004's adaptive descriptor sliding-mode
observer (10)-(14) with the adaptive super-twisting observer (21)-(25):
  ``design`` = "auto" | "paper" | "motor": which fault distribution the
  observer is designed for (``mjfault.plants.flexible_link.design_model``);
  "auto" is the paper's E and D on the nominal plant and the physical motor
  fault on MuJoCo; ``delta`` (> 0, default 0.5 as in the paper);
  ``residual_tau`` (s, default 0.05): low-pass of the |f̂| residuals.
``kind = "flexible_link_kf"`` — baseline augmented-state (extended) Kalman
filter, faults as random walks: ``design`` as above, ``noise_std`` (measurement
std it assumes, default 1e-3), ``q_fa``, ``q_fs`` (random-walk intensities,
default 1e2: the EKF of seed 004 tracks fa best there), ``residual_tau``.
"""

from __future__ import annotations

from functools import lru_cache

from mjfault.errors import ConfigError

_COMMON = {"name", "kind", "enabled"}
_KINDS = {
    "flexible_link_smo": _COMMON | {"design", "delta", "residual_tau"},
    "flexible_link_kf": _COMMON | {"design", "noise_std", "q_fa", "q_fs", "residual_tau"},
}
_DESIGN_VARIANTS = ("auto", "paper", "motor")


def _number(spec: dict, key: str, default: float, where: str, positive: bool = True) -> float:
    value = spec.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: key {key!r} = {value!r}: expected a number")
    if positive and not value > 0:
        raise ConfigError(f"{where}: key {key!r} = {value!r}: must be > 0")
    return float(value)


def _checked(spec: dict, where: str) -> str:
    kind = spec.get("kind")
    if kind not in _KINDS:
        raise ConfigError(f"{where}: key 'kind' = {kind!r}; allowed: {', '.join(sorted(_KINDS))}")
    unknown = sorted(set(spec) - _KINDS[kind])
    if unknown:
        raise ConfigError(
            f"{where}: unknown key {unknown[0]!r} for kind {kind!r}; allowed: {', '.join(sorted(_KINDS[kind]))}"
        )
    name = spec.get("name")
    if not isinstance(name, str) or not name or "/" in name:
        raise ConfigError(f"{where}: key 'name' = {name!r}: expected a non-empty string without '/'")
    if not isinstance(spec.get("enabled", True), bool):
        raise ConfigError(f"{where}: key 'enabled' = {spec['enabled']!r}: expected true or false")
    return kind


def _variant(spec: dict, where: str, plant_kind: str) -> str:
    variant = spec.get("design", "auto")
    if variant not in _DESIGN_VARIANTS:
        raise ConfigError(
            f"{where}: key 'design' = {variant!r}; allowed: {', '.join(_DESIGN_VARIANTS)}"
        )
    if variant == "auto":
        return "paper" if plant_kind == "nominal" else "motor"
    return variant


@lru_cache(maxsize=16)
def flexible_link_smo_design(variant: str, delta: float):
    """The LMI design is a pure function of its inputs: solve it once per process."""
    from mjfault.plants.flexible_link import design_model
    from mjfault.synthesis import design_descriptor_smo

    return design_descriptor_smo(design_model(variant), delta=delta)


def _require_plant(context, kind: str, where: str) -> None:
    if context.plant != "flexible_link":
        raise ConfigError(f"{where}: observer kind {kind!r} is for plant 'flexible_link', not {context.plant!r}")
    if "motor" not in context.input_names:
        raise ConfigError(f"{where}: the plant has no 'motor' input ({', '.join(context.input_names)})")


def make_observer(spec: dict, where: str, context):
    """Build one observer, or return None when ``enabled = false``."""
    kind = _checked(spec, where)
    if not spec.get("enabled", True):
        return None
    _require_plant(context, kind, where)
    variant = _variant(spec, where, context.plant_kind)
    residual_tau = _number(spec, "residual_tau", 0.05, where)
    motor = context.input_names.index("motor")
    if kind == "flexible_link_smo":
        from mjfault.observers.descriptor_smo import FlexibleLinkObserver

        design = flexible_link_smo_design(variant, _number(spec, "delta", 0.5, where))
        observer = FlexibleLinkObserver(design, context.control_dt, input_index=motor,
                                        residual_tau=residual_tau)
    else:
        from mjfault.observers.kalman import AugmentedKalmanFilter
        from mjfault.plants.flexible_link import design_model

        observer = AugmentedKalmanFilter(
            design_model(variant), context.control_dt,
            noise_std=_number(spec, "noise_std", 1e-3, where),
            q_fa=_number(spec, "q_fa", 1e2, where), q_fs=_number(spec, "q_fs", 1e2, where),
            input_index=motor, residual_tau=residual_tau,
        )
    observer.name = spec["name"]
    observer.design_variant = variant
    return observer


def design_summaries(scenario: dict, plant_kind: str) -> dict:
    """What ``mjfault design`` prints: every LMI design of a scenario, rechecked."""
    import numpy as np

    out = {}
    for i, spec in enumerate(scenario["observers"]):
        where = f"{scenario.get('_where', scenario['name'])}: observers[{i}]"
        kind = _checked(spec, where)
        variant = _variant(spec, where, plant_kind)
        if kind != "flexible_link_smo":
            out[spec["name"]] = {"kind": kind, "design": variant, "lmi": None}
            continue
        design = flexible_link_smo_design(variant, _number(spec, "delta", 0.5, where))

        def plain(value):
            array = np.asarray(value, dtype=float)
            return array.round(6).tolist() if array.ndim else float(array)

        out[spec["name"]] = {
            "kind": kind,
            "design": variant,
            "solver_status": design.solver_status,
            "margin": design.margin,
            "residuals": {k: float(v) for k, v in design.residuals.items()},
            "gains": {k: plain(v) for k, v in design.gains.items()},
            "certificate": {k: plain(v) for k, v in design.certificate.items()},
        }
    return out
