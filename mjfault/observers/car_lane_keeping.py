r"""Runtime descriptor observer of seed 001 (sensor faults on psi_L and y_L).

Built from :func:`mjfault.synthesis.car_lane_keeping.design_lane_keeping_observer`;
no cvxpy at run time (the design is solved once per process, :func:`lane_keeping_design`).

Scenario table (``kind = "car_lane_keeping"``, plant ``bicycle_car``)::

    [[observers]]
    name = "lk"
    kind = "car_lane_keeping"
    vehicle = "seed001"          # design model's vehicle (plant module VEHICLES); default seed001
    speed = 20.0                 # design speed V [m/s]; default the vehicle's (Table I: 20)
    discount = 1.0               # [1/s] of the discounted LMI (34) (0 = as printed: infeasible)
    x_channel = "plant"          # "plant" (P2 block of (37)) | "exogenous"
    faults = ["f_psiL", "f_yL"]  # names of the estimated psi_L and y_L sensor faults
    schedule = "measured"        # premise |alpha_f| from measured beta, r | "estimated" (x-hat)
    residual_tau = 0.05          # [s] low-pass of the |f-hat| and sensor residuals
    initial = "measured"         # x-hat(t0) = the first measurement | "operating_point" (0)

Plant channels used (by name): input ``steer_front`` [rad] (the commanded
steering: the observer does not know the servo), outputs ``side_slip`` (beta),
``yaw_rate``, ``psi_L``, ``y_L`` (the possibly faulty vision outputs) and
``road_curvature`` (rho_ref at the CG: the path plan's, fault free).
"""

from __future__ import annotations

import math

import numpy as np

from mjfault.design_models.vehicle import TS_A, TS_B, TS_C, VEHICLES
from mjfault.errors import ConfigError
from mjfault.kernels import compiled, dot, mv
from mjfault.observers.base import Estimate, EstimateRows, RowBacked, design_units, register_observer, row_form_of
from mjfault.linear import discretize

SCHEDULES = ("measured", "estimated")
X_CHANNELS = ("plant", "exogenous")
INITIALS = ("measured", "operating_point")
SPEC_KEYS = frozenset({"vehicle", "speed", "discount", "x_channel", "faults", "schedule",
                       "residual_tau", "initial"})
# the design model's outputs (beta, r, psi_L, y_L) and rho_ref as the plant names them
PLANT_OUTPUTS = ("side_slip", "yaw_rate", "psi_L", "y_L", "road_curvature")
PLANT_INPUT = "steer_front"
# design-model state -> plant output it is an estimate of (Estimate.outputs)
OUTPUT_OF_STATE = {"beta": "side_slip", "yaw_rate": "yaw_rate", "psi_L": "psi_L", "y_L": "y_L"}


def lane_keeping_design(vehicle: str = "seed001", speed: float | None = None, discount: float = 1.0,
                        x_channel: str = "plant"):
    """The LMI design (34) of seed 001 (memoised and cached by ``synthesis.common.lmi_design``)."""
    from mjfault.synthesis.car_lane_keeping import design_lane_keeping_observer, paper_lane_keeping_model

    return design_lane_keeping_observer(paper_lane_keeping_model(speed=speed, vehicle=vehicle),
                                        discount=discount, x_channel=x_channel)


def _spec_design_args(spec: dict, where: str) -> tuple:
    vehicle = spec.get("vehicle", "seed001")
    if not isinstance(vehicle, str) or vehicle not in VEHICLES:
        raise ConfigError(f"{where}: key 'vehicle' = {vehicle!r}; allowed: {', '.join(map(repr, VEHICLES))}")
    speed = spec.get("speed")
    if speed is not None and (isinstance(speed, bool) or not isinstance(speed, (int, float))
                              or not math.isfinite(speed) or speed <= 0):
        raise ConfigError(f"{where}: key 'speed' = {speed!r}; allowed: a number > 0 [m/s] "
                          "(default the vehicle's)")
    discount = spec.get("discount", 1.0)
    if isinstance(discount, bool) or not isinstance(discount, (int, float)) or not math.isfinite(discount) \
            or discount < 0:
        raise ConfigError(f"{where}: key 'discount' = {discount!r}; allowed: a number >= 0 [1/s]")
    x_channel = spec.get("x_channel", "plant")
    if x_channel not in X_CHANNELS:
        raise ConfigError(f"{where}: key 'x_channel' = {x_channel!r}; allowed: {', '.join(map(repr, X_CHANNELS))}")
    return vehicle, None if speed is None else float(speed), float(discount), x_channel


def design_of(spec: dict, where: str):
    """The Design behind a scenario's observer table (``mjfault design``)."""
    return lane_keeping_design(*_spec_design_args(spec, where))


def _design(spec: dict, where: str, plant_kind: str, identify=None):
    return spec.get("design", "auto"), design_of(spec, where)


@register_observer("car_lane_keeping", plant="bicycle_car", keys=SPEC_KEYS, design=_design)
def from_spec(spec: dict, where: str, context) -> "LaneKeepingObserver":
    """Build the observer of a ``[[observers]]`` table (keys: :data:`SPEC_KEYS`)."""
    args = _spec_design_args(spec, where)
    faults = spec.get("faults", ["f_psiL", "f_yL"])
    if (not isinstance(faults, list) or len(faults) != 2
            or not all(isinstance(f, str) and f and "/" not in f and f not in ("output", "sensor") for f in faults)
            or len(set(faults)) != 2):
        raise ConfigError(f"{where}: key 'faults' = {faults!r}; allowed: two distinct names without '/', "
                          "not 'output' or 'sensor' (the residuals'), for the psi_L and the y_L sensor fault")
    schedule = spec.get("schedule", "measured")
    if schedule not in SCHEDULES:
        raise ConfigError(f"{where}: key 'schedule' = {schedule!r}; allowed: {', '.join(map(repr, SCHEDULES))}")
    initial = spec.get("initial", "measured")
    if initial not in INITIALS:
        raise ConfigError(f"{where}: key 'initial' = {initial!r}; allowed: {', '.join(map(repr, INITIALS))}")
    tau = spec.get("residual_tau", 0.05)
    if isinstance(tau, bool) or not isinstance(tau, (int, float)) or not math.isfinite(tau) or tau < 0:
        raise ConfigError(f"{where}: key 'residual_tau' = {tau!r}; allowed: a number >= 0 [s]")
    missing = [n for n in PLANT_OUTPUTS if n not in context.output_names]
    if missing or PLANT_INPUT not in context.input_names:
        raise ConfigError(f"{where}: seed 001's observer needs input {PLANT_INPUT!r} and outputs "
                          f"{', '.join(PLANT_OUTPUTS)}; the plant lacks "
                          f"{', '.join(missing + ([PLANT_INPUT] if PLANT_INPUT not in context.input_names else []))}")
    design = lane_keeping_design(*args)
    observer = LaneKeepingObserver(
        design, context.control_dt, input_index=context.input_names.index(PLANT_INPUT),
        fault_names=tuple(faults), schedule=schedule, residual_tau=float(tau), initial=initial,
        output_index=[context.output_names.index(n) for n in PLANT_OUTPUTS],
        plant_state_names=tuple(context.state_names))
    model = design.model  # the synthesis view; its plant_model carries the names and units
    outputs = model.output_names
    observer.units = design_units(model.plant_model.linear, dict(zip(faults, model.plant_model.fault_names)),
                                  {"output": outputs, "sensor": outputs})
    return observer


class LaneKeepingObserver(RowBacked):
    r"""TS descriptor observer (20) of seed ``001_c599f710974b27ab.txt`` with (27), (31).

    .. math::

        \bar E\dot z = \sum_{j=1}^2 h_j(|\alpha_f|)(S_j z + \bar B_j \bar u),\qquad
        \hat{\bar x} = z + L y,\qquad \hat f = (F^TF)^{-1}F^T\hat{\bar f}\ \ (19)

    Implemented in the coordinates w = T z, T = [[I, 0], [C, I]] (module docstring of
    the synthesis: T S~_j T^-1 = [[A_j, Theta R^-1], [0, -R^-1]], T B~_j = [B_j; 0]),
    which is the same observer, exactly:

    .. math::

        \dot{\hat x} = \sum_j h_j (A_j\hat x + B_j\bar u) + \Theta R^{-1}\varepsilon,\qquad
        \dot\varepsilon = -R^{-1}\varepsilon,\qquad
        \hat{\bar f} = y - C\hat x + \varepsilon

    with eps = C x-hat + f-bar-hat - y (= -(y - C-bar x-bar-hat), the output error).
    Discretisation at the control period dt: exact zero-order hold of [x-hat; eps]
    per rule (matrices Ad_j, Bd_j computed once), blended with h_j (the blend of the
    rules' discretisations, exact for each rule alone; for a blend it differs from the
    discretised blended system by O(dt^2) terms of [A_1, A_2]); the steering
    input u_{k-1} is held as on the plant, the curvature enters as the mean of its
    values at t_{k-1} and t_k (exact for a ramp). The memberships (11)-(12) are
    evaluated at run time at |alpha_f| = |delta_f - beta - l_f r / V| (7):
    ``schedule="measured"`` uses the mean of the measured (fault-free) beta and yaw
    rate at t_{k-1}, t_k (C = I_4 measures them); ``"estimated"`` uses x-hat at
    t_{k-1} (the paper's "unmeasurable premise" reading; needed when C lacks them).

    Inputs the observer needs (SI): ``u[input_index]`` = front steering angle
    delta_f [rad] as commanded (held over the step); ``y`` = the model's outputs
    in ``design.model.output_names`` order (default beta [rad], yaw_rate [rad/s],
    psi_L [rad], y_L [m], the last two possibly faulty) followed by the road
    curvature rho_ref [1/m] at the vehicle (known: path plan / camera; fault free),
    or, with ``output_index``, the plant's whole output vector from which those
    five are taken (positions ``output_index``).

    Estimate: ``xhat`` (beta, yaw_rate, psi_L, y_L), or with ``plant_state_names``
    a vector in that order holding the design states whose names it contains
    (``estimated_states``: their positions) and NaN elsewhere; ``outputs``: the
    fault-free output estimates C x-hat under the plant's names (side_slip,
    yaw_rate, psi_L, y_L; ``output_estimates``); ``faults`` {f_psiL [rad],
    f_yL [m]} (names configurable), residuals:

    * ``"output"``: ||eps|| = ||y - C-bar x-bar-hat||, eq. (21) with W = I. It obeys
      the autonomous eps' = -R^-1 eps, so it decays whatever the faults: it cannot
      detect them (structural, see the synthesis module).
    * ``"sensor"``: ||y - C x-hat|| (the fault-free output estimate), and one
      entry per fault name: |f-hat_i|; both low-pass filtered with time constant
      ``residual_tau`` (exact first order at dt; 0 = unfiltered).
    """

    name = "seed001_descriptor"
    disturbance_names = ()

    def __init__(self, design, dt: float, *, input_index: int = 0,
                 fault_names: tuple[str, ...] = ("f_psiL", "f_yL"), schedule: str = "measured",
                 residual_tau: float = 0.05, output_index=None, plant_state_names=None,
                 initial: str = "measured"):
        where = "LaneKeepingObserver"
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (math.isfinite(dt) and dt > 0):
            raise ConfigError(f"{where}: dt = {dt!r}; allowed: finite > 0 [s]")
        if schedule not in SCHEDULES:
            raise ConfigError(f"{where}: schedule = {schedule!r}; allowed: {', '.join(SCHEDULES)}")
        if initial not in INITIALS:
            raise ConfigError(f"{where}: initial = {initial!r}; allowed: {', '.join(INITIALS)}")
        self.initial = initial
        if not (isinstance(input_index, (int, np.integer)) and input_index >= 0):
            raise ConfigError(f"{where}: input_index = {input_index!r}; allowed: int >= 0")
        if not (isinstance(residual_tau, (int, float)) and math.isfinite(residual_tau)
                and residual_tau >= 0):
            raise ConfigError(f"{where}: residual_tau = {residual_tau!r}; allowed: >= 0 [s]")
        model = design.model
        A, B, C, F = model.A, model.B, model.C, model.F
        r, n, _ = A.shape
        p = C.shape[0]
        q = F.shape[1]
        fault_names = tuple(fault_names)
        if len(fault_names) != q or len(set(fault_names)) != q or not all(
                isinstance(f, str) and f for f in fault_names):
            raise ConfigError(f"{where}: fault_names = {fault_names!r}; allowed: {q} distinct names "
                              f"(the columns of F: {model.fault_names})")
        if schedule == "measured" and not {"beta", "yaw_rate"} <= set(model.output_names):
            raise ConfigError(f"{where}: schedule = 'measured' needs beta and yaw_rate among the "
                              f"outputs {model.output_names}; use schedule = 'estimated'")
        self.model = model
        self.design = design
        self.dt = float(dt)
        self.n, self.p, self.q, self.r = n, p, q, r
        self.iu = int(input_index)
        self.schedule = schedule
        self.fault_names = fault_names
        self.residual_names = ("output", "sensor") + fault_names
        self.lf_over_V = model.lf / model.V
        K1 = design.gains["K1"]
        Rinv = np.linalg.inv(design.gains["R"])
        nb = n + p
        Ad = np.zeros((r, nb, nb))
        Bd = np.zeros((r, nb, B.shape[2]))
        for j in range(r):
            Aa = np.block([[A[j], K1], [np.zeros((p, n)), -Rinv]])
            Ba = np.vstack([B[j], np.zeros((p, B.shape[2]))])
            Ad[j], Bd[j] = discretize(Aa, self.dt, zoh=Ba)[:2]
        self.Ad, self.Bd = Ad, Bd
        if r != 2:
            raise ConfigError(f"{where}: the design has {r} rules; this observer blends 2 (eq. 8, nl = 1)")
        self._dAd, self._dBd = Ad[0] - Ad[1], Bd[0] - Bd[1]
        self._Ad1, self._Bd1 = Ad[1], Bd[1]
        self.C = C.copy()
        self.Cpinv = np.linalg.pinv(C)
        self.Fpinv = np.linalg.solve(F.T @ F, F.T)  # (F^T F)^-1 F^T of (19)
        self.iy_beta = model.output_names.index("beta") if "beta" in model.output_names else None
        self.iy_r = model.output_names.index("yaw_rate") if "yaw_rate" in model.output_names else None
        self.lpf = 1.0 - math.exp(-self.dt / residual_tau) if residual_tau > 0 else 1.0
        if output_index is None:
            self._iy = None
        else:
            self._iy = np.asarray(output_index, dtype=np.intp).reshape(-1)
            if self._iy.shape != (p + 1,) or (self._iy < 0).any():
                raise ConfigError(f"{where}: output_index = {output_index!r}; allowed: {p + 1} positions "
                                  f"of {model.output_names} + ('rho_ref',) in the plant's outputs")
        # fault-free output estimates C x-hat under the plant's output names
        self.output_estimates = tuple(OUTPUT_OF_STATE[o] for o in model.output_names)
        self._out_rows = tuple(model.state_names.index(o) for o in model.output_names)
        if plant_state_names is None:
            self._xplant = np.zeros(n)  # x-hat itself, once the row exists
            self._map = ()
            self.estimated_states = tuple(range(n))
        else:
            names = tuple(plant_state_names)
            self._map = tuple((names.index(s), i) for i, s in enumerate(model.state_names) if s in names)
            self.estimated_states = tuple(j for j, _ in self._map)
            self._xplant = np.full(len(names), np.nan)
        # the single observer is its own row (N = 1): one computation for a run and a batch
        self._rows = LaneKeepingRows([self])
        r0 = self._rows
        self.xe, self.xhat, self.fbar, self.fhat, self.y_prev, self.h = (
            getattr(r0, k)[0] for k in ("xe", "xhat", "fbar", "fhat", "y_prev", "h"))
        self._xplant = r0.est.xhat[0]
        self.est = Estimate(xhat=self._xplant, faults={f: 0.0 for f in fault_names},
                            residuals={k: 0.0 for k in self.residual_names},
                            outputs={o: 0.0 for o in self.output_estimates})

    def _as_row(self, y) -> np.ndarray:
        """``y`` as a (1, .) row, checked: the plant's outputs (with output_index) or the
        observer's (p + 1) measurements."""
        y = np.asarray(y, float)
        if self._iy is None:
            if y.shape != (self.p + 1,):
                raise ConfigError(f"LaneKeepingObserver: y has shape {y.shape}; allowed: ({self.p + 1},) "
                                  f"= {self.model.output_names} + ('rho_ref',)")
        elif y.ndim != 1 or y.shape[0] <= self._iy.max():
            raise ConfigError(f"LaneKeepingObserver: y has shape {y.shape}; allowed: the plant's outputs "
                              f"(positions {self._iy.tolist()} are read)")
        return y.reshape(1, -1)

    def _fill(self) -> Estimate:
        r, est = self._rows, self.est
        outs = est.outputs
        for o, i in zip(self.output_estimates, self._out_rows):
            outs[o] = r.xhat.item(0, i)
        res = est.residuals
        res["output"] = r.res_out.item(0)
        res["sensor"] = r.res_sensor.item(0)
        for i, f in enumerate(self.fault_names):
            est.faults[f] = r.fhat.item(0, i)
            res[f] = r.res_f.item(0, i)
        return est

    def reset(self, t0: float, y0, xhat0=None) -> Estimate:
        """x-hat(t0) = xhat0, by default C^+ y0 (``initial="measured"``: no fault at t0;
        f-bar-hat(t0) = 0, eps(t0) = C x-hat(t0) - y0, 0 for C = I) or 0
        (``"operating_point"``: straight on the lane centre; then f-bar-hat(t0) =
        y0 - C x-hat(t0), the first readings' offsets, so eps(t0) = 0: an eps(t0)
        would reach x-hat through Theta R^-1 and stay in the integrators).

        The psi_L, y_L estimates are open-loop integrators (module docstring of the
        synthesis): an error in x-hat(t0) is never corrected, and one of psi_L makes
        y_L drift at V times it. With "measured" the first sample's noise is that
        error (1e-3 rad of psi_L noise: 0.02 m/s of y_L drift at 20 m/s)."""
        y = self._as_row(y0)
        if xhat0 is not None:
            x0 = np.asarray(xhat0, float)
            if x0.shape != (self.n,):
                raise ConfigError(f"LaneKeepingObserver.reset: xhat0 has shape {x0.shape}; allowed: ({self.n},)")
            x0 = x0[None]
        self._rows.reset(t0, y, x0 if xhat0 is not None else None)
        return self._fill()



# how the kernel below starts x-hat at a reset (or advances it)
_UPDATE, _RESET_MEASURED, _RESET_ZERO, _RESET_GIVEN = range(4)
_TS = np.array([*TS_A, *TS_B, *TS_C])  # the memberships' constants, handed to the kernel at run time


@compiled
def _membership(x, ts):
    """h_1, h_2 of (11)-(12) (``ts_membership``, the same operations) at |alpha_f| = x."""
    x = abs(x)
    xi1 = 1.0 / (1.0 + abs((x - ts[4]) / ts[0]) ** (2.0 * ts[2]))
    xi2 = 1.0 / (1.0 + abs((x - ts[5]) / ts[1]) ** (2.0 * ts[3]))
    s = xi1 + xi2
    return xi1 / s, xi2 / s


@compiled
def _ts_rows(Ad1, dAd, Bd1, dBd, C, Cpinv, Fpinv, lfv, lpf, ts, iy, ib, ir, iu, measured, xe, y_prev, h, w,
             Ah, Bh, t1, t2, xhat, es, fbar, fhat, res_out, res_sensor, res_f, ysel, U, Y, mode):
    """Every row's step of the observer above (``_UPDATE``: u held, the memberships at the step's
    mean premise, the blended exact discretisation) or start (``_RESET_*``), then the estimates
    and the residuals; ``iy`` empty: Y holds the observer's measurements themselves."""
    nb, n, p, q = xe.shape[1], xhat.shape[1], es.shape[1], fhat.shape[1]
    for r in range(xe.shape[0]):
        for j in range(p + 1):
            ysel[r, j] = Y[r, iy[j]] if iy.shape[0] > 0 else Y[r, j]
        y = ysel[r]
        if mode == _UPDATE:
            steer = U[r, iu]
            if measured:
                beta = 0.5 * (y_prev[r, ib] + y[ib])
                rate = 0.5 * (y_prev[r, ir] + y[ir])
            else:
                beta, rate = xe[r, 0], xe[r, 1]
            h0, h1 = _membership(abs(steer - beta - lfv[r] * rate), ts)
            h[r, 0], h[r, 1] = h0, h1
            w[r, 0] = steer
            w[r, 1] = 0.5 * (y_prev[r, p] + y[p])
            # h1 M1 + h2 M2 = M2 + h1 (M1 - M2) (h1 + h2 = 1)
            for i in range(nb):
                for j in range(nb):
                    Ah[r, i, j] = dAd[r, i, j] * h0 + Ad1[r, i, j]
                for j in range(w.shape[1]):
                    Bh[r, i, j] = dBd[r, i, j] * h0 + Bd1[r, i, j]
            mv(Ah[r], xe[r], t1[r])
            mv(Bh[r], w[r], t2[r])
            for i in range(nb):
                xe[r, i] = t1[r, i] + t2[r, i]
        else:
            if mode == _RESET_MEASURED:
                mv(Cpinv[r], y[:p], xhat[r])
                for i in range(n):
                    xe[r, i] = xhat[r, i]
            elif mode == _RESET_ZERO:
                for i in range(n):
                    xe[r, i] = 0.0
            if mode == _RESET_ZERO:
                for i in range(p):
                    xe[r, n + i] = 0.0
            else:  # eps(t0) = C x-hat(t0) - y0
                mv(C[r], xe[r, :n], es[r])
                for i in range(p):
                    xe[r, n + i] = es[r, i] - y[i]
            res_sensor[r] = 0.0
            for i in range(q):
                res_f[r, i] = 0.0
        for i in range(n):
            xhat[r, i] = xe[r, i]
        mv(C[r], xhat[r], es[r])
        for i in range(p):
            es[r, i] = y[i] - es[r, i]  # y - C x-hat
            fbar[r, i] = es[r, i] + xe[r, n + i]  # f-bar-hat = y - C x-hat + eps
        mv(Fpinv[r], fbar[r], fhat[r])
        a = lpf[r] if mode == _UPDATE else 1.0
        res_out[r] = math.sqrt(dot(xe[r, n:], xe[r, n:]))
        e = math.sqrt(dot(es[r], es[r]))
        res_sensor[r] += a * (e - res_sensor[r])
        for i in range(q):
            res_f[r, i] += a * (abs(fhat[r, i]) - res_f[r, i])
        for j in range(p + 1):
            y_prev[r, j] = y[j]


@row_form_of(LaneKeepingObserver)
class LaneKeepingRows:
    """N runs' :class:`LaneKeepingObserver` as rows of one compiled step (the single observer is
    its own row), each run's own design matrices (the runs may differ in design, not in
    structure)."""

    def __init__(self, observers):
        o0 = observers[0]
        same = ("n", "p", "q", "r", "iu", "schedule", "initial", "fault_names", "_map", "iy_beta", "iy_r",
                "output_estimates", "_out_rows")
        for o in observers:
            if any(getattr(o, k) != getattr(o0, k) for k in same) or (o._iy is None) != (o0._iy is None) or (
                    o._iy is not None and not np.array_equal(o._iy, o0._iy)) or o._xplant.shape != o0._xplant.shape:
                raise ConfigError("LaneKeepingObserver rows: the runs' observers differ in structure")
        N, n, p, q = len(observers), o0.n, o0.p, o0.q
        nb, nw = o0.Ad.shape[1], o0.Bd.shape[2]
        self.initial = o0.initial
        self._map = o0._map
        self.Ad1, self.dAd, self.Bd1, self.dBd = (np.stack([getattr(o, k) for o in observers]) for k in (
            "_Ad1", "_dAd", "_Bd1", "_dBd"))
        self.C, self.Cpinv, self.Fpinv = (np.stack([getattr(o, k) for o in observers]) for k in ("C", "Cpinv", "Fpinv"))
        self.lfv = np.array([o.lf_over_V for o in observers])
        self.lpf = np.array([o.lpf for o in observers])
        self.xe, self.t1, self.t2 = np.zeros((N, nb)), np.zeros((N, nb)), np.zeros((N, nb))
        self.Ah, self.Bh, self.w = np.zeros((N, nb, nb)), np.zeros((N, nb, nw)), np.zeros((N, nw))
        self.xhat, self.es, self.fbar, self.fhat = np.zeros((N, n)), np.zeros((N, p)), np.zeros((N, p)), np.zeros((N, q))
        self.y_prev, self.ysel, self.h = np.zeros((N, p + 1)), np.zeros((N, p + 1)), np.zeros((N, 2))
        self.res_out, self.res_sensor, self.res_f = np.zeros(N), np.zeros(N), np.zeros((N, q))
        xplant = self.xhat if not o0._map else np.full((N, o0._xplant.shape[0]), np.nan)
        self.est = EstimateRows(
            xhat=xplant, faults={f: self.fhat[:, i] for i, f in enumerate(o0.fault_names)},
            residuals={"output": self.res_out, "sensor": self.res_sensor,
                       **{f: self.res_f[:, i] for i, f in enumerate(o0.fault_names)}},
            outputs={o: self.xhat[:, i] for o, i in zip(o0.output_estimates, o0._out_rows)})
        iy = np.zeros(0, dtype=np.intp) if o0._iy is None else o0._iy
        self._args = (self.Ad1, self.dAd, self.Bd1, self.dBd, self.C, self.Cpinv, self.Fpinv, self.lfv, self.lpf,
                      _TS, iy, -1 if o0.iy_beta is None else o0.iy_beta, -1 if o0.iy_r is None else o0.iy_r,
                      o0.iu, o0.schedule == "measured", self.xe, self.y_prev, self.h, self.w, self.Ah, self.Bh,
                      self.t1, self.t2, self.xhat, self.es, self.fbar, self.fhat, self.res_out, self.res_sensor,
                      self.res_f, self.ysel)

    def _step(self, U, Y, mode) -> EstimateRows:
        _ts_rows(*self._args, U, Y, mode)
        for j, i in self._map:
            self.est.xhat[:, j] = self.xhat[:, i]
        return self.est

    def reset(self, t0: float, Y, xhat0=None) -> EstimateRows:
        if xhat0 is not None:
            self.xe[:, :self.xhat.shape[1]] = xhat0
            return self._step(Y, Y, _RESET_GIVEN)
        return self._step(Y, Y, _RESET_MEASURED if self.initial == "measured" else _RESET_ZERO)

    def update(self, t: float, U, Y) -> EstimateRows:
        return self._step(U, Y, _UPDATE)
