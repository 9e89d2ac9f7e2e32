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
``kind = "hydraulic_smo"`` — seed 000's sliding-mode observer for the
actuator fault (section 3, eqs. 10-50): ``design`` = "auto" | "paper" |
"pressure" (``mjfault.plants.hydraulic_slider.design_model``; "auto" is
"pressure", a load-pressure fault in Pa, on both plants), ``fault`` (the fault
name it estimates, default "fa"), ``rho_a`` (bound of |fa| in its units, sets
the switching gain k of (19); default 0.05).
``kind = "hydraulic_uio"`` — seed 000's unknown-input observer for position
and velocity sensor faults (section 4, eqs. 51-80): ``design`` as above,
``faults`` = names of the position and velocity sensor faults (default
["fp", "fv"]).
``kind = "uav_fdo_do"`` — seed 003's fault diagnosis observer (2) and
disturbance observer (7)-(8) on the design model (26): ``model`` = 1 | 2
(section 5's W, V and lambda, gamma, eta), ``decay`` (the observers' decay
rate added to LMIs (11), (15); default 4 /s), ``fault`` / ``disturbance``
(the scenario's names of F and d, default "F", "d").
``kind = "car_4ws_hinf"`` — seed 002's H-infinity observer (18) of the
front/rear steering faults, and ``kind = "car_lane_keeping"`` — seed 001's
Takagi-Sugeno descriptor observer (20) of the psi_L / y_L sensor faults: both
on ``bicycle_car``; their keys are documented (and checked) by their modules'
``SPEC_KEYS`` and ``from_spec`` (``mjfault.observers.car_4ws``,
``mjfault.observers.car_lane_keeping``).
``kind = "flexible_link_kf"`` — baseline augmented-state (extended) Kalman
filter, faults as random walks: ``design`` as above, ``noise_std`` (measurement
std it assumes, default 1e-3), ``q_fa``, ``q_fs`` (random-walk intensities,
default 1e2: the EKF of seed 004 tracks fa best there), ``residual_tau``.
"""

from __future__ import annotations


import numpy as np

from mjfault.errors import ConfigError, InfeasibleDesign
from mjfault.observers.base import Estimate

_COMMON = {"name", "kind", "enabled"}
_KINDS = {
    "flexible_link_smo": _COMMON | {"design", "delta", "residual_tau"},
    "flexible_link_kf": _COMMON | {"design", "noise_std", "q_fa", "q_fs", "residual_tau"},
    "hydraulic_smo": _COMMON | {"design", "fault", "rho_a"},
    "hydraulic_uio": _COMMON | {"design", "faults"},
    "uav_fdo_do": _COMMON | {"model", "decay", "fault", "disturbance"},
}
_PLANT_OF_KIND = {"flexible_link_smo": "flexible_link", "flexible_link_kf": "flexible_link",
                  "hydraulic_smo": "hydraulic_slider", "hydraulic_uio": "hydraulic_slider",
                  "uav_fdo_do": "uav_longitudinal"}
_DESIGN_VARIANTS = {"flexible_link": ("auto", "paper", "motor"),
                    "hydraulic_slider": ("auto", "paper", "pressure"),
                    "uav_longitudinal": ("auto", "paper")}


# kinds whose module builds (and validates) the observer itself: kind -> module with
# SPEC_KEYS (its keys besides name/kind/enabled), from_spec(spec, where, context), design_of(spec, where)
_DELEGATED = {"car_4ws_hinf": "mjfault.observers.car_4ws",
              "car_lane_keeping": "mjfault.observers.car_lane_keeping"}


def _delegate(kind: str):
    import importlib

    return importlib.import_module(_DELEGATED[kind])


def _number(spec: dict, key: str, default: float, where: str, positive: bool = True) -> float:
    value = spec.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: key {key!r} = {value!r}: expected a number")
    if positive and not value > 0:
        raise ConfigError(f"{where}: key {key!r} = {value!r}: must be > 0")
    return float(value)


def _checked(spec: dict, where: str) -> str:
    kind = spec.get("kind")
    if not isinstance(kind, str) or (kind not in _KINDS and kind not in _DELEGATED):
        raise ConfigError(f"{where}: key 'kind' = {kind!r}; allowed: "
                          f"{', '.join(sorted((*_KINDS, *_DELEGATED)))}")
    allowed = _KINDS[kind] if kind in _KINDS else _COMMON | set(_delegate(kind).SPEC_KEYS)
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
    return kind


def _variant(spec: dict, where: str, plant_kind: str) -> str:
    plant = _PLANT_OF_KIND[spec["kind"]]
    variant = spec.get("design", "auto")
    if variant not in _DESIGN_VARIANTS[plant]:
        raise ConfigError(
            f"{where}: key 'design' = {variant!r}; allowed: {', '.join(_DESIGN_VARIANTS[plant])}"
        )
    if plant == "hydraulic_slider" and variant == "paper" and plant_kind != "nominal":
        raise ConfigError(
            f"{where}: key 'design' = 'paper' (F = the printed Psi) has no physical actuator port on "
            "the MuJoCo plant; allowed there: 'auto', 'pressure'"
        )
    if variant != "auto":
        return variant
    if plant == "uav_longitudinal":
        return "paper"  # the printed (26) with the recovered signs, on both plants
    if plant == "hydraulic_slider":
        return "pressure"
    return "paper" if plant_kind == "nominal" else "motor"


def flexible_link_smo_design(variant: str, delta: float):
    """The LMI design (memoised and cached by ``synthesis.common.lmi_design``)."""
    from mjfault.plants.flexible_link import design_model
    from mjfault.synthesis import design_descriptor_smo

    return design_descriptor_smo(design_model(variant), delta=delta)


def hydraulic_smo_design(variant: str, rho_a: float):
    from mjfault.plants.hydraulic_slider import design_model
    from mjfault.synthesis import design_hydraulic_smo

    m = design_model(variant)
    return design_hydraulic_smo(m.Phi, m.Theta, m.F, m.Y, lipschitz=m.lipschitz, rho_a=rho_a)


def hydraulic_uio_design(variant: str):
    from mjfault.plants.hydraulic_slider import design_model
    from mjfault.synthesis import design_hydraulic_uio

    m = design_model(variant)
    return design_hydraulic_uio(m.Phi, m.Theta, m.Psi, m.Y, m.S, delta_s=m.lipschitz_uio)


def uav_composite_design(model: int, decay: float):
    from mjfault.plants.uav_longitudinal import design_model, model_parameters
    from mjfault.synthesis.uav_composite import design_uav_composite

    m, p = design_model(model), model_parameters(model)
    return design_uav_composite(m.A, m.B1, m.B2, m.W, m.V, lambda0=p["lambda0"], lambda1=p["lambda1"],
                                lambda2=p["lambda2"], gamma=p["gamma"], eta=p["eta"], decay=decay,
                                sliding_decay=p["sliding_decay"])


def _uav_model(spec: dict, where: str) -> int:
    model = spec.get("model", 1)
    if isinstance(model, bool) or model not in (1, 2):
        raise ConfigError(f"{where}: key 'model' = {model!r}; allowed: 1, 2 (seed 003 section 5)")
    return int(model)


def _require_plant(context, kind: str, where: str) -> None:
    plant = _PLANT_OF_KIND[kind]
    if context.plant != plant:
        raise ConfigError(f"{where}: observer kind {kind!r} is for plant {plant!r}, not {context.plant!r}")
    needed = {"flexible_link": "motor", "hydraulic_slider": "load_pressure",
              "uav_longitudinal": "elevator"}[plant]
    if needed not in context.input_names:
        raise ConfigError(f"{where}: the plant has no {needed!r} input ({', '.join(context.input_names)})")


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
    if kind in _DELEGATED:
        if context.plant != "bicycle_car":
            raise ConfigError(f"{where}: observer kind {kind!r} is for plant 'bicycle_car', not {context.plant!r}")
        observer = _delegate(kind).from_spec(spec, where, context)
        observer.name = spec["name"]
        return observer
    _require_plant(context, kind, where)
    variant = _variant(spec, where, context.plant_kind)
    if kind == "uav_fdo_do":
        from mjfault.observers.uav_composite import CompositeObserver
        from mjfault.plants.uav_longitudinal import STATE_NAMES, model_parameters, trim

        model = _uav_model(spec, where)
        decay = _number(spec, "decay", model_parameters(model)["decay"], where)
        names = {}
        for key, default in (("fault", "F"), ("disturbance", "d")):
            names[key] = spec.get(key, default)
            if not isinstance(names[key], str) or not names[key] or "/" in names[key]:
                raise ConfigError(f"{where}: key {key!r} = {names[key]!r}: expected a name without '/'")
        missing = [n for n in STATE_NAMES if n not in context.output_names]
        if missing:
            raise ConfigError(f"{where}: the observers of seed 003 measure the full state; the plant has no "
                              f"output(s) {', '.join(missing)}")
        tr = trim()
        observer = CompositeObserver(
            uav_composite_design(model, decay), context.control_dt, tr.x_paper, tr.u_paper[1],
            [context.output_names.index(n) for n in STATE_NAMES], context.input_names.index("elevator"),
            fault_name=names["fault"], disturbance_name=names["disturbance"],
            nx_plant=len(context.state_names))
        observer.name = spec["name"]
        observer.design_variant = variant
        observer.model, observer.decay = model, decay  # the controller must use the same design
        return observer
    if kind == "hydraulic_smo":
        from mjfault.observers.hydraulic_smo import HydraulicSMO

        fault = spec.get("fault", "fa")
        if not isinstance(fault, str) or not fault:
            raise ConfigError(f"{where}: key 'fault' = {fault!r}: expected a fault name")
        design = hydraulic_smo_design(variant, _number(spec, "rho_a", 0.05, where))
        observer = _Selecting(HydraulicSMO(design, context.control_dt, fault_name=fault),
                              context.input_names.index("load_pressure"), *_channels(context, where))
    elif kind == "hydraulic_uio":
        from mjfault.observers.hydraulic_uio import HydraulicUIO

        faults = spec.get("faults", ["fp", "fv"])
        if not isinstance(faults, list) or not all(isinstance(f, str) and f for f in faults):
            raise ConfigError(f"{where}: key 'faults' = {faults!r}: expected a list of fault names")
        observer = _Selecting(HydraulicUIO(hydraulic_uio_design(variant), context.control_dt,
                                           fault_names=tuple(faults)),
                              context.input_names.index("load_pressure"), *_channels(context, where))
    if kind.startswith("hydraulic"):
        observer.name = spec["name"]
        observer.design_variant = variant
        return observer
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


def _channels(context, where: str):
    """Where the design model's outputs and states sit in the plant's vectors."""
    from mjfault.plants.hydraulic_slider import OUTPUT_NAMES, STATE_NAMES

    missing = [name for name in OUTPUT_NAMES if name not in context.output_names]
    missing += [name for name in STATE_NAMES if name not in context.state_names]
    if missing:
        raise ConfigError(f"{where}: the plant has no {missing} ({', '.join(context.output_names)})")
    return ([context.output_names.index(name) for name in OUTPUT_NAMES],
            [context.state_names.index(name) for name in STATE_NAMES], len(context.state_names))


class _Selecting:
    """Hands an observer built for the design model only the design model's
    input and outputs out of the plant's vectors (the nominal plant also has
    the paper's fault_input pseudo input; MuJoCo also measures the chamber
    pressures, which the paper's observers do not use)."""

    def __init__(self, observer, input_index: int, output_indices, state_indices, nx: int):
        self.observer = observer
        self.index = input_index
        self.outputs = np.asarray(output_indices, dtype=int)
        self.estimated_states = tuple(state_indices)
        self._states = np.asarray(state_indices, dtype=int)
        self.fault_names = observer.fault_names
        self.disturbance_names = observer.disturbance_names
        self.residual_names = observer.residual_names
        self._u = np.zeros(1)
        self._y = np.zeros(len(self.outputs))
        self._xhat = np.full(nx, np.nan)  # states the design model does not have stay NaN
        self.est = None
        self.design = observer.design

    def _widen(self, inner):
        """Our own Estimate over the plant's states; the fault and residual dicts
        are the inner observer's, which it updates in place."""
        if self.est is None or self.est.faults is not inner.faults:
            self.est = Estimate(xhat=self._xhat, faults=inner.faults,
                                disturbances=inner.disturbances, residuals=inner.residuals)
        self._xhat[self._states] = inner.xhat[: len(self._states)]
        return self.est

    def reset(self, t0, y0):
        np.take(y0, self.outputs, out=self._y)
        return self._widen(self.observer.reset(t0, self._y))

    def update(self, t, u, y):
        self._u[0] = u[self.index]
        np.take(y, self.outputs, out=self._y)
        return self._widen(self.observer.update(t, self._u, self._y))


def _design_of(kind: str, spec: dict, variant: str, where: str):
    """The LMI design an observer of this kind is built from (None for the EKF)."""
    if kind == "flexible_link_smo":
        return flexible_link_smo_design(variant, _number(spec, "delta", 0.5, where))
    if kind == "hydraulic_smo":
        return hydraulic_smo_design(variant, _number(spec, "rho_a", 0.05, where))
    if kind == "hydraulic_uio":
        return hydraulic_uio_design(variant)
    if kind == "uav_fdo_do":
        from mjfault.plants.uav_longitudinal import model_parameters

        model = _uav_model(spec, where)
        return uav_composite_design(model, _number(spec, "decay", model_parameters(model)["decay"], where))
    return None


def design_summaries(scenario: dict, plant_kind: str) -> dict:
    """What ``mjfault design`` prints: every LMI design of a scenario, rechecked."""

    def plain(value):
        """JSON-ready: arrays as nested lists, non-finite numbers (an unbounded
        certificate figure) as None."""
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

    out = {}
    for i, spec in enumerate(scenario["observers"]):
        where = f"{scenario.get('_where', scenario['name'])}: observers[{i}]"
        kind = _checked(spec, where)
        if kind in _DELEGATED:
            variant = spec.get("design", "auto")
            design = _delegate(kind).design_of(spec, where)
        else:
            variant = _variant(spec, where, plant_kind)
            design = _design_of(kind, spec, variant, where)
        if design is None:
            out[spec["name"]] = {"kind": kind, "design": variant, "lmi": None}
            continue
        summary = design.summary()
        out[spec["name"]] = {
            "kind": kind,
            "design": variant,
            "design_hash": summary["design_hash"],
            "solver_status": design.solver_status,
            "solves": [{k: plain(v) if isinstance(v, float) else v for k, v in r.items()}
                       for r in summary["solves"]],
            "fallback": summary["fallback"],
            "checks": {k: {f: plain(v) for f, v in c.items()} for k, c in summary["checks"].items()},
            "margin": plain(design.margin),
            "residuals": {k: plain(v) for k, v in design.residuals.items()},
            "gains": {k: plain(v) for k, v in design.gains.items()},
            "certificate": {k: plain(v) for k, v in design.certificate.items()},
        }
    return out
