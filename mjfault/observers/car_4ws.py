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
from mjfault.kernels import compiled, dot, mv
from mjfault.linear import discretize
from mjfault.observers.base import Estimate, EstimateRows, RowBacked, design_units, register_observer, row_form_of


class Car4WSObserver(RowBacked):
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
        if state_index is None:
            self._si = None
            self.estimated_states = (0, 1)
        else:
            si = tuple(int(i) for i in state_index)
            if nx is None or len(si) != 2 or max(si) >= int(nx) or min(si) < -1:
                raise ConfigError(f"Car4WSObserver: state_index = {state_index!r} (nx {nx!r}); allowed: "
                                  "2 indices in [-1, nx)")
            self._si = [(i, j) for j, i in enumerate(si) if i >= 0]
            self.estimated_states = tuple(i for i, _ in self._si)
            self._nx = int(nx)
        # the single observer is its own row (N = 1): one computation for a run and a batch
        self._rows = Car4WSRows([self])
        self.xbar, self.z = self._rows.xbar[0], self._rows.z[0]
        self.xhat = self._rows.est.xhat[0]
        self.est = Estimate(xhat=self.xhat, faults={f: 0.0 for f in self.fault_names},
                            residuals={r: 0.0 for r in self.residual_names},
                            outputs={"yaw_rate": 0.0, "side_slip": 0.0})
        self._ff, self._fr = fn

    def _as_row(self, y) -> np.ndarray:
        y = np.asarray(y, dtype=float)
        if self.oi is None and y.shape != (self.p,):
            raise ConfigError(f"Car4WSObserver: y has shape {y.shape}; allowed: ({self.p},)"
                              " (or give output_index)")
        return y.reshape(1, -1)

    def _fill(self) -> Estimate:
        r, est = self._rows, self.est
        est.residuals["output"] = r.res_out.item(0)
        ff, fr = r.xbar.item(0, 2), r.xbar.item(0, 3)
        est.faults[self._ff] = ff
        est.faults[self._fr] = fr
        est.residuals[self._ff] = r.res_f.item(0)
        est.residuals[self._fr] = r.res_r.item(0)
        est.outputs["yaw_rate"] = r.xbar.item(0, 0)
        est.outputs["side_slip"] = r.xbar.item(0, 1)
        return est

    def reset(self, t0: float, y0, xbar0=None) -> Estimate:
        """xbar_hat(t0) = xbar0, default [y0 (yaw rate, side slip); 0, 0] (C = I) or, for
        ``paper_identity``, z0 itself."""
        if xbar0 is not None:
            xb = np.asarray(xbar0, dtype=float)
            if xb.shape != (self.n,):
                raise ConfigError(f"Car4WSObserver.reset: xbar0 has shape {xb.shape}; "
                                  f"allowed: ({self.n},)")
            self._rows.reset(t0, self._as_row(y0), xb[None])
        else:
            self._rows.reset(t0, self._as_row(y0))
        return self._fill()



# what the kernel does at an instant
_UPDATE, _RESET, _RESET_GIVEN = 0, 1, 2


@compiled
def _hinf_rows(Phi, Gprev, G1, Cbar, c, ii, oi, fm, xbar, v, z, a, b, ez, res_out, res_f, res_r, U, Y, mode):
    """Every row's step of the observer above: ``_UPDATE`` advances over the last period with
    U held; ``_RESET`` starts from z (xbar = [z; 0] up to n), ``_RESET_GIVEN`` from the xbar set.
    ``oi`` empty: z is Y itself; ``fm`` not empty: paper_identity's fault measurements, the
    road-wheel angles in Y minus the commands in U (0 at a reset)."""
    n, p = xbar.shape[1], z.shape[1]
    for r in range(xbar.shape[0]):
        if mode == _UPDATE:
            v[r, 0] = U[r, ii[0]]
            v[r, 1] = U[r, ii[1]]
            mv(Phi[r], xbar[r], a[r])
            mv(Gprev[r], v[r], b[r])
            for i in range(n):
                a[r, i] += b[r, i]
        if fm.shape[0] > 0:
            z[r, 0] = Y[r, oi[0]]
            z[r, 1] = Y[r, oi[1]]
            if mode == _UPDATE:  # the previous instant's applied minus commanded steering
                z[r, 2] = Y[r, fm[0]] - U[r, ii[0]]
                z[r, 3] = Y[r, fm[1]] - U[r, ii[1]]
            else:  # no command yet
                z[r, 2] = 0.0
                z[r, 3] = 0.0
        elif oi.shape[0] == 0:
            for j in range(p):
                z[r, j] = Y[r, j]
        else:
            for j in range(p):
                z[r, j] = Y[r, oi[j]]
        if mode == _UPDATE:
            mv(G1[r], z[r], b[r])
            for i in range(n):
                xbar[r, i] = a[r, i] + b[r, i]
        elif mode == _RESET:
            for i in range(n):
                xbar[r, i] = z[r, i] if i < p else 0.0
        # the residuals, then what the next step holds: phi(xhat_k) = (c0, c1) sin(beta_hat_k), z_k
        mv(Cbar[r], xbar[r], ez[r])
        for j in range(p):
            ez[r, j] = z[r, j] - ez[r, j]
        res_out[r] = math.sqrt(dot(ez[r], ez[r]))
        res_f[r] = abs(xbar[r, 2])
        res_r[r] = abs(xbar[r, 3])
        s = math.sin(xbar[r, 1])
        v[r, 2] = c[r, 0] * s
        v[r, 3] = c[r, 1] * s
        for j in range(p):
            v[r, 4 + j] = z[r, j]


@row_form_of(Car4WSObserver)
class Car4WSRows:
    """N runs' :class:`Car4WSObserver` as rows of one compiled step (the single observer is its
    own row), each run's own design matrices (the runs may differ in design, not in structure)."""

    def __init__(self, observers):
        o0 = observers[0]
        same = ("n", "p", "fault_names", "_si")
        for o in observers:
            if (any(getattr(o, k) != getattr(o0, k) for k in same) or getattr(o, "_nx", None) != getattr(o0, "_nx", None)
                    or not np.array_equal(o.ii, o0.ii) or not _same(o.oi, o0.oi) or not _same(o.fm, o0.fm)):
                raise ConfigError("Car4WSObserver rows: the runs' observers differ in structure")
        N, n, p = len(observers), o0.n, o0.p
        self._si = o0._si
        none = np.zeros(0, dtype=np.intp)
        self._index = (o0.ii, none if o0.oi is None else o0.oi, none if o0.fm is None else o0.fm)
        self.Phi, self.Gprev, self.G1, self.Cbar = (np.stack([getattr(o, k) for o in observers])
                                                   for k in ("Phi", "Gprev", "G1", "Cbar"))
        self.c = np.array([[o.c0, o.c1] for o in observers])
        self.xbar, self.v, self.z = np.zeros((N, n)), np.zeros((N, 4 + p)), np.zeros((N, p))
        self.a, self.b, self.ez = np.zeros((N, n)), np.zeros((N, n)), np.zeros((N, p))
        self.res_out, self.res_f, self.res_r = np.zeros(N), np.zeros(N), np.zeros(N)
        xhat = self.xbar[:, :2] if o0._si is None else np.full((N, o0._nx), np.nan)
        ff, fr = o0.fault_names
        self.est = EstimateRows(xhat=xhat, faults={ff: self.xbar[:, 2], fr: self.xbar[:, 3]},
                                residuals={"output": self.res_out, ff: self.res_f, fr: self.res_r},
                                outputs={"yaw_rate": self.xbar[:, 0], "side_slip": self.xbar[:, 1]})
        self._args = (self.Phi, self.Gprev, self.G1, self.Cbar, self.c, *self._index, self.xbar, self.v,
                      self.z, self.a, self.b, self.ez, self.res_out, self.res_f, self.res_r)

    def _step(self, U, Y, mode) -> EstimateRows:
        _hinf_rows(*self._args, U, Y, mode)
        if self._si is not None:
            for i, j in self._si:
                self.est.xhat[:, i] = self.xbar[:, j]
        return self.est

    def reset(self, t0: float, Y, xbar0=None) -> EstimateRows:
        if xbar0 is None:
            return self._step(Y, Y, _RESET)
        self.xbar[:] = xbar0
        return self._step(Y, Y, _RESET_GIVEN)

    def update(self, t: float, U, Y) -> EstimateRows:
        return self._step(U, Y, _UPDATE)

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
    from mjfault.synthesis.car_4ws import paper_4ws_model

    observer = Car4WSObserver(design, context.control_dt,
                              input_index=(context.input_names.index("steer_front"),
                                           context.input_names.index("steer_rear")),
                              output_index=oi, fault_names=faults, state_index=si, nx=len(sn),
                              fault_measurements=fm)
    # z: yaw rate and side slip (the paper's identity form adds the two angle faults, rad); an
    # identified design model has the paper's signals, so the paper's model names the units
    observer.units = design_units(paper_4ws_model(args[0], args[1]).linear,
                                  dict(zip(faults, ("f_af", "f_ar"))), {"output": None})
    return observer
