r"""Seed 003's adaptive sliding-mode control (19), (22)-(23), with the FDO/DO estimates.

Scenario table::

    ftc = "fault-disturbance"    # top level: "none" | "fault-disturbance"

    [controller]
    kind = "uav_smc"
    model = 1                 # section 5's Model 1 or 2: which design (W, V, lambda, eta, h)
    observer = "fdo"          # the composite observer whose F̂, d̂ (22) uses
    fault = "F"               # its fault and disturbance names
    disturbance = "d"
    reaching_rate = 2.0       # kappa [1/s]: alpha of (22) = kappa / (B1^T P3 B1)
    boundary_layer = 0.05     # phi [deg]: sgn(s) of (22) -> sat(sigma / phi)
    h = 1.0                   # adaptation gain of (23) (in sigma units, below)
    thrust = { kp = 20.0, ki = 2.0 }   # optional autothrottle on airspeed (ours)

Law (22) with the minus signs the extraction lost restored from the proof of
Theorem 4 (26), which it must satisfy, for x and u as deviations from the trim:

.. math::

    u = -\alpha s - (B_1^T P_3 B_1)^{-1} B_1^T P_3 (A x + B_2 \hat d)
        - \hat\theta_d \|H\| \,\mathrm{sgn}(s) - \hat F, \qquad
    \dot{\hat\theta}_d = h \|H\| |s| \quad (23)

with :math:`s = B_1^T P_3 x` (19) and :math:`H = (B_1^T P_3 B_1)^{-1} B_1^T
P_3 B_2`. With this u, :math:`(B_1^T P_3 B_1)^{-1}\dot s = -\alpha s - e_F + H
e_d - \hat\theta_d \|H\|\mathrm{sgn}(s)`, the first line of (26).

What is ours (the paper leaves it open or it cannot run as printed):

* **Scale.** P3 is defined up to the scale of (20) (the paper's is
  :math:`\sim 10^{-6}`), so s, alpha and h only mean something together with
  it. We work with :math:`\sigma = (B_1^T P_3 B_1)^{-1} s` (degrees of
  elevator, independent of P3's scale): :math:`\dot\sigma = -\kappa\sigma
  + \dots`, i.e. :math:`\alpha = \kappa / (B_1^T P_3 B_1)`; (23) is applied
  as :math:`\dot{\hat\theta}_d = h \|H\| |\sigma|` with h = 1 (ours, both
  models): the printed h (1, 1e-6) belongs to the paper's P3 scale; applied to
  sigma, 1e-6 leaves Model 2's adaptation inert.
* **Boundary layer.** :math:`\mathrm{sgn}(s)` is replaced by
  :math:`\mathrm{sat}(\sigma/\phi)` and (23) adapts only while
  :math:`|\sigma| > \phi` (a dead zone): with sampled control and noisy
  measurements the pure sign chatters at the control rate and (23) grows
  :math:`\hat\theta_d` without bound. The sliding variable is published as
  the controller signals ``s`` (as in (19)) and ``sigma``; the boundary
  layer the issue asks to state is :math:`|\sigma| \le \phi`.
* ``ftc = "none"``: the same law with :math:`\hat F = \hat d = 0` (the SMC
  alone, what the estimates are compared against).
* **Thrust.** Model (26) has one input (the elevator), yet Figs. 5 and 10
  plot a thrust: here thrust = trim thrust + an optional PI on the airspeed
  error (it acts only on the MuJoCo plant; the nominal plant has no thrust
  column). Both commands are clipped to the actuator ranges of the MJCF.
"""

from __future__ import annotations

import math

import numpy as np

from mjfault.control.base import Controller, register_controller
from mjfault.design_models.uav_longitudinal import (ELEVATOR_LIMIT_DEG, STATE_NAMES, THRUST_MAX, model_parameters,
                                                     trim)
from mjfault.errors import ConfigError
from mjfault.spec import check_keys
from mjfault.kernels import matvec

UAV_FTC_MODES = ("none", "fault-disturbance")
_KEYS = {"kind", "model", "observer", "fault", "disturbance", "reaching_rate", "boundary_layer",
         "h", "thrust", "decay", "design_model"}


def _number(spec, key, where, default, minimum=0.0, strict=True):
    value = spec.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where}: key {key!r} = {value!r}: expected a finite number")
    if value < minimum or (strict and value == minimum):
        raise ConfigError(f"{where}: key {key!r} = {value!r}: must be {'>' if strict else '>='} {minimum}")
    return float(value)


class UavSMC(Controller):
    """Adaptive sliding-mode control (22)-(23) of seed 003 for ``uav_longitudinal``."""

    kind = "uav_smc"

    def __init__(self, spec: dict, where: str, input_names, output_names, ftc: str = "none"):
        from mjfault.observers.uav_composite import uav_composite_design

        where = f"{where}: controller"
        check_keys(spec, where, _KEYS)
        if ftc not in UAV_FTC_MODES:
            raise ConfigError(f"{where}: ftc = {ftc!r}; allowed for kind 'uav_smc': {', '.join(UAV_FTC_MODES)}")
        model = spec.get("model", 1)
        if model not in (1, 2) or isinstance(model, bool):
            raise ConfigError(f"{where}: key 'model' = {model!r}; allowed: 1, 2 (seed 003 section 5)")
        missing = [n for n in STATE_NAMES if n not in output_names]
        if missing or "elevator" not in input_names or "thrust" not in input_names:
            raise ConfigError(f"{where}: kind 'uav_smc' needs outputs {', '.join(STATE_NAMES)} and inputs "
                              f"thrust, elevator; the plant has {', '.join(output_names)} / {', '.join(input_names)}")
        self.ftc = ftc
        self.observer = spec.get("observer", "fdo")
        self.fault = spec.get("fault", "F")
        self.disturbance = spec.get("disturbance", "d")
        for key in ("observer", "fault", "disturbance"):
            if not isinstance(getattr(self, key), str) or not getattr(self, key):
                raise ConfigError(f"{where}: key {key!r} = {spec.get(key)!r}: expected a name")
        params = model_parameters(model)
        self.h = _number(spec, "h", where, params["h"])
        self.kappa = _number(spec, "reaching_rate", where, 2.0)
        self.phi = _number(spec, "boundary_layer", where, 0.05)
        decay = _number(spec, "decay", where, params["decay"])
        thrust = spec.get("thrust", {})
        if not isinstance(thrust, dict) or set(thrust) - {"kp", "ki"}:
            raise ConfigError(f"{where}: key 'thrust' = {thrust!r}: expected a table with kp, ki")
        self.kp_T = _number(thrust, "kp", where + ".thrust", 0.0, strict=False)
        self.ki_T = _number(thrust, "ki", where + ".thrust", 0.0, strict=False)
        self.model, self.decay = model, decay
        self.design_model = spec.get("design_model", "paper")
        if self.design_model not in ("paper", "identified"):
            raise ConfigError(f"{where}: key 'design_model' = {self.design_model!r}; allowed: paper, identified")
        if self.design_model == "paper":
            self._use(uav_composite_design(model, decay))
        elif ftc == "none":
            raise ConfigError(f"{where}: design_model = 'identified' takes the observer's identified design: "
                              "it needs an FTC mode (ftc != 'none') and that observer")
        else:
            self.design = None  # the observer's, in check_references
        tr = trim()
        self._x_trim = tr.x_paper
        self._T_trim, self._de_trim = float(tr.u_paper[0]), float(tr.u_paper[1])
        self._limits_de = (-ELEVATOR_LIMIT_DEG, ELEVATOR_LIMIT_DEG)
        self._limits_T = (0.0, THRUST_MAX)
        self._iy = np.array([output_names.index(n) for n in STATE_NAMES])
        self._iT, self._ie = input_names.index("thrust"), input_names.index("elevator")
        self._x2, self._s2 = np.zeros((1, 4)), np.zeros((1, 2))
        self._x = self._x2[0]
        self.signals = {"s": 0.0, "sigma": 0.0, "theta_d": 0.0}
        self.dt = None
        self.reset()

    def _use(self, design) -> None:
        """(22)-(23)'s gains from the observers' LMI design (G, H and B1' P3 B1 depend on it)."""
        g = design.gains
        self.design = design
        self._G = g["G"][0]
        self._GA = (g["G"] @ design.A)[0]
        self._G2 = np.stack([self._G, self._GA])[None]  # (1, 2, n): sigma and G A x in one row kernel
        self._H = float(g["H"][0, 0])
        self._B1P3B1 = float(g["B1P3B1"][0, 0])
        self.alpha = self.kappa / self._B1P3B1

    def bind(self, control_dt: float) -> None:
        self.dt = float(control_dt)

    def check_references(self, observers) -> None:
        if self.ftc == "none":
            return
        by_name = {o.name: o for o in observers}
        obs = by_name.get(self.observer)
        if obs is None:
            raise ConfigError(f"controller: observer = {self.observer!r} is not an observer of the scenario "
                              f"(ftc = {self.ftc!r}); observers: {', '.join(by_name) or 'none'}")
        design = (getattr(obs, "model", None), getattr(obs, "decay", None), getattr(obs, "design_model", None))
        if design != (self.model, self.decay, self.design_model):
            raise ConfigError(f"controller: model = {self.model}, decay = {self.decay}, design_model = "
                              f"{self.design_model!r} but observer {self.observer!r} was designed with model = "
                              f"{design[0]}, decay = {design[1]}, design_model = {design[2]!r}: "
                              "(22) must use the observers' design (P3 depends on eta)")
        if self.fault not in obs.fault_names or self.disturbance not in obs.disturbance_names:
            raise ConfigError(f"controller: observer {self.observer!r} estimates faults {obs.fault_names} and "
                              f"disturbances {obs.disturbance_names}; the controller needs "
                              f"{self.fault!r} and {self.disturbance!r}")
        if self.design is None:
            self._use(obs.design)

    def reset(self) -> None:
        self.theta = 0.0
        self._integral = 0.0
        for key in self.signals:
            self.signals[key] = 0.0

    @classmethod
    def rows(cls, controllers, times):
        return UavSMCRows(controllers, times)

    def command(self, t: float, y: np.ndarray, estimates, out: np.ndarray) -> None:
        x = self._x
        np.asarray(y, dtype=float).take(self._iy, out=x)
        x -= self._x_trim
        if self.ftc == "none":
            F_hat = d_hat = 0.0
        else:
            est = estimates[self.observer]
            F_hat = est.faults[self.fault]
            d_hat = est.disturbances[self.disturbance]
        matvec(self._G2, self._x2, self._s2)
        sigma, GAx = self._s2.item(0), self._s2.item(1)
        phi = self.phi
        sat = sigma / phi if -phi < sigma < phi else math.copysign(1.0, sigma)
        H = self._H
        du = (-self.kappa * sigma - GAx - H * d_hat
              - self.theta * abs(H) * sat - F_hat)
        de = min(max(self._de_trim + du, self._limits_de[0]), self._limits_de[1])
        # (23) with a dead zone: adapt only outside the boundary layer
        if abs(sigma) > phi:
            self.theta += self.h * abs(H) * abs(sigma) * self.dt
        err = -x[0]  # airspeed error [m/s]
        T = self._T_trim + self.kp_T * err + self.ki_T * self._integral
        T_clipped = min(max(T, self._limits_T[0]), self._limits_T[1])
        if T == T_clipped:  # no wind-up against the thrust limits
            self._integral += err * self.dt
        out[self._iT] = T_clipped
        out[self._ie] = de
        sig = self.signals
        sig["s"] = sigma * self._B1P3B1
        sig["sigma"] = sigma
        sig["theta_d"] = self.theta


class UavSMCRows:
    """N runs' :class:`UavSMC` as rows: ``command``'s float operations elementwise per run."""

    def __init__(self, controllers, times):
        c0 = controllers[0]
        same = ("ftc", "observer", "fault", "disturbance", "_iT", "_ie")
        if any(getattr(c, k) != getattr(c0, k) for c in controllers for k in same) or \
                any(not np.array_equal(c._iy, c0._iy) for c in controllers):
            raise ConfigError("UavSMC rows: the runs' controllers differ in structure")
        self.ftc, self.observer, self.fault, self.disturbance = c0.ftc, c0.observer, c0.fault, c0.disturbance
        self.iy, self.iT, self.ie = c0._iy, c0._iT, c0._ie
        col = lambda k: np.array([getattr(c, k) for c in controllers], dtype=float)  # noqa: E731
        for k in ("_H", "_B1P3B1", "kappa", "phi", "h", "kp_T", "ki_T", "_T_trim", "_de_trim", "dt"):
            setattr(self, k.lstrip("_"), col(k))
        self.G2 = np.concatenate([c._G2 for c in controllers])
        self.x_trim = np.stack([c._x_trim for c in controllers])
        self.lo_de = np.array([c._limits_de[0] for c in controllers])
        self.hi_de = np.array([c._limits_de[1] for c in controllers])
        self.lo_T = np.array([c._limits_T[0] for c in controllers])
        self.hi_T = np.array([c._limits_T[1] for c in controllers])
        N = len(controllers)
        self.x, self.s2 = np.zeros((N, 4)), np.zeros((N, 2))
        self.theta, self.integral = np.zeros(N), np.zeros(N)
        self.signals = {"s": np.zeros(N), "sigma": np.zeros(N), "theta_d": np.zeros(N)}

    def command(self, k: int, t: float, Y, estimates, out) -> None:
        np.subtract(Y[:, self.iy], self.x_trim, out=self.x)
        if self.ftc == "none":
            F_hat = d_hat = 0.0
        else:
            est = estimates[self.observer]
            F_hat, d_hat = est.faults[self.fault], est.disturbances[self.disturbance]
        matvec(self.G2, self.x, self.s2)
        sigma, GAx = self.s2[:, 0], self.s2[:, 1]
        phi, H = self.phi, self.H
        with np.errstate(invalid="ignore", divide="ignore"):
            sat = np.where((-phi < sigma) & (sigma < phi), sigma / phi, np.copysign(1.0, sigma))
        du = -self.kappa * sigma - GAx - H * d_hat - self.theta * np.abs(H) * sat - F_hat
        de = np.minimum(np.maximum(self.de_trim + du, self.lo_de), self.hi_de)
        # (23) with a dead zone: adapt only outside the boundary layer
        self.theta = np.where(np.abs(sigma) > phi, self.theta + self.h * np.abs(H) * np.abs(sigma) * self.dt,
                              self.theta)
        err = -self.x[:, 0]  # airspeed error [m/s]
        T = self.T_trim + self.kp_T * err + self.ki_T * self.integral
        T_clipped = np.minimum(np.maximum(T, self.lo_T), self.hi_T)
        self.integral = np.where(T == T_clipped, self.integral + err * self.dt, self.integral)
        out[:, self.iT] = T_clipped
        out[:, self.ie] = de
        sig = self.signals
        np.multiply(sigma, self.B1P3B1, out=sig["s"])
        sig["sigma"][:] = sigma
        sig["theta_d"][:] = self.theta


@register_controller("uav_smc", ftc_modes=UAV_FTC_MODES)
def _uav_smc(spec, where, context):
    return UavSMC(spec, where, context.input_names, context.output_names, ftc=context.ftc)
