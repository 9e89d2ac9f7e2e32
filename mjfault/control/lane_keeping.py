r"""Lane-keeping PID with the sensor-fault-tolerant input of seed 001 (eqs. 16-19).

Seed ``001_c599f710974b27ab.txt``, section III:

.. math::

    \bar u = u + u_{FTC}\ (16),\qquad
    u = K_p\varepsilon + K_i\!\int\!\varepsilon + K_d\dot\varepsilon,\quad
    \varepsilon = y_L + \sigma\psi_L\ (17)

    u_{FTC} = K_p\hat f_\varepsilon + K_i\!\int\!\hat f_\varepsilon
              + K_d\dot{\hat f}_\varepsilon\ (18),\qquad
    \hat f = -(F^TF)^{-1}F^T\hat{\bar f}\ (19)

u acts on the *measured* (possibly faulty) epsilon. (18) prints a PID of the
2-vector f-hat giving one steering angle; the only combination that cancels the
fault in (17) is the same weighting as epsilon, so
f-hat_eps = -(f-hat_yL + sigma f-hat_psiL), with the observer's fault estimates
f-hat (= (F^T F)^-1 F^T f-bar-hat; the minus sign of (19) is applied here). With
equal gains and filters, u + u_FTC = PID(eps_measured - f_eps_estimated): the
FTC input is the measurement correction written as a second, separately
recorded PID (the paper's Fig. 6 shows both inputs). Saturation acts on u-bar,
and both integrators stop while u-bar pushes further into a limit.

Sign convention (the plant's): delta_f > 0 steers left, y_L > 0 and psi_L > 0
when the vehicle is left of / turned left of the lane, so stabilising gains of
(17) are negative. The paper gives neither gains nor sigma (ours: see the tests).

Scenario table::

    [controller]
    kind = "lane_keeping"
    input = "steer_front"                # plant input commanded [rad] (default)
    psi_output = "psi_L"                 # measured heading error [rad]
    y_output = "y_L"                     # measured lateral deviation at l_s [m]
    sigma = 1.0                          # [m/rad]
    kp = -0.08                           # [rad/m]
    ki = -0.01                           # [rad/(m s)]
    kd = -0.02                           # [rad s/m]
    derivative_tau = 0.05                # [s] first-order filter of the D term
    limits = [-0.5, 0.5]                 # [rad]
    estimates = { psi_L = "seed001_descriptor/f_psiL", y_L = "seed001_descriptor/f_yL" }

``ftc`` (constructor, the scenario's ``--set ftc=true|false``): True adds (18).

``signals`` (recorded under /control/internal): ``u_nominal`` (u of (17)),
``u_ftc`` (u_FTC of (18), 0 without FTC) [rad] -- seed 001's Fig. 6 --,
``eps`` (the measured epsilon of (17)) [m], ``f_eps`` (f-hat_eps of (19)) [m].
"""

from __future__ import annotations

import math

import numpy as np

from mjfault.control.base import Controller, register_controller
from mjfault.control.pid import _number, pid_gains
from mjfault.errors import ConfigError
from mjfault.spec import check_keys

_KEYS = {"kind", "input", "psi_output", "y_output", "sigma", "kp", "ki", "kd", "derivative_tau",
         "limits", "estimates"}


def _ref(text, where):
    if not isinstance(text, str) or text.count("/") != 1 or not all(text.split("/")):
        raise ConfigError(f"{where} = {text!r}: expected '<observer>/<fault>'")
    return tuple(text.split("/"))


def ftc_flag(ftc, where: str) -> bool:
    """True/False, or the project's FTC mode strings ('none' = off, 'sensor' = on)."""
    if isinstance(ftc, bool):
        return ftc
    if ftc in ("none", "false", "off"):
        return False
    if ftc in ("sensor", "true", "on"):
        return True
    raise ConfigError(f"{where}: ftc = {ftc!r}; allowed: true, false, 'none', 'sensor'")


class _PIDState:
    """One discrete PID channel (rectangular integral, filtered backward-difference D)."""

    __slots__ = ("integral", "derivative", "prev")

    def __init__(self):
        self.reset()

    def reset(self):
        self.integral = 0.0
        self.derivative = 0.0
        self.prev = None


class LaneKeepingController(Controller):
    """PID (17) on eps = y_L + sigma psi_L with the FTC input (16), (18)-(19), switchable."""

    def __init__(self, spec: dict, where: str, input_names, output_names, ftc=False):
        where = f"{where}: controller"
        if not isinstance(spec, dict):
            raise ConfigError(f"{where}: expected a table")
        check_keys(spec, where, _KEYS)
        input_names, output_names = tuple(input_names), tuple(output_names)

        def channel(key, default, names, what):
            name = spec.get(key, default)
            if name not in names:
                raise ConfigError(f"{where}: key {key!r} = {name!r}; allowed {what}: {', '.join(names)}")
            return names.index(name)

        self.iu = channel("input", "steer_front", input_names, "inputs")
        self.ipsi = channel("psi_output", "psi_L", output_names, "outputs")
        self.iy = channel("y_output", "y_L", output_names, "outputs")
        self.sigma = _number(spec, "sigma", where)
        if not self.sigma > 0:  # eps = y_L + sigma psi_L (17): the look-ahead weighting of the heading
            raise ConfigError(f"{where}: key 'sigma' = {self.sigma!r}: must be > 0 [m/rad]")
        self.kp, self.ki, self.kd, self.tau, self.lo, self.hi = pid_gains(spec, where)
        self.ftc = ftc_flag(ftc, where)
        self.estimates = None
        if self.ftc:
            est = spec.get("estimates")
            if not isinstance(est, dict) or set(est) != {"psi_L", "y_L"}:
                raise ConfigError(f"{where}.estimates = {est!r}: ftc needs a table with exactly "
                                  "psi_L = '<observer>/<fault>' and y_L = '<observer>/<fault>'")
            self.estimates = (_ref(est["psi_L"], f"{where}.estimates.psi_L"),
                              _ref(est["y_L"], f"{where}.estimates.y_L"))
        self.where = where
        self.dt = None
        self.signals = {"u_nominal": 0.0, "u_ftc": 0.0, "eps": 0.0, "f_eps": 0.0}
        self._nominal = _PIDState()
        self._fault = _PIDState()
        self.reset()

    def bind(self, control_dt: float) -> None:
        if not (isinstance(control_dt, (int, float)) and math.isfinite(control_dt) and control_dt > 0):
            raise ConfigError(f"{self.where}: control_dt = {control_dt!r}; allowed: > 0")
        self.dt = float(control_dt)

    def check_references(self, observers) -> None:
        if self.estimates is None:
            return
        known = {f"{o.name}/{f}" for o in observers for f in o.fault_names}
        for (obs, name), key in zip(self.estimates, ("psi_L", "y_L")):
            if f"{obs}/{name}" not in known:
                raise ConfigError(f"{self.where}.estimates.{key} = '{obs}/{name}': no such fault "
                                  f"estimate; available: {', '.join(sorted(known)) or 'none'}")

    def reset(self) -> None:
        self._nominal.reset()
        self._fault.reset()
        self.eps = 0.0  # measured epsilon of (17)
        self.f_eps = 0.0  # f-hat_eps of (18)-(19)
        self.u_nominal = 0.0  # u of (17)
        self.u_ftc = 0.0  # u_FTC of (18)

    def _pid(self, s: _PIDState, e: float) -> float:
        dt = self.dt
        raw = 0.0 if s.prev is None else (e - s.prev) / dt
        s.prev = e
        s.derivative += dt / (self.tau + dt) * (raw - s.derivative)
        return self.kp * e + self.ki * s.integral + self.kd * s.derivative

    def command(self, t: float, y: np.ndarray, estimates, out: np.ndarray) -> None:
        if self.dt is None:
            raise ConfigError(f"{self.where}: bind(control_dt) was not called")
        eps = float(y[self.iy]) + self.sigma * float(y[self.ipsi])
        self.eps = eps
        u = self._pid(self._nominal, eps)
        uf = 0.0
        f_eps = 0.0
        if self.estimates is not None:
            (o1, n1), (o2, n2) = self.estimates
            try:
                f_psi = estimates[o1].faults[n1]
                f_y = estimates[o2].faults[n2]
            except KeyError:
                raise ConfigError(f"{self.where}: estimates {o1}/{n1}, {o2}/{n2} not provided; got "
                                  f"{ {o: sorted(e.faults) for o, e in estimates.items()} }") from None
            f_eps = -(f_y + self.sigma * f_psi)  # eq. (19), weighted as epsilon
            uf = self._pid(self._fault, f_eps)
        self.f_eps = f_eps
        self.u_nominal, self.u_ftc = u, uf
        sig = self.signals
        sig["u_nominal"], sig["u_ftc"], sig["eps"], sig["f_eps"] = u, uf, eps, f_eps
        total = u + uf
        # conditional integration: stop both integrators while pushing into a limit
        e_tot = eps + f_eps
        push_hi = total >= self.hi and self.ki * e_tot > 0
        push_lo = total <= self.lo and self.ki * e_tot < 0
        if not (push_hi or push_lo):
            self._nominal.integral += eps * self.dt
            if self.estimates is not None:
                self._fault.integral += f_eps * self.dt
        out[:] = 0.0
        out[self.iu] = min(max(total, self.lo), self.hi)

    @classmethod
    def rows(cls, controllers, times):
        return LaneKeepingControllerRows(controllers)


class LaneKeepingControllerRows:
    """N runs' :class:`LaneKeepingController` as rows: every float operation of ``command``,
    elementwise per run."""

    def __init__(self, controllers):
        c0 = controllers[0]
        for c in controllers:
            if (c.iu, c.ipsi, c.iy, c.estimates) != (c0.iu, c0.ipsi, c0.iy, c0.estimates):
                raise ConfigError("LaneKeepingController rows: the runs' controllers differ in structure")
        self.iu, self.ipsi, self.iy, self.estimates = c0.iu, c0.ipsi, c0.iy, c0.estimates
        N = len(controllers)
        for k in ("sigma", "kp", "ki", "kd", "tau", "lo", "hi", "dt"):
            setattr(self, k, np.array([getattr(c, k) for c in controllers], dtype=float))
        self.a = self.dt / (self.tau + self.dt)
        # (integral, derivative, previous error) of the nominal and the fault channel
        self._nominal = [np.zeros(N), np.zeros(N), np.zeros(N)]
        self._fault = [np.zeros(N), np.zeros(N), np.zeros(N)]
        self.signals = {k: np.zeros(N) for k in ("u_nominal", "u_ftc", "eps", "f_eps")}

    def _pid(self, s, e, first: bool):
        raw = np.zeros_like(e) if first else (e - s[2]) / self.dt
        s[2] = e
        s[1] = s[1] + self.a * (raw - s[1])
        return self.kp * e + self.ki * s[0] + self.kd * s[1]

    def command(self, k: int, t: float, Y, estimates, out) -> None:
        eps = Y[:, self.iy] + self.sigma * Y[:, self.ipsi]
        u = self._pid(self._nominal, eps, k == 0)
        if self.estimates is not None:
            (o1, n1), (o2, n2) = self.estimates
            f_eps = -(estimates[o2].faults[n2] + self.sigma * estimates[o1].faults[n1])  # eq. (19)
            uf = self._pid(self._fault, f_eps, k == 0)
        else:
            f_eps, uf = np.zeros_like(eps), np.zeros_like(eps)
        sig = self.signals
        sig["u_nominal"][:], sig["u_ftc"][:], sig["eps"][:], sig["f_eps"][:] = u, uf, eps, f_eps
        total = u + uf
        e_tot = eps + f_eps
        go = ~(((total >= self.hi) & (self.ki * e_tot > 0)) | ((total <= self.lo) & (self.ki * e_tot < 0)))
        self._nominal[0] = np.where(go, self._nominal[0] + eps * self.dt, self._nominal[0])
        if self.estimates is not None:
            self._fault[0] = np.where(go, self._fault[0] + f_eps * self.dt, self._fault[0])
        out[:] = 0.0
        out[:, self.iu] = np.minimum(np.maximum(total, self.lo), self.hi)


@register_controller("lane_keeping", ftc_modes=(False, True))
def _lane_keeping(spec, where, context):
    return LaneKeepingController(spec, where, context.input_names, context.output_names, ftc=context.ftc)
