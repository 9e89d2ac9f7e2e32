"""PID position control and seed 000's fault compensation around it (section 5).

Scenario table::

    ftc = "none"            # top level: "none" | "sensor" | "actuator-sensor"

    [controller]
    kind = "pid"
    input = "pump"          # the commanded input channel
    output = "position"     # the measured output that tracks the reference
    reference = { kind = "expression", expr = "1.5*sin(0.975*t) + 1.5" }
    kp = 1.0
    ki = 0.0
    kd = 0.0
    derivative_tau = 0.0    # s, first-order filter of the error derivative (0: none)
    derivative_output = "velocity"   # optional: D term from this measured rate
                                     # (d/dt of the reference minus it) instead of
                                     # differencing the error
    limits = [-1.0, 1.0]    # optional output saturation (the integrator stops at it)

    [controller.compensation]           # used by ftc = "sensor" / "actuator-sensor"
    actuator = { estimate = "smo/fa", gain = 1.0, residual = "smo/r", threshold = 0.01 }
    sensor = { estimates = { position = "uio/fp", velocity = "uio/fv" },
               residual = "uio/r", threshold = 0.01, release = 0.001, hold = 0.5 }

Fault compensation (seed 000, section 5): the binary decision of section 5.1
is ``residual > threshold`` (the residual of eq. (81), computed by the named
observer); while it is 1,

* sensor compensation (83): the controller uses ``y_c = y - S f̂`` instead of
  ``y`` on the outputs listed in ``sensor.estimates``;
* actuator compensation (82): ``u = u_PID - u_f`` with ``u_f = K_a f̂a`` and
  ``K_a = Θ⁺F`` given as ``gain`` (it cancels ``F fa`` through ``Θ u``).

``ftc = "sensor"`` uses only the first, ``"actuator-sensor"`` both.
"""

from __future__ import annotations

import math

import numpy as np

from mjfault.control.base import Controller, register_controller
from mjfault.errors import ConfigError
from mjfault.spec import check_keys

FTC_MODES = ("none", "sensor", "actuator-sensor")
_PID_KEYS = {"kind", "input", "output", "reference", "kp", "ki", "kd", "derivative_tau",
             "derivative_output", "limits", "compensation"}


def pid_gains(spec: dict, where: str) -> tuple[float, float, float, float, float, float]:
    """kp (required), ki, kd, derivative_tau (default 0) and limits = [low, high] (default
    unbounded) of a PID table, checked: what every PID-like controller reads."""
    kp = _number(spec, "kp", where)
    ki = _number(spec, "ki", where, 0.0)
    kd = _number(spec, "kd", where, 0.0)
    tau = _number(spec, "derivative_tau", where, 0.0, minimum=0.0)
    limits = spec.get("limits", [-math.inf, math.inf])
    if (not isinstance(limits, list) or len(limits) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in limits)
            or not limits[0] < limits[1]):
        raise ConfigError(f"{where}: key 'limits' = {limits!r}: expected [low, high] with low < high")
    return kp, ki, kd, tau, float(limits[0]), float(limits[1])


def _number(spec: dict, key: str, where: str, default: float | None = None, minimum: float | None = None):
    if key not in spec:
        if default is None:
            raise ConfigError(f"{where}: missing key {key!r}")
        return float(default)
    value = spec[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where}: key {key!r} = {value!r}: expected a finite number")
    if minimum is not None and value < minimum:
        raise ConfigError(f"{where}: key {key!r} = {value!r}: must be >= {minimum}")
    return float(value)


def _name(spec: dict, key: str, where: str, allowed: tuple[str, ...]) -> str:
    value = spec.get(key)
    if value not in allowed:
        raise ConfigError(f"{where}: key {key!r} = {value!r}; allowed: {', '.join(allowed)}")
    return value


def _estimate_ref(text, where: str) -> tuple[str, str]:
    if not isinstance(text, str) or text.count("/") != 1 or not all(text.split("/")):
        raise ConfigError(f"{where} = {text!r}: expected '<observer>/<name>'")
    observer, name = text.split("/")
    return observer, name


class _Compensation:
    """One compensation channel: an estimate switched on by a residual (section 5.1).

    The binary decision is 1 once the residual exceeds ``threshold``; it
    returns to 0 only after the residual has stayed at or below ``release``
    (default: the threshold) for ``hold`` seconds (default 0: the paper's
    memoryless decision). Hysteresis keeps compensating a fault whose size
    dips below the threshold without lowering the threshold into the noise.
    """

    def __init__(self, spec, where: str, estimate_keys: tuple[str, ...]):
        if not isinstance(spec, dict):
            raise ConfigError(f"{where} must be a table")
        allowed = set(estimate_keys) | {"residual", "threshold", "gain", "release", "hold"}
        check_keys(spec, where, allowed)
        self.residual = _estimate_ref(spec.get("residual"), f"{where}.residual")
        self.threshold = _number(spec, "threshold", where, minimum=0.0)
        self.release = _number(spec, "release", where, self.threshold, minimum=0.0)
        if self.release > self.threshold:
            raise ConfigError(f"{where}: key 'release' = {self.release!r} must be <= threshold = {self.threshold!r}")
        self.hold = _number(spec, "hold", where, 0.0, minimum=0.0)
        self.where = where
        self.reset()

    def reset(self) -> None:
        self.state = False
        self.quiet_since = None

    def on(self, estimates, t: float) -> bool:
        observer, name = self.residual
        r = _lookup(estimates, observer, "residuals", name, self.where)
        if r > self.threshold:
            self.state, self.quiet_since = True, None
        elif self.state:
            if r > self.release:
                self.quiet_since = None
            elif self.quiet_since is None:
                self.quiet_since = t
            if self.quiet_since is not None and t - self.quiet_since >= self.hold:
                self.state, self.quiet_since = False, None
        return self.state


def _lookup(estimates, observer: str, group: str, name: str, where: str) -> float:
    try:
        return getattr(estimates[observer], group)[name]
    except KeyError:
        raise ConfigError(
            f"{where}: no {group[:-1]} {observer}/{name}; the observers are "
            f"{', '.join(f'{o}: {sorted(getattr(e, group))}' for o, e in estimates.items()) or 'none'}"
        ) from None


class PID(Controller):
    """Discrete PID with output saturation, conditional-integration anti-windup
    and the optional fault compensation of seed 000 (eqs. 81-83)."""

    def __init__(self, spec: dict, where: str, input_names, output_names, ftc: str = "none"):
        from mjfault.faults.profiles import make_profile

        where = f"{where}: controller"
        check_keys(spec, where, _PID_KEYS)
        if ftc not in FTC_MODES:
            raise ConfigError(f"{where}: key 'ftc' = {ftc!r}; allowed: {', '.join(FTC_MODES)}")
        self.iu = input_names.index(_name(spec, "input", where, tuple(input_names)))
        self.iy = output_names.index(_name(spec, "output", where, tuple(output_names)))
        self.iv = None
        if "derivative_output" in spec:
            self.iv = output_names.index(_name(spec, "derivative_output", where, tuple(output_names)))
        self._yc = np.zeros(len(output_names))
        if "reference" not in spec:
            raise ConfigError(f"{where}: missing key 'reference' (a profile table)")
        self.reference = make_profile(spec["reference"], f"{where}.reference")
        self.kp, self.ki, self.kd, self.tau, self.lo, self.hi = pid_gains(spec, where)
        self.ftc = ftc
        self.sensor = self.actuator = None
        comp = spec.get("compensation", {})
        if not isinstance(comp, dict) or sorted(set(comp) - {"actuator", "sensor"}):
            extra = sorted(set(comp) - {"actuator", "sensor"}) if isinstance(comp, dict) else []
            found = f"unknown key {extra[0]!r}" if extra else f"got {comp!r}"
            raise ConfigError(f"{where}.compensation: {found}; expected a table with 'actuator' "
                              "and/or 'sensor'")
        if ftc != "none":
            if "sensor" not in comp:
                raise ConfigError(f"{where}.compensation: ftc = {ftc!r} needs a 'sensor' table")
            self.sensor = _Compensation(comp["sensor"], f"{where}.compensation.sensor", ("estimates",))
            estimates = comp["sensor"].get("estimates")
            if not isinstance(estimates, dict) or not estimates:
                raise ConfigError(f"{where}.compensation.sensor.estimates: expected a table output -> '<observer>/<fault>'")
            self.sensor_map = []
            for output, ref in estimates.items():
                if output not in output_names:
                    raise ConfigError(f"{where}.compensation.sensor.estimates: unknown output {output!r}; "
                                      f"available: {', '.join(output_names)}")
                self.sensor_map.append((output_names.index(output),
                                        _estimate_ref(ref, f"{where}.compensation.sensor.estimates.{output}")))
        if ftc == "actuator-sensor":
            if "actuator" not in comp:
                raise ConfigError(f"{where}.compensation: ftc = 'actuator-sensor' needs an 'actuator' table")
            self.actuator = _Compensation(comp["actuator"], f"{where}.compensation.actuator", ("estimate",))
            self.actuator_ref = _estimate_ref(comp["actuator"].get("estimate"),
                                              f"{where}.compensation.actuator.estimate")
            self.ka = _number(comp["actuator"], "gain", f"{where}.compensation.actuator")
        self.where = where
        self.dt = None
        self.sensor_on = False
        self.actuator_on = False
        self.reset()

    def bind(self, control_dt: float) -> None:
        self.dt = float(control_dt)

    def check_references(self, observers) -> None:
        """Every '<observer>/<name>' the compensation uses must exist (checked
        before the run, not when the switch first fires)."""
        known = {"faults": {f"{o.name}/{f}" for o in observers for f in o.fault_names},
                 "residuals": {f"{o.name}/{r}" for o in observers for r in o.residual_names}}
        refs = []
        if self.sensor is not None:
            refs.append(("residuals", self.sensor.residual, f"{self.where}.compensation.sensor.residual"))
            refs += [("faults", ref, f"{self.where}.compensation.sensor.estimates") for _, ref in self.sensor_map]
        if self.actuator is not None:
            refs.append(("residuals", self.actuator.residual, f"{self.where}.compensation.actuator.residual"))
            refs.append(("faults", self.actuator_ref, f"{self.where}.compensation.actuator.estimate"))
        for group, (observer, name), where in refs:
            if f"{observer}/{name}" not in known[group]:
                raise ConfigError(f"{where} = '{observer}/{name}': no such {group[:-1]}; available: "
                                  f"{', '.join(sorted(known[group])) or 'none'}")

    def reset(self) -> None:
        self.integral = 0.0
        self.derivative = 0.0
        self.e_prev = None
        self.r_prev = None
        self.sensor_on = self.actuator_on = False
        self.error = 0.0
        for switch in (self.sensor, self.actuator):
            if switch is not None:
                switch.reset()

    @classmethod
    def rows(cls, controllers, times):
        return PIDRows(controllers, times)

    def command(self, t: float, y: np.ndarray, estimates, out: np.ndarray) -> None:
        yc = self._yc
        yc[:] = y
        if self.sensor is not None:
            self.sensor_on = self.sensor.on(estimates, t)
            if self.sensor_on:  # eq. (83): y_c = y - S f̂
                for index, (observer, name) in self.sensor_map:
                    yc[index] -= _lookup(estimates, observer, "faults", name, self.where)
        reference = self.reference(t)
        e = reference - float(yc[self.iy])
        self.error = e
        dt = self.dt
        if self.iv is not None:
            rate = 0.0 if self.r_prev is None else (reference - self.r_prev) / dt
            raw_derivative = rate - float(yc[self.iv])
        elif self.e_prev is None:
            raw_derivative = 0.0
        else:
            raw_derivative = (e - self.e_prev) / dt
        self.e_prev = e
        self.r_prev = reference
        a = dt / (self.tau + dt)
        self.derivative += a * (raw_derivative - self.derivative)
        u = self.kp * e + self.ki * self.integral + self.kd * self.derivative
        # integrate only while the output is not pushing further into a limit
        if (u < self.hi or e < 0.0) and (u > self.lo or e > 0.0):
            self.integral += e * dt
        if self.actuator is not None:
            self.actuator_on = self.actuator.on(estimates, t)
            if self.actuator_on:
                observer, name = self.actuator_ref
                u -= self.ka * _lookup(estimates, observer, "faults", name, self.where)
        out[:] = 0.0
        out[self.iu] = min(max(u, self.lo), self.hi)


class _SwitchRows:
    """:class:`_Compensation`'s decision over rows (the same comparisons, per run)."""

    def __init__(self, switches):
        self.residual = switches[0].residual
        if any(sw.residual != self.residual for sw in switches):
            raise ConfigError("PID rows: the runs' compensation switches read different residuals")
        self.threshold, self.release, self.hold = (np.array([getattr(sw, k) for sw in switches])
                                                   for k in ("threshold", "release", "hold"))
        self.state = np.zeros(len(switches), dtype=bool)
        self.quiet = np.full(len(switches), np.nan)  # quiet_since, NaN for None

    def on(self, estimates, t: float) -> np.ndarray:
        observer, name = self.residual
        r = estimates[observer].residuals[name]
        above = r > self.threshold
        was = self.state
        waiting = ~above & was
        quiet = np.where(above | (waiting & (r > self.release)), np.nan, self.quiet)
        quiet = np.where(waiting & ~(r > self.release) & np.isnan(quiet), t, quiet)
        off = waiting & ~np.isnan(quiet) & (t - quiet >= self.hold)
        self.state = above | (was & ~off)
        self.quiet = np.where(off, np.nan, quiet)
        return self.state


class PIDRows:
    """N runs' :class:`PID` as rows: every float operation of ``command``, elementwise per run."""

    def __init__(self, pids, times):
        p0 = pids[0]
        same = ("iu", "iy", "iv", "ftc")
        for p in pids:
            if any(getattr(p, k) != getattr(p0, k) for k in same) or \
                    (p.sensor is not None and p.sensor_map != p0.sensor_map) or \
                    (p.actuator is not None and p.actuator_ref != p0.actuator_ref):
                raise ConfigError("PID rows: the runs' controllers differ in structure")
        self.iu, self.iy, self.iv = p0.iu, p0.iy, p0.iv
        N = len(pids)
        for k in ("kp", "ki", "kd", "tau", "lo", "hi", "dt"):
            setattr(self, k, np.array([getattr(p, k) for p in pids], dtype=float))
        self.ref = np.stack([p.reference.sample(times) for p in pids], axis=1)  # (n, N)
        self.sensor = None if p0.sensor is None else _SwitchRows([p.sensor for p in pids])
        self.sensor_map = getattr(p0, "sensor_map", [])
        self.actuator = None if p0.actuator is None else _SwitchRows([p.actuator for p in pids])
        if self.actuator is not None:
            self.actuator_ref = p0.actuator_ref
            self.ka = np.array([p.ka for p in pids])
        self.integral, self.derivative = np.zeros(N), np.zeros(N)
        self.e_prev, self.r_prev = np.zeros(N), np.zeros(N)
        self.a = self.dt / (self.tau + self.dt)
        self.signals = {}

    def command(self, k: int, t: float, Y, estimates, out) -> None:
        yc = Y.copy()
        if self.sensor is not None:
            on = self.sensor.on(estimates, t)
            for index, (observer, name) in self.sensor_map:  # eq. (83): y_c = y - S f
                yc[:, index] = np.where(on, yc[:, index] - estimates[observer].faults[name], yc[:, index])
        reference = self.ref[k]
        e = reference - yc[:, self.iy]
        if self.iv is not None:
            rate = np.zeros_like(e) if k == 0 else (reference - self.r_prev) / self.dt
            raw = rate - yc[:, self.iv]
        elif k == 0:
            raw = np.zeros_like(e)
        else:
            raw = (e - self.e_prev) / self.dt
        self.e_prev, self.r_prev = e, reference
        self.derivative += self.a * (raw - self.derivative)
        u = self.kp * e + self.ki * self.integral + self.kd * self.derivative
        # integrate only while the output is not pushing further into a limit
        go = ((u < self.hi) | (e < 0.0)) & ((u > self.lo) | (e > 0.0))
        self.integral = np.where(go, self.integral + e * self.dt, self.integral)
        if self.actuator is not None:
            on = self.actuator.on(estimates, t)
            observer, name = self.actuator_ref
            u = np.where(on, u - self.ka * estimates[observer].faults[name], u)
        out[:] = 0.0
        out[:, self.iu] = np.minimum(np.maximum(u, self.lo), self.hi)


@register_controller("pid", ftc_modes=FTC_MODES)
def _pid(spec, where, context):
    return PID(spec, where, context.input_names, context.output_names, ftc=context.ftc)
