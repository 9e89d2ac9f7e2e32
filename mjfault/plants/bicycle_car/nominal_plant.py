"""The nominal plant: the bicycle + lane model (or seed 002's model) as an ODE."""

from __future__ import annotations

import math

import numpy as np

from mjfault.design_models.car_4ws import FourWheelSteeringDesignModel, design_model_4ws, identified_4ws
from mjfault.design_models.vehicle import (DISTURBANCE_INPUTS, INPUT_NAMES, OUTPUT_NAMES, TIRE_SCALINGS, TS_CYF,
                                           TS_CYR, UNITS, Vehicle, pacejka, positive_or_none, tire_at_mu,
                                           ts_tire_force, vehicle_by_name)
from mjfault.errors import ConfigError
from mjfault.mismatch import Knob

from ..nominal import NominalPlant
from ..base import register_plant
from .common import PHYSICS_DT, ROAD_TARGET
from .road import Road, make_road

__all__ = [
    'NOMINAL_STATE_NAMES', 'NOMINAL_TIRES', 'NOMINAL_MODELS', 'PAPER4WS_DISTURBANCE_INPUTS',
    'BicycleCarNominal'
]

# --- nominal plant -----------------------------------------------------------------------------
NOMINAL_STATE_NAMES = ("beta", "yaw_rate", "psi_L", "y_L", "s")
NOMINAL_TIRES = ("linear", "pacejka", "ts")


def _nominal_coefficients(p, veh: Vehicle, V: float, scaling: str, tire: str, road: Road, gust: list) -> tuple:
    mu = float(p["mu"])
    if not (math.isfinite(mu) and mu > 0.0):
        raise ConfigError(f"BicycleCarNominal: mu = {mu!r}; allowed: > 0")
    front, rear = tire_at_mu(veh.front, mu, scaling), tire_at_mu(veh.rear, mu, scaling)
    kind = NOMINAL_TIRES.index(tire)
    return (kind, veh.mass, veh.yaw_inertia, veh.a, veh.b, V, veh.look_ahead, veh.wind_arm,
            front, rear, road, gust)


def _axle_forces(kind, front, rear, af, ar):
    if kind == 0:
        return front[0] * front[1] * front[2] * af, rear[0] * rear[1] * rear[2] * ar
    if kind == 1:
        return pacejka(af, *front), pacejka(ar, *rear)
    aa = abs(af)  # seed 001 (9): both axles weighted by |alpha_f|, two tyres per axle
    return 2.0 * ts_tire_force(af, TS_CYF, aa), 2.0 * ts_tire_force(ar, TS_CYR, aa)


def _nominal_rhs(x, u, c):
    """Seed 001 eq. (4) with rear steering; linear (7) slip angles; rho_ref = road curvature at s."""
    kind, m, J, a, b, V, ls, lw, front, rear, road, gust = c
    beta, r, psi_l = x[0], x[1], x[2]
    af = u[0] - beta - a * r / V
    ar = u[1] - beta + b * r / V
    Ff, Fr = _axle_forces(kind, front, rear, af, ar)
    fv = gust[0]
    rho = road.curvature_at(x[4])
    return [
        (Ff + Fr + fv) / (m * V) - r,
        (a * Ff - b * Fr + lw * fv) / J,
        r - V * rho,
        V * beta + ls * r + V * psi_l - ls * V * rho,
        V,
    ]


NOMINAL_MODELS = ("bicycle", "paper_4ws")
PAPER4WS_DISTURBANCE_INPUTS = ("gust_force", "d")


def _paper4ws_coefficients(p, dm: FourWheelSteeringDesignModel, veh: Vehicle, road: Road, gust: list) -> tuple:
    """Seed 002's (13) at sigma: linear axle stiffnesses c_i (1 + sigma N) (= A + sigma D1, B + sigma D2)."""
    mu = float(p["mu"])
    if not (math.isfinite(mu) and mu > 0.0):
        raise ConfigError(f"BicycleCarNominal: mu = {mu!r}; allowed: > 0")
    scale = 1.0 + dm.sigma * dm.N
    front = (-dm.k1 * scale, 1.0, 1.0, 0.0)  # _axle_forces' linear kind: B C D alpha
    rear = (-dm.k2 * scale, 1.0, 1.0, 0.0)
    extra = (float(dm.G_tilde[0, 0]), float(dm.G_tilde[1, 0]), dm.phi_gains[0], dm.phi_gains[1])
    return (0, dm.mass, dm.inertia, dm.a, dm.b, dm.speed, veh.look_ahead, veh.wind_arm, front, rear,
            road, gust, extra)


def _paper4ws_rhs(x, u, c):
    """Seed 002 (13) in (beta, r, psi_L, y_L, s): (10) with stiffness k (1 + sigma N), + G~ d + phi~(x)."""
    _, m, J, a, b, V, ls, lw, front, rear, road, gust, (g_r, g_b, p_r, p_b) = c
    beta, r, psi_l = x[0], x[1], x[2]
    Ff = front[0] * (u[0] - beta - a * r / V)
    Fr = rear[0] * (u[1] - beta + b * r / V)
    fv, d = gust[0], gust[1]
    sb = math.sin(beta)
    rho = road.curvature_at(x[4])
    return [
        (Ff + Fr + fv) / (m * V) - r + g_b * d + p_b * sb,
        (a * Ff - b * Fr + lw * fv) / J + g_r * d + p_r * sb,
        r - V * rho,
        V * beta + ls * r + V * psi_l - ls * V * rho,
        V,
    ]


@register_plant("bicycle_car")
class BicycleCarNominal(NominalPlant):
    r"""The bicycle + lane model (seed 001 eq. 4, rear steering as seed 002) as an ODE.

    States :data:`NOMINAL_STATE_NAMES`: beta, r, psi_L, y_L and the arc
    length s along the road (s' = V) that gives rho_ref(s). Inputs:
    ``steer_front``, ``steer_rear`` [rad], applied directly (no servo). The
    gust F_v: :meth:`set_gust`. Tyres (``tire``): ``"linear"`` (default,
    axle stiffness B C D of the MuJoCo plant's magic formula, so at small
    slip both plants agree), ``"pacejka"`` (the same magic formula on the
    linear slip angles (7)), ``"ts"`` (seed 001's identified TS forces (9),
    vehicle "seed001" only). Outputs: the MuJoCo plant's names
    (:data:`OUTPUT_NAMES`); lateral_accel = (F_f + F_r + F_v)/m, the CG
    deviation e = y_L - l_s psi_L, x, y from the road at s plus e along the
    normal, yaw = heading(s) + psi_L, the steering angles are the inputs,
    speed V, roll 0. Parameters: ``mu`` (alias ``("geom", "road",
    "friction")``).

    ``model="paper_4ws"`` (seed 002's paper model, :func:`_paper4ws_rhs`):
    beta and r follow (13) of seed 002, x' = (A + sigma D1) x + (B + sigma
    D2) u + G~ d + phi~(x) of :func:`design_model_4ws` at this speed (linear
    tyres of stiffness k_i (1 + sigma N), ``sigma`` default 0.25 as the
    paper simulates; the faults enter u upstream), plus the gust as above;
    disturbance inputs ``gust_force`` [N] and ``d`` (the paper's d, through
    G~ = (pi/180)[1, 1]^T). mu is recorded only (seed 002's matrices do not
    depend on it). Tyre forces and lateral_accel are the linear axle forces
    (phi~ and G~ d are not forces).
    """

    units = UNITS
    mismatch_knobs = {
        "adhesion": Knob("the road's friction mu", "x", "scale", (("geom", ROAD_TARGET, "friction", 0),)),
    }

    disturbance_inputs = DISTURBANCE_INPUTS

    def __init__(self, physics_dt: float | None = None, vehicle: str = "seed001", speed: float | None = None,
                 mu: float | None = None, road="straight", tire: str = "linear",
                 tire_scaling: str = "similarity", model: str = "bicycle", sigma: float | None = None):
        where = type(self).__name__
        veh = vehicle_by_name(vehicle, where)
        if model not in NOMINAL_MODELS:
            raise ConfigError(f"{where}: model = {model!r}; allowed: {', '.join(map(repr, NOMINAL_MODELS))}")
        if model == "bicycle" and sigma is not None:
            raise ConfigError(f"{where}: sigma = {sigma!r} is an option of model = 'paper_4ws' only")
        if model == "paper_4ws" and tire != "linear":
            raise ConfigError(f"{where}: model = 'paper_4ws' has seed 002's linear tyres; allowed: "
                              f"tire = 'linear' (got {tire!r})")
        V = veh.speed if speed is None else positive_or_none(speed, "speed", where)
        mu = veh.mu if mu is None else positive_or_none(mu, "mu", where)
        if tire not in NOMINAL_TIRES:
            raise ConfigError(f"{where}: tire = {tire!r}; allowed: {', '.join(map(repr, NOMINAL_TIRES))}")
        if tire == "ts" and vehicle != "seed001":
            raise ConfigError(f"{where}: tire = 'ts' is seed 001's identified tyre; allowed with "
                              f"vehicle = 'seed001' only (got {vehicle!r})")
        if tire_scaling not in TIRE_SCALINGS:
            raise ConfigError(f"{where}: tire_scaling = {tire_scaling!r}; allowed: "
                              f"{', '.join(map(repr, TIRE_SCALINGS))}")
        self.vehicle, self.speed, self.tire, self.tire_scaling = veh, V, tire, tire_scaling
        # where mu does not enter the forces, the adhesion knob would be a no-op
        if model == "paper_4ws":
            self.inert_knobs = {"adhesion": "seed 002's model (model = 'paper_4ws') does not depend on mu"}
        elif tire == "ts":
            self.inert_knobs = {"adhesion": "seed 001's identified tyre forces (tire = 'ts') do not depend on mu"}
        elif tire == "linear" and tire_scaling == "similarity":
            self.inert_knobs = {"adhesion": "linear tyres with tire_scaling = 'similarity' keep their "
                                            "cornering stiffness B C D whatever mu"}
        self.road = make_road(road, where)
        self.model_kind = model
        self._gust = [0.0, 0.0]  # gust F_v [N], seed 002's d (paper_4ws)
        road_ = self.road
        gust = self._gust
        if model == "paper_4ws":
            self.design_4ws = design_model_4ws(V, vehicle, mu=mu, sigma=0.25 if sigma is None else sigma)
            dm = self.design_4ws
            rhs, coefficients = _paper4ws_rhs, lambda p: _paper4ws_coefficients(p, dm, veh, road_, gust)
            dist_inputs = PAPER4WS_DISTURBANCE_INPUTS
        else:
            rhs = _nominal_rhs
            coefficients = lambda p: _nominal_coefficients(p, veh, V, tire_scaling, tire, road_, gust)  # noqa: E731
            dist_inputs = DISTURBANCE_INPUTS
        super().__init__(
            rhs=rhs,
            coefficients=coefficients,
            disturbance_inputs=dist_inputs,
            parameters={"mu": mu},
            state_names=NOMINAL_STATE_NAMES,
            input_names=INPUT_NAMES,
            output_names=OUTPUT_NAMES,
            C=np.zeros((len(OUTPUT_NAMES), len(NOMINAL_STATE_NAMES))),
            x_operating_point=[0.0] * len(NOMINAL_STATE_NAMES),
            physics_dt=PHYSICS_DT if physics_dt is None else physics_dt,
            aliases={("geom", ROAD_TARGET, "friction"): "mu"},
        )
        self._u = [0.0, 0.0]
        self._dist = {"gust_force": 0.0, "front_tire_force": 0.0, "rear_tire_force": 0.0,
                      "road_curvature": 0.0, "mu": 0.0}

    def reset(self, x0=None) -> None:
        super().reset(x0)
        self._gust[0] = 0.0
        self._gust[1] = 0.0
        self._u = [0.0, 0.0]

    def set_gust(self, force: float) -> None:
        """Lateral wind-gust force F_v [N] at l_w ahead of the CG (B_d's first column of (13))."""
        f = float(force)
        if not math.isfinite(f):
            raise ConfigError(f"{type(self).__name__}.set_gust: force = {force!r}; allowed: a finite number [N]")
        self._gust[0] = f

    def set_disturbance_inputs(self, values) -> None:
        if len(values) != len(self.disturbance_inputs):
            raise ConfigError(f"{type(self).__name__}.set_disturbance_inputs: {len(values)} values; "
                              f"inputs: {', '.join(self.disturbance_inputs)}")
        self.set_gust(values[0])
        if len(values) > 1:  # paper_4ws: seed 002's d
            d = float(values[1])
            if not math.isfinite(d):
                raise ConfigError(f"{type(self).__name__}.set_disturbance_inputs: d = {d!r}; allowed: finite")
            self._gust[1] = d

    def advance(self, u: np.ndarray, nsteps: int) -> None:
        super().advance(u, nsteps)
        self._u = [float(u[0]), float(u[1])]

    def _forces(self, x, u):
        kind, m, J, a, b, V, *_ = self._coef[:6]
        front, rear = self._coef[8], self._coef[9]
        af = u[0] - x[0] - a * x[1] / V
        ar = u[1] - x[0] + b * x[1] / V
        return _axle_forces(kind, front, rear, af, ar)

    def _out(self, x, u, out) -> None:
        m, V, ls = self.vehicle.mass, self.speed, self.vehicle.look_ahead
        Ff, Fr = self._forces(x, u)
        e = x[3] - ls * x[2]
        X, Y, th, _ = self.road.at(x[4])
        out[0] = x[1]
        out[1] = x[0]
        out[2] = (Ff + Fr + self._gust[0]) / m
        out[3] = x[3]
        out[4] = x[2]
        out[5] = e
        out[6] = u[0]
        out[7] = u[1]
        out[8] = V
        out[9] = X - e * math.sin(th)
        out[10] = Y + e * math.cos(th)
        out[11] = th + x[2]
        out[12] = 0.0
        out[13] = self.road.curvature_at(x[4])

    def outputs(self, out: np.ndarray) -> None:
        self._out(self._x, self._u, out)

    def disturbances(self) -> dict[str, float]:
        Ff, Fr = self._forces(self._x, self._u)
        dist = self._dist
        dist["gust_force"] = self._gust[0]
        dist["front_tire_force"] = Ff
        dist["rear_tire_force"] = Fr
        dist["road_curvature"] = self.road.curvature_at(self._x[4])
        dist["mu"] = self._params["mu"]
        return dist

    def identified_design_model(self, kind: str, **params):
        """Seed 002's model with A, B from this ODE's linearization (its beta, yaw_rate rows)."""
        lin = self.linearize()
        i = [lin.state_names.index("beta"), lin.state_names.index("yaw_rate")]
        j = [lin.input_names.index("steer_front"), lin.input_names.index("steer_rear")]
        return identified_4ws(kind, params, lin.A[np.ix_(i, i)], lin.B[np.ix_(i, j)])

    def linearize(self, x0=None, u0=None, eps: float = 1e-6):
        """(A, B) from the base class; C, D by central differences of the outputs."""
        lin = super().linearize(x0, u0, eps)
        A, B = lin.A, lin.B
        x = np.array(self._x_op if x0 is None else self._state_vector(x0, "linearize"), dtype=float)
        u = np.zeros(2) if u0 is None else np.array(u0, dtype=float).reshape(-1)
        ny = len(self.output_names)
        yp, ym = np.zeros(ny), np.zeros(ny)
        C, D = np.zeros((ny, x.size)), np.zeros((ny, 2))
        for i in range(x.size):
            e = np.zeros(x.size)
            e[i] = step = eps * max(1.0, abs(x[i]))
            self._out(list(x + e), list(u), yp)
            self._out(list(x - e), list(u), ym)
            C[:, i] = (yp - ym) / (2 * step)
        for j in range(2):
            e = np.zeros(2)
            e[j] = step = eps * max(1.0, abs(u[j]))
            self._out(list(x), list(u + e), yp)
            self._out(list(x), list(u - e), ym)
            D[:, j] = (yp - ym) / (2 * step)
        return self.linear_model(A, B, C, D)
