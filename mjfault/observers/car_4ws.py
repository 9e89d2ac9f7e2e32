"""Runtime H-infinity observer of seed 002 (four-wheel-steering actuator faults).

Built from :func:`mjfault.synthesis.car_4ws.design_4ws_observer`; no cvxpy here.

Scenario table (``kind = "car_4ws_hinf"``, plant ``bicycle_car``)::

    [[observers]]
    name = "hinf"
    kind = "car_4ws_hinf"
    speed_kmh = 120.0          # the design model's v_x (seed 002 section 4.1; 80 in 4.2)
    mu = 0.85                  # recorded (the printed matrices do not depend on it)
    measured = "yaw_side_slip" # Cbar = [C 0]; "paper_identity": Cbar = I4 (below)
    faults = ["f_front", "f_rear"]   # names of the front / rear steering fault estimates
    decay_rate = 40.0          # kappa of (26) [1/s] (ours)
    gain_bound = 2.0e4         # ||X|| bound of (26) (ours)
    gamma = 0.01               # M = gamma B^T Q (Theorem 1; not printed)

``measured = "paper_identity"`` is the paper's section-4 simulation (Cbar = I4: the faults
are measurements). The observer gets them as the measured road-wheel angles minus the
commanded steering, ``steer_front_angle - u_front`` (and rear), at the previous control
instant: exact on the nominal plant (the angle outputs are the applied inputs), the fault
plus the servo's tracking error (lag, rate limit) on MuJoCo. It needs the plant outputs
``steer_front_angle``, ``steer_rear_angle``.

Estimates: ``xhat`` in the plant's state order, only ``yaw_rate`` (both plants) and ``beta``
(nominal) filled (``estimated_states``); ``outputs`` = yaw_rate, side_slip (scored against
the clean outputs, ``metrics.output_windows``); ``faults`` = the two named estimates (rad,
added to the commanded steering); residuals: each fault name = |f_hat| (the detection
residuals) and ``output`` = ||z - Cbar xbar_hat||.
"""

from __future__ import annotations

import math

import numpy as np

from mjfault.errors import ConfigError
from mjfault.kernels import compiled, matvec, norms
from mjfault.linear import discretize
from mjfault.observers.base import Estimate, EstimateRows, Observer, register_observer


class Car4WSObserver(Observer):
    """H-infinity observer (18) of seed ``002_836f6228d3cfd55a.txt`` on the augmented 4WS
    model (15), state :math:`\\bar x = [\\omega_r, \\beta, f_{af}, f_{ar}]`:

    .. math::

        \\dot{\\hat{\\bar x}} = \\bar A\\hat{\\bar x} + \\bar Bu + L(z - \\bar C\\hat{\\bar x})
            + \\varphi(\\hat x), \\qquad
        \\varphi(\\hat x) = [0.1\\sin\\hat x_2,\\ 0.8\\sin\\hat x_2,\\ 0,\\ 0]^T

    Discretisation (exact for its assumptions): over [t_{k-1}, t_k] the commanded steering
    u_{k-1} is held (as the plant holds it) and so is :math:`\\varphi(\\hat x_{k-1})`, while
    z is linear between z_{k-1} and z_k (first-order hold) -- the observer eigenvalues
    reach ~ -1e4 rad/s, and holding z over a step would cost ~ dz/dt * dt / 2 of
    estimation error (2e-3 rad/s of yaw rate at 10 ms, 15x the paper's 0.006 deg/s).

    Parameters
    ----------
    design : :class:`~mjfault.synthesis.car_4ws.Car4WSDesign`.
    dt : control period, s.
    input_index : positions of (front, rear) steering commands (rad) in the runner's u.
    output_index : positions of the measurements in the runner's y, in the order of the
        design's Cbar rows: (yaw rate rad/s, side slip rad) for ``yaw_side_slip``; plus
        (f_af, f_ar) for ``paper_identity``. None: y is used as it comes (length p).

    fault_names : names of the (front, rear) fault estimates (default "f_front", "f_rear").
    state_index : (index of yaw rate, index of side slip) in the runner's state vector of
        length ``nx`` (-1: not a plant state); None: xhat is the design-order 2-vector.
    fault_measurements : for ``paper_identity``, the positions of (front, rear) road-wheel
        angle outputs in y: the fault measurements are angle - commanded steering.

    Estimate: ``xhat`` = [omega_r_hat, beta_hat] (design-model states, ``state_names``) or
    the plant-order vector (``state_index``); ``outputs`` = {"yaw_rate", "side_slip"};
    ``faults`` = {front name: f_af_hat, rear name: f_ar_hat} (rad, added to the commanded
    steering); residuals: ``"output"`` = ||z - Cbar xbar_hat|| (the x block's gains of
    ~1e4 keep it at the level of the state errors, ~1e-6 rad, faulty or not: not a
    detector), ``"f_front"``, ``"f_rear"`` = |f_hat| per channel (the detection residuals;
    on a healthy double lane change they reach 0.05 / 0.02 deg -- the stiffness
    uncertainty read as a fault, see the synthesis module -- so a threshold must sit
    above that).
    """

    name = "seed002_hinf"
    fault_names = ("f_front", "f_rear")
    residual_names = ("output", "f_front", "f_rear")
    state_names = ("yaw_rate", "side_slip")
    output_estimates = ("yaw_rate", "side_slip")

    def __init__(self, design, dt: float, *, input_index=(0, 1), output_index=None,
                 fault_names=("f_front", "f_rear"), state_index=None, nx=None,
                 fault_measurements=None):
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ConfigError(f"Car4WSObserver: dt = {dt!r}; allowed: finite > 0")
        g = design.gains
        L, Abar, Bbar, Cbar = g["L"], g["Abar"], g["Bbar"], g["Cbar"]
        n, p = Abar.shape[0], Cbar.shape[0]
        if n != 4 or L.shape != (n, p):
            raise ConfigError(f"Car4WSObserver: design has L {L.shape}, Abar {Abar.shape}; "
                              "allowed: a Car4WSDesign (n = 4)")
        try:
            ii = tuple(int(i) for i in input_index)
        except TypeError:
            raise ConfigError(f"Car4WSObserver: input_index = {input_index!r}; allowed: "
                              "2 non-negative ints") from None
        if len(ii) != 2 or min(ii) < 0:
            raise ConfigError(f"Car4WSObserver: input_index = {input_index!r}; allowed: "
                              "2 non-negative ints (front, rear)")
        if output_index is None:
            oi = None
        else:
            try:
                oi = np.array([int(i) for i in output_index], dtype=np.intp)
            except TypeError:
                raise ConfigError(f"Car4WSObserver: output_index = {output_index!r}; allowed: "
                                  f"{p} non-negative ints") from None
            if oi.shape != (p,) or oi.min() < 0:
                raise ConfigError(f"Car4WSObserver: output_index = {output_index!r}; allowed: "
                                  f"{p} non-negative ints (Cbar has {p} rows)")
        fn = tuple(fault_names)
        if len(fn) != 2 or len(set(fn)) != 2 or not all(isinstance(f, str) and f and "/" not in f
                                                        and f != "output" for f in fn):
            raise ConfigError(f"Car4WSObserver: fault_names = {fault_names!r}; allowed: 2 distinct "
                              "names without '/' (not 'output')")
        self.fault_names = fn
        self.residual_names = ("output", *fn)
        nfm = 2 if design.measured == "paper_identity" else 0
        if fault_measurements is None:
            self.fm = None
        else:
            fm = tuple(int(i) for i in fault_measurements)
            if len(fm) != 2 or min(fm) < 0 or nfm == 0:
                raise ConfigError(f"Car4WSObserver: fault_measurements = {fault_measurements!r}; allowed: "
                                  "2 output positions, with a 'paper_identity' design only")
            self.fm = np.array(fm, dtype=np.intp)
        self.design = design
        self.dt = float(dt)
        self.n, self.p = n, p
        self.ii = np.array(ii, dtype=np.intp)
        self.oi = oi
        self.c0, self.c1 = (float(c) for c in g["phi_coeffs"])
        Ae = Abar - L @ Cbar
        Bw = np.hstack([Bbar, np.vstack([np.eye(2), np.zeros((2, 2))])])  # [u; phi]
        Phi, Gw, G0, G1 = discretize(Ae, self.dt, zoh=Bw, foh=L)
        self.Phi = Phi
        # x_k = Phi x + Gw [u; phi] + (G0 - G1) z_{k-1} + G1 z_k: one product for the
        # held part, one for the newest sample
        self.Gprev = np.hstack([Gw, G0 - G1])
        self.G1 = G1
        self.Cbar = Cbar.copy()
        # preallocated buffers: (1, .) rows for the row kernels (mjfault.kernels: one batch row),
        # the 1-D attributes are views of them
        self._rows = tuple(M[None] for M in (self.Phi, self.Gprev, self.G1, self.Cbar))
        self._xb, self._v, self._z = np.zeros((1, n)), np.zeros((1, 4 + p)), np.zeros((1, p))
        self._a, self._b, self._ez = np.zeros((1, n)), np.zeros((1, n)), np.zeros((1, p))
        self._c, self._res = np.array([[self.c0, self.c1]]), np.zeros(1)
        self.xbar, self.v, self.z, self.ez = self._xb[0], self._v[0], self._z[0], self._ez[0]
        if state_index is None:
            self.xhat = self.xbar[:2]
            self._si = None
            self.estimated_states = (0, 1)
        else:
            si = tuple(int(i) for i in state_index)
            if nx is None or len(si) != 2 or max(si) >= int(nx) or min(si) < -1:
                raise ConfigError(f"Car4WSObserver: state_index = {state_index!r} (nx {nx!r}); allowed: "
                                  "2 indices in [-1, nx)")
            self.xhat = np.full(int(nx), np.nan)
            self._si = [(i, j) for j, i in enumerate(si) if i >= 0]
            self.estimated_states = tuple(i for i, _ in self._si)
        self.est = Estimate(xhat=self.xhat, faults={f: 0.0 for f in self.fault_names},
                            residuals={r: 0.0 for r in self.residual_names},
                            outputs={"yaw_rate": 0.0, "side_slip": 0.0})
        self._ff, self._fr = fn

    def _take(self, y, u=None) -> np.ndarray:
        y = np.asarray(y, dtype=float)
        if self.fm is not None:
            z = self.z
            z[0] = y[self.oi[0]]
            z[1] = y[self.oi[1]]
            if u is None:  # reset: no command yet
                z[2] = z[3] = 0.0
            else:  # the previous instant's applied minus commanded steering
                z[2] = y[self.fm[0]] - u[self.ii[0]]
                z[3] = y[self.fm[1]] - u[self.ii[1]]
            return z
        if self.oi is None:
            if y.shape != (self.p,):
                raise ConfigError(f"Car4WSObserver: y has shape {y.shape}; allowed: ({self.p},)"
                                  " (or give output_index)")
            self.z[:] = y
        else:
            self.z[:] = y[self.oi]
        return self.z

    def _post(self) -> Estimate:
        matvec(self._rows[3], self._xb, self._ez)
        np.subtract(self.z, self.ez, out=self.ez)
        norms(self._ez, self._res)
        est = self.est
        est.residuals["output"] = self._res.item(0)
        ff, fr = float(self.xbar[2]), float(self.xbar[3])
        est.faults[self._ff] = ff
        est.faults[self._fr] = fr
        est.residuals[self._ff] = abs(ff)
        est.residuals[self._fr] = abs(fr)
        est.outputs["yaw_rate"] = float(self.xbar[0])
        est.outputs["side_slip"] = float(self.xbar[1])
        if self._si is not None:
            for i, j in self._si:
                self.xhat[i] = self.xbar[j]
        _next_held(self._xb, self._c, self._z, self._v)
        return est

    def reset(self, t0: float, y0, xbar0=None) -> Estimate:
        """xbar_hat(t0) = xbar0, default [y0 (yaw rate, side slip); 0, 0] (C = I) or, for
        ``paper_identity``, z0 itself."""
        z = self._take(y0)
        if xbar0 is None:
            self.xbar[:] = 0.0
            k = min(self.p, self.n)
            self.xbar[:k] = z[:k]
        else:
            xb = np.asarray(xbar0, dtype=float)
            if xb.shape != (self.n,):
                raise ConfigError(f"Car4WSObserver.reset: xbar0 has shape {xb.shape}; "
                                  f"allowed: ({self.n},)")
            self.xbar[:] = xb
        return self._post()

    def update(self, t: float, u, y) -> Estimate:
        """Advance over [t_{k-1}, t_k] with u = u_{k-1} held, z ramping to y_k."""
        self.v[0] = u[self.ii[0]]
        self.v[1] = u[self.ii[1]]
        Phi, Gprev, G1, _ = self._rows
        matvec(Phi, self._xb, self._a)
        matvec(Gprev, self._v, self._b)
        self._a += self._b
        self._take(y, u)
        matvec(G1, self._z, self._b)
        np.add(self._a, self._b, out=self._xb)
        return self._post()


    @classmethod
    def rows(cls, observers):
        return Car4WSRows(observers)


@compiled
def _next_held(xbar, c, z, v):
    """What the next step holds, per row: phi(xhat_k) = (c0, c1) sin(beta_hat_k) and z_k."""
    for r in range(xbar.shape[0]):
        s = math.sin(xbar[r, 1])
        v[r, 2] = c[r, 0] * s
        v[r, 3] = c[r, 1] * s
        for j in range(z.shape[1]):
            v[r, 4 + j] = z[r, j]


class Car4WSRows:
    """N runs' :class:`Car4WSObserver` as rows: the same kernels over (N, .) arrays, each run's
    own design matrices (the runs may differ in design, not in structure)."""

    def __init__(self, observers):
        o0 = observers[0]
        same = ("n", "p", "fault_names", "_si")
        for o in observers:
            if (any(getattr(o, k) != getattr(o0, k) for k in same) or o.xhat.shape != o0.xhat.shape
                    or not np.array_equal(o.ii, o0.ii) or not _same(o.oi, o0.oi) or not _same(o.fm, o0.fm)):
                raise ConfigError("Car4WSObserver rows: the runs' observers differ in structure")
        N, n, p = len(observers), o0.n, o0.p
        self.ii, self.oi, self.fm, self.p, self.n, self._si = o0.ii, o0.oi, o0.fm, p, n, o0._si
        self.Phi, self.Gprev, self.G1, self.Cbar = (np.stack([o._rows[j][0] for o in observers]) for j in range(4))
        self.c = np.array([[o.c0, o.c1] for o in observers])
        self.xbar, self.v, self.z = np.zeros((N, n)), np.zeros((N, 4 + p)), np.zeros((N, p))
        self.a, self.b, self.ez = np.zeros((N, n)), np.zeros((N, n)), np.zeros((N, p))
        xhat = self.xbar[:, :2] if o0._si is None else np.full((N, o0.xhat.shape[0]), np.nan)
        ff, fr = o0.fault_names
        self.res = {"output": np.zeros(N), ff: np.zeros(N), fr: np.zeros(N)}
        self.est = EstimateRows(xhat=xhat, faults={ff: self.xbar[:, 2], fr: self.xbar[:, 3]},
                                residuals=self.res,
                                outputs={"yaw_rate": self.xbar[:, 0], "side_slip": self.xbar[:, 1]})
        self._ff, self._fr = ff, fr

    def _take(self, Y, U=None) -> None:
        z = self.z
        if self.fm is not None:
            z[:, 0] = Y[:, self.oi[0]]
            z[:, 1] = Y[:, self.oi[1]]
            if U is None:
                z[:, 2] = z[:, 3] = 0.0
            else:
                z[:, 2] = Y[:, self.fm[0]] - U[:, self.ii[0]]
                z[:, 3] = Y[:, self.fm[1]] - U[:, self.ii[1]]
        elif self.oi is None:
            z[:] = Y
        else:
            z[:] = Y[:, self.oi]

    def _post(self) -> EstimateRows:
        xbar, ez = self.xbar, self.ez
        matvec(self.Cbar, xbar, ez)
        np.subtract(self.z, ez, out=ez)
        norms(ez, self.res["output"])
        np.abs(xbar[:, 2], out=self.res[self._ff])
        np.abs(xbar[:, 3], out=self.res[self._fr])
        if self._si is not None:
            for i, j in self._si:
                self.est.xhat[:, i] = xbar[:, j]
        _next_held(xbar, self.c, self.z, self.v)
        return self.est

    def reset(self, t0: float, Y) -> EstimateRows:
        self._take(Y)
        self.xbar[:] = 0.0
        k = min(self.p, self.n)
        self.xbar[:, :k] = self.z[:, :k]
        return self._post()

    def update(self, t: float, U, Y) -> EstimateRows:
        self.v[:, 0] = U[:, self.ii[0]]
        self.v[:, 1] = U[:, self.ii[1]]
        matvec(self.Phi, self.xbar, self.a)
        matvec(self.Gprev, self.v, self.b)
        self.a += self.b
        self._take(Y, U)
        matvec(self.G1, self.z, self.b)
        np.add(self.a, self.b, out=self.xbar)
        return self._post()


def _same(a, b) -> bool:
    return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))


# --------------------------------------------------------------------------- scenario interface
MEASURED_FORMS = ("yaw_side_slip", "paper_identity")
SPEC_KEYS = frozenset({"speed_kmh", "mu", "measured", "faults", "decay_rate", "gain_bound", "gamma",
                       "design_model"})
DESIGN_MODELS = ("paper", "identified")
_DEFAULTS = {"speed_kmh": 120.0, "mu": 0.85, "measured": "yaw_side_slip", "decay_rate": 40.0,
             "gain_bound": 2.0e4, "gamma": 0.01}


def _spec_number(spec: dict, key: str, where: str) -> float:
    v = spec.get(key, _DEFAULTS[key])
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
        raise ConfigError(f"{where}: key {key!r} = {v!r}; allowed: a finite number > 0")
    return float(v)


def _design_args(spec: dict, where: str) -> tuple:
    """The design's arguments from a table whose keys the registry has checked."""
    measured = spec.get("measured", _DEFAULTS["measured"])
    if measured not in MEASURED_FORMS:
        raise ConfigError(f"{where}: key 'measured' = {measured!r}; allowed: {', '.join(MEASURED_FORMS)}")
    return (_spec_number(spec, "speed_kmh", where), _spec_number(spec, "mu", where), measured,
            _spec_number(spec, "decay_rate", where), _spec_number(spec, "gain_bound", where),
            _spec_number(spec, "gamma", where))


def _cached_design(speed_kmh, mu, measured, decay_rate, gain_bound, gamma):
    """The LMI design (memoised and cached by ``synthesis.common.lmi_design``)."""
    from mjfault.synthesis.car_4ws import design_4ws_observer, paper_4ws_model

    return design_4ws_observer(paper_4ws_model(speed_kmh, mu), measured=measured,
                               decay_rate=decay_rate, gain_bound=gain_bound, gamma=gamma)


def design_of(spec: dict, where: str, identify=None):
    """The LMI design (26)-(27) a scenario's observer table asks for (cached): on the paper's
    model, or (``design_model = "identified"``) on A, B of the unperturbed true plant's own
    linearization with the paper's uncertainty structure (``identify``: ObserverContext's)."""
    args = _design_args(spec, where)
    source = spec.get("design_model", "paper")
    if source not in DESIGN_MODELS:
        raise ConfigError(f"{where}: key 'design_model' = {source!r}; allowed: {', '.join(DESIGN_MODELS)}")
    if source == "paper":
        return _cached_design(*args)
    if identify is None:
        raise ConfigError(f"{where}: design_model = 'identified' needs the plant (a scenario run)")
    from mjfault.synthesis.car_4ws import design_4ws_observer

    speed_kmh, mu, measured, decay_rate, gain_bound, gamma = args
    return design_4ws_observer(identify("seed002_4ws", speed_kmh=speed_kmh, mu=mu), measured=measured,
                               decay_rate=decay_rate, gain_bound=gain_bound, gamma=gamma)


def _fault_names(spec: dict, where: str) -> tuple[str, str]:
    names = spec.get("faults", ["f_front", "f_rear"])
    if (not isinstance(names, list) or len(names) != 2 or len(set(map(str, names))) != 2
            or not all(isinstance(n, str) and n and "/" not in n and n != "output" for n in names)):
        raise ConfigError(f"{where}: key 'faults' = {names!r}; allowed: a list of 2 distinct names "
                          "(front, rear) without '/', not 'output'")
    return names[0], names[1]


def _design(spec: dict, where: str, plant_kind: str, identify=None):
    return spec.get("design_model", "paper"), design_of(spec, where, identify)


@register_observer("car_4ws_hinf", plant="bicycle_car", keys=SPEC_KEYS, design=_design)
def from_spec(spec: dict, where: str, context) -> Car4WSObserver:
    """Build the observer of a scenario's ``[[observers]]`` table (module docstring)."""
    args = _design_args(spec, where)
    faults = _fault_names(spec, where)
    measured = args[2]
    need_in = ("steer_front", "steer_rear")
    need_out = ("yaw_rate", "side_slip") + (
        ("steer_front_angle", "steer_rear_angle") if measured == "paper_identity" else ())
    missing = [n for n in need_in if n not in context.input_names]
    missing += [n for n in need_out if n not in context.output_names]
    if missing:
        raise ConfigError(f"{where}: kind 'car_4ws_hinf' (measured = {measured!r}) needs plant inputs "
                          f"{', '.join(need_in)} and outputs {', '.join(need_out)}; missing: {', '.join(missing)}")
    design = design_of(spec, where, context.identify)
    sn = tuple(context.state_names)
    si = (sn.index("yaw_rate") if "yaw_rate" in sn else -1, sn.index("beta") if "beta" in sn else -1)
    oi = [context.output_names.index("yaw_rate"), context.output_names.index("side_slip")]
    fm = None
    if measured == "paper_identity":
        fm = (context.output_names.index("steer_front_angle"), context.output_names.index("steer_rear_angle"))
        oi = oi + list(fm)  # placeholders: _take overwrites z[2:] with angle - command
    return Car4WSObserver(design, context.control_dt,
                          input_index=(context.input_names.index("steer_front"),
                                       context.input_names.index("steer_rear")),
                          output_index=oi, fault_names=faults, state_index=si, nx=len(sn),
                          fault_measurements=fm)
