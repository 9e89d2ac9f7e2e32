r"""Seed 002's observer-based state feedback (23) for the four-wheel-steering car, with an
optional steering reallocation when an actuator is diagnosed faulty (ours: the paper's
stated future work).

Scenario table::

    ftc = "none"                 # top level: "none" | "reallocation" (CAR_4WS_FTC_MODES)

    [controller]
    kind = "car_4ws"
    observer = "hinf"            # the car_4ws_hinf observer whose xhat and f_hat are used
    angle_limits = [0.6, 0.2]    # |road-wheel angle| limits front, rear [rad] (the MJCF ctrlrange)
    rate_limit = 0.8             # steering rate limit [rad/s] (the MJCF servos' user[0])
    [controller.feedforward.steer_front]   # u_ff: one profile per input (mjfault.faults.profiles)
    kind = "piecewise"
    pieces = [...]
    [controller.reallocation]
    thresholds = [0.0032, 0.0017]   # |f_hat| above which front / rear is diagnosed faulty [rad],
                                    # or {nominal = [..], mujoco = [..]} (each plant's healthy runs)
    faulty = "compensate"        # or "hold"
    weights = [1.0, 1.0]         # yaw moment, lateral force (normalised rows of B)
    regularization = 1e-4        # rho of the QP
    filter_tau = 0.2             # low-pass of f_hat for the diagnosis and the QP [s]

Law (23) with a feed-forward (the paper's CarSim driver is not given):

.. math::

    u_{nom}(t) = u_{ff}(t) - M\hat x, \qquad M = \gamma B^T Q \ (\text{Theorem 1})

with :math:`\hat x = (\hat\omega_r, \hat\beta)` the observer's estimate (its
``outputs``). ``ftc = "none"``: u = u_nom clipped to the angle limits.

Reference (published as the signal ``r_ref``, and :meth:`reference` for
``metrics.tracking`` with ``state = "yaw_rate"``): the fault-free design model in the same
loop, :math:`\dot x_{ref} = (A - BM)x_{ref} + Bu_{ff} + \tilde\varphi(x_{ref})`, zero-order
hold over each control period (exact for the linear part, phi held), from x_ref(0) = 0.
``yaw_error`` = measured yaw rate - r_ref.

``ftc = "reallocation"``: actuator i is diagnosed faulty while
:math:`|\hat f_i| >` ``thresholds[i]``. Then the desired virtual control is the nominal
one through the design model's B, :math:`v_{des} = Bu_{nom}` (row 1: yaw acceleration, the
yaw moment / I_z; row 2: side-slip rate, the lateral force / (m v_x)), and the commands
solve the QP (osqp, set up once at construction; q and the bounds are updated)

.. math::

    \min_u \|W B(u + \hat f_D) - Wv_{des}\|^2 + \rho\|u - u_{nom}\|^2 \quad
    \text{s.t.}\ |u_i + \hat f_{D,i}| \le \bar\delta_i,\ |u_i| \le \bar\delta_i,\
    |u_i - u_i^-| \le R\,\Delta t

where :math:`\hat f_D` keeps the (low-passed, below) estimates of the diagnosed actuators only (their
deflection is :math:`u_i + \hat f_i`), W = diag(weights / ||row of B||), u^- the previous
command. ``faulty = "compensate"``: the faulty actuator is still commanded; B is square and
invertible, so without active limits the optimum is plain compensation, :math:`u_i =
u_{nom,i} - \hat f_i`, and the QP only matters when an angle or rate limit binds (then it
trades yaw moment against lateral force by the weights); ``"hold"``: it is frozen at its command
when it was diagnosed (u_i fixed, deflection u_i + f_hat_i) and the healthy actuator alone
meets v_des in the weighted least-squares sense.

Low-pass (ours): the diagnosis and the QP use :math:`\hat f` through 1/(1 + T_f s),
T_f = ``filter_tau``. Without it the compensation is unstable on MuJoCo: the observer
reads the servo lag as a fault, :math:`\hat f \approx f - \tau_s s\,u` (tau_s = 40 ms),
so :math:`u = u_{nom} - \hat f` gives :math:`(1 - \tau_s s)u = u_{nom} - f`, a pole at
+1/tau_s = +25 rad/s; with the filter the pole is at -1/(T_f - tau_s), stable for
T_f > tau_s (measured: without it, FAR 62-90 % and the yaw rate off by up to 33 deg/s).
Signals: ``front_faulty``,
``rear_faulty`` (0/1), ``qp_status`` (osqp status value, 0 when no QP was solved).
"""

from __future__ import annotations

import math

import numpy as np

from mjfault.control.base import Controller, register_controller
from mjfault.errors import ConfigError
from mjfault.spec import check_keys
from mjfault.kernels import compiled, dot, matvec
from mjfault.linear import discretize

CAR_4WS_FTC_MODES = ("none", "reallocation")
FAULTY_MODES = ("compensate", "hold")
_KEYS = {"kind", "observer", "feedforward", "angle_limits", "rate_limit", "reallocation"}
_REALLOC_KEYS = {"thresholds", "faulty", "weights", "regularization", "filter_tau"}
INPUTS = ("steer_front", "steer_rear")
_TABLE_CHUNK = 2048  # reference-table growth [control steps]
_FIRST_CHUNK: dict = {}  # (reference model, feedforward) -> its first table chunk (read-only)


def _pos(value, key, where):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{where}: key {key!r} = {value!r}; allowed: a finite number > 0")
    return float(value)


def _pair(value, key, where):
    if not isinstance(value, list) or len(value) != 2:
        raise ConfigError(f"{where}: key {key!r} = {value!r}; allowed: a list of 2 numbers > 0 (front, rear)")
    return np.array([_pos(v, key, where) for v in value])


class Car4WSController(Controller):
    """u = u_ff - M xhat (23) of seed 002, optionally with the QP steering reallocation."""

    kind = "car_4ws"

    def __init__(self, spec: dict, where: str, input_names, output_names, ftc="none",
                 plant_kind: str = "mujoco"):
        from mjfault.faults.profiles import make_profile

        where = f"{where}: controller"
        check_keys(spec, where, _KEYS)
        if isinstance(ftc, bool) or ftc not in CAR_4WS_FTC_MODES:
            raise ConfigError(f"{where}: ftc = {ftc!r}; allowed for kind 'car_4ws': {', '.join(CAR_4WS_FTC_MODES)}")
        missing = [n for n in INPUTS if n not in input_names] + [
            n for n in ("yaw_rate",) if n not in output_names]
        if missing:
            raise ConfigError(f"{where}: kind 'car_4ws' needs inputs {', '.join(INPUTS)} and output yaw_rate; "
                              f"missing: {', '.join(missing)}")
        self.ftc = ftc
        self.observer = spec.get("observer", "hinf")
        if not isinstance(self.observer, str) or not self.observer:
            raise ConfigError(f"{where}: key 'observer' = {self.observer!r}; allowed: an observer name")
        self.ii = np.array([input_names.index(n) for n in INPUTS], dtype=np.intp)
        self.iy = output_names.index("yaw_rate")
        self.nu = len(input_names)
        ff = spec.get("feedforward", {})
        if not isinstance(ff, dict):
            raise ConfigError(f"{where}: key 'feedforward' = {ff!r}; allowed: a table input name -> profile")
        bad = sorted(set(ff) - set(INPUTS))
        if bad:
            raise ConfigError(f"{where}: feedforward.{bad[0]}: unknown input; allowed: {', '.join(INPUTS)}")
        self._ff = [make_profile(ff[n], f"{where}.feedforward.{n}") if n in ff else None for n in INPUTS]
        self._ff_key = repr([ff.get(n) for n in INPUTS])  # what the reference table depends on
        self.limits = _pair(spec.get("angle_limits", [0.6, 0.2]), "angle_limits", where)
        self.rate = _pos(spec.get("rate_limit", 0.8), "rate_limit", where)
        ra = spec.get("reallocation", {})
        if not isinstance(ra, dict):
            raise ConfigError(f"{where}: key 'reallocation' = {ra!r}; allowed: a table with "
                              f"{', '.join(sorted(_REALLOC_KEYS))}")
        unknown = sorted(set(ra) - _REALLOC_KEYS)
        if unknown:
            raise ConfigError(f"{where}.reallocation: unknown key {unknown[0]!r}; allowed: "
                              f"{', '.join(sorted(_REALLOC_KEYS))}")
        if ftc == "reallocation" and "thresholds" not in ra:
            raise ConfigError(f"{where}.reallocation: ftc = 'reallocation' needs key 'thresholds' "
                              "(|f_hat| front, rear [rad])")
        from mjfault.kinds import PLANT_KINDS, per_plant_value

        thresholds = ra.get("thresholds", [1.0, 1.0])
        if isinstance(thresholds, dict) and set(thresholds) != set(PLANT_KINDS):
            raise ConfigError(f"{where}.reallocation: key 'thresholds' = {thresholds!r}; allowed: "
                              f"[front, rear] or a table with [front, rear] for each of {', '.join(PLANT_KINDS)}")
        self.thresholds = _pair(per_plant_value(thresholds, plant_kind), "thresholds", f"{where}.reallocation")
        self.faulty = ra.get("faulty", "compensate")
        if self.faulty not in FAULTY_MODES:
            raise ConfigError(f"{where}.reallocation: key 'faulty' = {self.faulty!r}; allowed: "
                              f"{', '.join(FAULTY_MODES)}")
        self.weights = _pair(ra.get("weights", [1.0, 1.0]), "weights", f"{where}.reallocation")
        self.rho = _pos(ra.get("regularization", 1e-4), "regularization", f"{where}.reallocation")
        self.filter_tau = _pos(ra.get("filter_tau", 0.2), "filter_tau", f"{where}.reallocation")
        self._ffilt = np.zeros(2)
        self.dt = None
        self.signals = {"r_ref": 0.0, "yaw_error": 0.0, "front_faulty": 0.0, "rear_faulty": 0.0,
                        "qp_status": 0.0}
        self._ready = False
        # preallocated
        self._xh2, self._un2 = np.zeros((1, 2)), np.zeros((1, 2))  # rows for the row kernels
        self._xh, self._unom = self._xh2[0], self._un2[0]
        self._ffv2, self._u2 = np.zeros((1, 2)), np.zeros((1, 2))
        self._ffv, self._u = self._ffv2[0], self._u2[0]
        self._out2 = np.zeros((1, self.nu))
        self._lim2 = self.limits[None]
        self._present = np.array([f is not None for f in self._ff])
        self._uprev = np.zeros(2)
        self._fd = np.zeros(2)
        self._hold = np.zeros(2)
        self._diag = [False, False]
        self._lo = np.zeros(2)
        self._hi = np.zeros(2)
        self._q2, self._tmp2 = np.zeros((1, 2)), np.zeros((1, 2))
        self._q, self._tmp = self._q2[0], self._tmp2[0]

    # -- wiring ------------------------------------------------------------------------------
    def bind(self, control_dt: float) -> None:
        self.dt = float(control_dt)
        self._a = math.exp(-self.dt / self.filter_tau)

    def check_references(self, observers) -> None:
        """Take A, B, M and phi from the referenced observer's design; build the reference
        model and the QP."""
        by_name = {o.name: o for o in observers}
        obs = by_name.get(self.observer)
        if obs is None or getattr(obs, "design", None) is None or "M" not in obs.design.gains:
            raise ConfigError(f"controller: observer = {self.observer!r} is not a car_4ws_hinf observer of the "
                              f"scenario; observers: {', '.join(by_name) or 'none'}")
        self._front_name, self._rear_name = obs.fault_names
        self.setup(obs.design)

    def setup(self, design) -> None:
        """Reference model and QP from a :class:`~mjfault.synthesis.car_4ws.Car4WSDesign`."""
        import osqp
        import scipy.sparse as sp

        if self.dt is None:
            raise ConfigError("Car4WSController: bind(control_dt) before setup")
        g = design.gains
        A, B, M = g["Abar"][:2, :2], g["Bbar"][:2], g["M"]
        self.A, self.B, self.M = A.copy(), B.copy(), M.copy()
        self._M3 = self.M[None]
        self._phi = tuple(float(c) for c in g["phi_coeffs"])
        # ZOH of x' = (A - BM) x + [B, I] [u_ff; phi]
        Acl = A - B @ M
        self._Phi, self._Gam = discretize(Acl, self.dt, zoh=np.hstack([B, np.eye(2)]))[:2]
        self._v = np.zeros(4)
        key = (self._Phi.tobytes(), self._Gam.tobytes(), self._phi, self.dt, self._ff_key)
        cached = _FIRST_CHUNK.get(key)
        if cached is None:
            self._table = np.zeros((0, 2))
            self._xref = np.zeros(2)
            self._extend(_TABLE_CHUNK)
            if len(_FIRST_CHUNK) < 64:
                _FIRST_CHUNK[key] = (self._table, self._xref)
        else:  # the runs of a batch share one design and feedforward: simulate it once
            self._table, self._xref = cached
        # QP: 0.5 u' P u + q' u, P = 2 (B' W^2 B + rho I), constant; l <= I u <= h
        W = np.diag(self.weights / np.linalg.norm(B, axis=1))
        WB = W @ B
        self._H = WB.T @ WB
        self._H3 = self._H[None]
        P = 2.0 * (self._H + self.rho * np.eye(2))
        self._qp = osqp.OSQP()
        self._qp.setup(P=sp.triu(sp.csc_matrix(P), format="csc"), q=np.zeros(2),
                       A=sp.csc_matrix(np.eye(2)), l=-np.ones(2), u=np.ones(2), verbose=False,
                       eps_abs=1e-10, eps_rel=1e-10, polishing=False, warm_starting=True, max_iter=10000)
        self._ready = True

    @classmethod
    def rows(cls, controllers, times):
        if any(c.ftc != "none" for c in controllers):
            return "ftc = 'reallocation' solves a QP per run (osqp)"
        return Car4WSControllerRows(controllers, times)

    def _extend(self, n_more: int) -> None:
        """Grow the reference table by n_more control steps (rarely: in chunks)."""
        k0 = self._table.shape[0]
        table = np.empty((k0 + n_more, 2))
        table[:k0] = self._table
        x, v = self._xref.copy()[None], self._v[None]
        Phi, Gam = self._Phi[None], self._Gam[None]
        a, b = np.empty((1, 2)), np.empty((1, 2))
        c0, c1 = self._phi
        for k in range(k0, k0 + n_more):
            table[k] = x[0]
            t = k * self.dt
            v[0, 0] = self._ff[0](t) if self._ff[0] is not None else 0.0
            v[0, 1] = self._ff[1](t) if self._ff[1] is not None else 0.0
            s = math.sin(float(x[0, 1]))
            v[0, 2], v[0, 3] = c0 * s, c1 * s
            matvec(Phi, x, a)
            matvec(Gam, v, b)
            np.add(a, b, out=x)
        self._xref = x[0].copy()
        self._table = table

    def reference(self, t: float) -> float:
        """r_ref(t) [rad/s] at a control instant (the fault-free reference model)."""
        k = int(round(float(t) / self.dt))
        if k < 0:
            raise ConfigError(f"Car4WSController.reference: t = {t!r}; allowed: >= 0")
        while k >= self._table.shape[0]:
            self._extend(_TABLE_CHUNK)
        return float(self._table[k, 0])

    def reset(self) -> None:
        self._uprev[:] = 0.0
        self._ffilt[:] = 0.0
        self._diag[0] = self._diag[1] = False
        for key in self.signals:
            self.signals[key] = 0.0

    # -- control -----------------------------------------------------------------------------
    def command(self, t: float, y: np.ndarray, estimates, out: np.ndarray) -> None:
        if not self._ready:
            raise ConfigError("Car4WSController: no design (check_references / setup not called)")
        est = estimates[self.observer]
        xh, ffv = self._xh, self._ffv
        xh[0] = est.outputs["yaw_rate"]
        xh[1] = est.outputs["side_slip"]
        f0, f1 = self._ff
        if f0 is not None:
            ffv[0] = f0(t)
        if f1 is not None:
            ffv[1] = f1(t)
        u, sig = self._u, self.signals
        status = 0.0
        if self.ftc == "reallocation":
            _law_rows(self._M3, self._xh2, self._ffv2, self._present, self._lim2, self.ii, self._un2,
                      self._u2, self._out2, False)
            ff, fr = est.faults[self._front_name], est.faults[self._rear_name]
            status = self._reallocate(self._unom, (ff, fr))
            out[:] = 0.0
            out[self.ii[0]] = u[0]
            out[self.ii[1]] = u[1]
        else:
            _law_rows(self._M3, self._xh2, self._ffv2, self._present, self._lim2, self.ii, self._un2,
                      self._u2, out.reshape(1, -1), True)
        self._uprev[:] = u
        k = int(round(t / self.dt))
        if k >= self._table.shape[0]:
            self._extend(_TABLE_CHUNK)
        r_ref = self._table.item(k, 0)
        sig["r_ref"] = r_ref
        sig["yaw_error"] = y.item(self.iy) - r_ref
        sig["front_faulty"] = 1.0 if self._diag[0] else 0.0
        sig["rear_faulty"] = 1.0 if self._diag[1] else 0.0
        sig["qp_status"] = status

    def _reallocate(self, un: np.ndarray, fhat) -> float:
        u, lim, fd, lo, hi = self._u, self.limits, self._fd, self._lo, self._hi
        any_diag = False
        ffl, a = self._ffilt, self._a
        for i in (0, 1):
            ffl[i] = a * ffl[i] + (1.0 - a) * fhat[i]
            d = abs(ffl[i]) > self.thresholds[i]
            if d and not self._diag[i]:
                self._hold[i] = self._uprev[i]  # "hold": frozen at the command when diagnosed
            self._diag[i] = d
            fd[i] = ffl[i] if d else 0.0
            any_diag |= d
        if not any_diag:
            np.clip(un, -lim, lim, out=u)
            return 0.0
        step = self.rate * self.dt
        for i in (0, 1):
            # the applied angle u + f and the command u itself within the limits
            la, ha = max(-lim[i] - fd[i], -lim[i]), min(lim[i] - fd[i], lim[i])
            if self.faulty == "hold" and self._diag[i]:
                v = min(max(self._hold[i], la), ha)
                lo[i] = hi[i] = v
                continue
            l_, h_ = max(la, self._uprev[i] - step), min(ha, self._uprev[i] + step)
            if l_ > h_:  # the angle box moved away faster than the rate allows: angle first
                l_ = h_ = min(max(self._uprev[i], la), ha)
            lo[i], hi[i] = l_, h_
        # q = 2 H (f_D - u_nom) - 2 rho u_nom
        np.subtract(fd, un, out=self._tmp)
        matvec(self._H3, self._tmp2, self._q2)
        self._q *= 2.0
        self._q -= 2.0 * self.rho * un
        self._qp.update(q=self._q, l=lo, u=hi)
        res = self._qp.solve(raise_error=False)
        x = res.x
        if res.info.status_val not in (1, 2) or x is None or not np.all(np.isfinite(x)):
            np.subtract(un, fd, out=u)  # solver failure: plain compensation within the bounds
            np.clip(u, lo, hi, out=u)
        else:
            np.clip(x, lo, hi, out=u)
        return float(res.info.status_val)


class Car4WSControllerRows:
    """N runs' law (23) with ``ftc = "none"`` as rows (the reallocation solves a QP per run and
    instant, which osqp does one at a time: those batches run their control run by run)."""

    def __init__(self, controllers, times):
        c0 = controllers[0]
        present = [f is not None for f in c0._ff]
        for c in controllers:
            if [f is not None for f in c._ff] != present or c.iy != c0.iy or not np.array_equal(c.ii, c0.ii) \
                    or c.observer != c0.observer or c.nu != c0.nu:
                raise ConfigError("Car4WSController rows: the runs' controllers differ in structure")
        n, N = len(times), len(controllers)
        self.ii, self.iy, self.observer, self.present = c0.ii, c0.iy, c0.observer, np.array(present)
        self.M = np.stack([c.M for c in controllers])
        self.limits = np.stack([c.limits for c in controllers])
        # u_ff and r_ref at every instant, once per distinct feedforward (a batch's runs
        # usually share one: the same profile at the same t gives the same number)
        self.ff = np.zeros((n, N, 2))
        self.r_ref = np.zeros((n, N))
        tables = {}
        for i, c in enumerate(controllers):
            key = (c._ff_key, c._Phi.tobytes(), c._Gam.tobytes(), c._phi, c.dt)
            if key not in tables:
                c.reference(times[-1])  # the reference table through the last instant
                ff = np.stack([np.zeros(len(times)) if f is None else f.sample(times) for f in c._ff], axis=1)
                tables[key] = (ff, c._table[:n, 0].copy())
            self.ff[:, i], self.r_ref[:, i] = tables[key]
        self.xh, self.un, self.u = np.zeros((N, 2)), np.zeros((N, 2)), np.zeros((N, 2))
        self.signals = {"r_ref": np.zeros(N), "yaw_error": np.zeros(N), "front_faulty": np.zeros(N),
                        "rear_faulty": np.zeros(N), "qp_status": np.zeros(N)}

    def command(self, k: int, t: float, Y, estimates, out) -> None:
        est = estimates[self.observer]
        xh = self.xh
        xh[:, 0] = est.outputs["yaw_rate"]
        xh[:, 1] = est.outputs["side_slip"]
        _law_rows(self.M, xh, self.ff[k], self.present, self.limits, self.ii, self.un, self.u, out, True)
        sig = self.signals
        sig["r_ref"][:] = self.r_ref[k]
        np.subtract(Y[:, self.iy], self.r_ref[k], out=sig["yaw_error"])


@compiled
def _law_rows(M, xh, ff, present, limits, ii, un, u, out, clip):
    """Law (23) per row: u_nom = u_ff - M xhat (u_ff added where ``present``); with ``clip``,
    u = u_nom clipped to +-limits (NaN kept, as np.clip does) and the command ``out`` =
    u at the steering inputs ``ii``, 0 elsewhere."""
    for r in range(xh.shape[0]):
        for i in range(2):
            un[r, i] = -dot(M[r, i], xh[r])
            if present[i]:
                un[r, i] += ff[r, i]
        if clip:
            for i in range(2):
                v, lo, hi = un[r, i], -limits[r, i], limits[r, i]
                u[r, i] = v if v != v else (lo if v < lo else (hi if v > hi else v))
            for j in range(out.shape[1]):
                out[r, j] = 0.0
            out[r, ii[0]] = u[r, 0]
            out[r, ii[1]] = u[r, 1]


@register_controller("car_4ws", ftc_modes=CAR_4WS_FTC_MODES)
def _car_4ws(spec, where, context):
    return Car4WSController(spec, where, context.input_names, context.output_names, ftc=context.ftc,
                            plant_kind=context.plant_kind)
