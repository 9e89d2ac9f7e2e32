r"""Bicycle-model car, lateral dynamics (seeds 001_c599f710974b27ab.txt and 002_836f6228d3cfd55a.txt).

Seed 001 (Boukhari, Chaibet, Boukhnifer, Glaser, SSD 2016): the lateral and
vision model (1)-(4), the magic-formula tyres (5)-(7), the Takagi-Sugeno
model (9)-(13) and Table I. Seed 002 (4WS actuator-fault diagnosis): the
two-input (front, rear steering) model (1)-(11) and the vehicle of section 4
(m = 1274 kg, Iz = 1523 kg m^2, a = 1.016 m, b = 1.562 m). This module holds

* the two parameter sets (:data:`VEHICLES`), the magic formula
  (:func:`pacejka`) and the road geometry (:class:`Road`,
  :func:`straight_road`, :func:`double_lane_change`, :func:`vision_outputs`);
* the design models :func:`design_model_lane_keeping` (seed 001's TS model
  (13)) and :func:`design_model_4ws` (seed 002's (10)-(11), augmented (15));
* the MuJoCo plant :class:`BicycleCarMujoco` and the nominal plant
  :class:`BicycleCarNominal` (the linear bicycle + lane model as an ODE).

The model, with axle forces (seed 001 writes ``2 F`` for two tyres per axle;
here ``F_f``, ``F_r`` are axle forces) and rear steering (seed 002):

.. math::

    \dot\beta &= \frac{F_f\cos\delta_f + F_r\cos\delta_r + F_v}{m V} - r, \qquad
    \dot r = \frac{a F_f\cos\delta_f - b F_r\cos\delta_r + l_w F_v}{J} \\
    \dot\psi_L &= r - V\rho_{ref}, \qquad
    \dot y_L = V\beta + l_s r + V\psi_L - l_s V \rho_{ref} \\
    F_i &= D_i \sin\big(C_i \arctan(B_i\alpha_i - E_i(B_i\alpha_i - \arctan B_i\alpha_i))\big), \\
    \alpha_f &= \delta_f - \beta - \frac{a r}{V}, \qquad \alpha_r = \delta_r - \beta + \frac{b r}{V}

(seed 001 eqs. 4-7; ``a = l_f``, ``b = l_r``, ``J = I_z``). Units are SI and
radians everywhere (seed 002 states its claims in deg and deg/s: multiply
by :data:`DEG`). Sign conventions: x forward, y left, yaw and beta positive
to the left (counter-clockwise seen from above); a positive slip angle gives
a force to the left. Seed 002 writes ``alpha_1 = beta + a r / v - delta_1``
and negative stiffnesses ``k_1, k_2``: the same model (README "Signs").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mjfault.linear import LinearModel, signals

from mjfault.errors import ConfigError
from mjfault.limits import MAX_ROAD_SAMPLES

DEG = 180.0 / math.pi  # degrees per radian
GRAVITY = 9.81  # MuJoCo's gravity [m/s^2] (seed 002 uses 9.8 for its normal loads)
PHYSICS_DT = 1e-3  # the MJCF timestep; the nominal plant's default step
MIN_SPEED = 1.0  # [m/s] floor of the longitudinal speed in the slip angles


# --- parameter sets ------------------------------------------------------------------------
@dataclass(frozen=True)
class Tire:
    """Axle magic formula (seed 001 eqs. 5-6) at adhesion mu = 1: F = D sin(C atan(B a - E (B a - atan B a)))."""

    B: float  # stiffness factor [1/rad]
    C: float  # shape factor [-]
    D: float  # peak axle force at mu = 1 [N]
    E: float  # curvature factor [-]

    @property
    def cornering_stiffness(self) -> float:
        """Slope at zero slip, B C D [N/rad] (axle)."""
        return self.B * self.C * self.D


@dataclass(frozen=True)
class Vehicle:
    """One parameter set (SI). ``a``/``b``: CG to front/rear axle; ``look_ahead`` l_s, ``wind_arm`` l_w.

    Roll (ours, both vehicles): 13 % of m and Iz unsprung, sprung CG
    ``cg_height`` above the roll axis at ``roll_axis_height``, roll spring
    for a 4 deg/g roll gradient, damper for zeta = 0.4 (README "Roll").
    """

    name: str
    mass: float  # m [kg]
    yaw_inertia: float  # J = Iz [kg m^2]
    a: float  # l_f [m]
    b: float  # l_r [m]
    speed: float  # default V [m/s]
    mu: float  # default road adhesion
    look_ahead: float  # l_s [m]
    wind_arm: float  # l_w [m], gust application point ahead of the CG
    front: Tire
    rear: Tire
    unsprung_fraction: float = 0.13
    roll_axis_height: float = 0.1  # [m]
    cg_height: float = 0.45  # sprung CG above the roll axis [m]
    roll_gradient: float = 4.0 / DEG  # [rad per g of lateral acceleration]
    roll_damping_ratio: float = 0.4
    sprung_roll_inertia_per_kg: float = 400.0 / 1305.0  # Ixx of the sprung mass / m_s [m^2]

    @property
    def wheelbase(self) -> float:
        return self.a + self.b

    @property
    def sprung_mass(self) -> float:
        return self.mass * (1.0 - self.unsprung_fraction)

    @property
    def sprung_roll_inertia(self) -> float:
        return self.sprung_mass * self.sprung_roll_inertia_per_kg

    @property
    def roll_stiffness(self) -> float:
        r"""k_phi with a steady roll of ``roll_gradient`` per g: m_s g h (1 + 1/phi_g) [N m/rad]."""
        msgh = self.sprung_mass * GRAVITY * self.cg_height
        return msgh * (1.0 + 1.0 / self.roll_gradient)

    @property
    def roll_damping(self) -> float:
        """c_phi = 2 zeta omega_n I_phi, I_phi about the roll axis [N m s/rad]."""
        ms, h = self.sprung_mass, self.cg_height
        inertia = self.sprung_roll_inertia + ms * h * h
        omega = math.sqrt((self.roll_stiffness - ms * GRAVITY * h) / inertia)
        return 2.0 * self.roll_damping_ratio * omega * inertia


# Seed 001's TS tyre, eqs. (9), (11)-(12), with the identified numbers of section II.A
# (per tyre). (12) is the generalised bell 1 / (1 + |(|alpha| - c_i) / a_i|^(2 b_i)); the
# extracted bracket [1 + |.|]^(2 b_i) gives a 9 kN peak on a 4.4 kN wheel load (README).
TS_A = (0.5077, 0.4748)
TS_B = (3.1893, 5.3907)
TS_C = (-0.4356, 0.5622)
TS_CYF = (60712.7, 4814.0)  # c_yf1, c_yf2 [N/rad] per tyre
TS_CYR = (60088.0, 3425.0)  # c_yr1, c_yr2 [N/rad] per tyre


def ts_membership(abs_alpha_f: float) -> tuple[float, float]:
    r"""h_1, h_2 of seed 001 eqs. (11)-(12): :math:`\xi_i = 1/(1 + |(|\alpha_f| - c_i)/a_i|^{2 b_i})`."""
    x = abs(abs_alpha_f)
    xi1 = 1.0 / (1.0 + abs((x - TS_C[0]) / TS_A[0]) ** (2.0 * TS_B[0]))
    xi2 = 1.0 / (1.0 + abs((x - TS_C[1]) / TS_A[1]) ** (2.0 * TS_B[1]))
    s = xi1 + xi2
    return xi1 / s, xi2 / s


def ts_tire_force(alpha: float, stiffness: tuple[float, float], abs_alpha_f: float) -> float:
    """Seed 001 eq. (9): F = h1 c1 alpha + h2 c2 alpha, per tyre, weights from |alpha_f|."""
    h1, h2 = ts_membership(abs_alpha_f)
    return (h1 * stiffness[0] + h2 * stiffness[1]) * alpha


def _seed002_tire(k: float, load: float) -> Tire:
    """Peak = the static axle load at mu = 1, C = 1.3, E = 0 (ours), B so that B C D = k."""
    C, D = 1.3, load
    return Tire(B=k / (C * D), C=C, D=D, E=0.0)


# Seed 002 (section 4 and the printed matrices of 4.1): k1, k2 recovered from B_bar row 1,
# B11 = -a k1 / Iz = 56.5705 and B12 = b k2 / Iz = -147.6875 (README "Seed 002").
SEED002_K1 = -84800.0  # front axle cornering stiffness, seed 002's sign [N/rad]
SEED002_K2 = -144000.0  # rear
SEED002_G = 9.8
_M2, _A2, _B2 = 1274.0, 1.016, 1.562

VEHICLES: dict[str, Vehicle] = {
    # Table I; tyres fitted to the TS curve (9) with slope h1(0) c1 + h2(0) c2 (README "Tyres").
    "seed001": Vehicle("seed001", mass=1500.0, yaw_inertia=2208.0, a=1.0065, b=1.4625, speed=20.0,
                       mu=1.0, look_ahead=5.0, wind_arm=0.4,
                       front=Tire(12.63, 1.411, 5804.0, -0.2), rear=Tire(11.39, 1.63, 5492.0, -0.02)),
    "seed002": Vehicle("seed002", mass=_M2, yaw_inertia=1523.0, a=_A2, b=_B2, speed=120.0 / 3.6,
                       mu=0.85, look_ahead=5.0, wind_arm=0.4,
                       front=_seed002_tire(-SEED002_K1, _M2 * SEED002_G * _B2 / (_A2 + _B2)),
                       rear=_seed002_tire(-SEED002_K2, _M2 * SEED002_G * _A2 / (_A2 + _B2))),
}
VEHICLE_NAMES = tuple(VEHICLES)
TIRE_SCALINGS = ("similarity", "peak")


def _vehicle(vehicle: str, where: str) -> Vehicle:
    if not isinstance(vehicle, str) or vehicle not in VEHICLES:
        raise ConfigError(f"{where}: vehicle = {vehicle!r}; allowed: {', '.join(map(repr, VEHICLES))}")
    return VEHICLES[vehicle]


def _positive(value, name: str, where: str, allow_none=True) -> float | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):  # "20" is no speed
        raise ConfigError(f"{where}: {name} = {value!r}; allowed: a finite number > 0")
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ConfigError(f"{where}: {name} = {value!r}; allowed: a finite number > 0")
    return v


def pacejka(alpha: float, B: float, C: float, D: float, E: float) -> float:
    """Seed 001 eqs. (5)-(6): D sin(C atan(B alpha - E (B alpha - atan(B alpha))))."""
    x = B * alpha
    return D * math.sin(C * math.atan(x - E * (x - math.atan(x))))


def tire_at_mu(tire: Tire, mu: float, scaling: str = "similarity") -> tuple[float, float, float, float]:
    r"""(B, C, D, E) on a road of adhesion ``mu``.

    ``"similarity"`` (default): :math:`D \to \mu D`, :math:`B \to B/\mu`: the
    peak force scales with mu, the cornering stiffness B C D does not (seed
    002 prints the same k_1, k_2 for mu = 0.85 and 0.5). ``"peak"``: only
    :math:`D \to \mu D`, the cornering stiffness becomes mu B C D.
    """
    if scaling == "similarity":
        return tire.B / mu, tire.C, tire.D * mu, tire.E
    return tire.B, tire.C, tire.D * mu, tire.E


# --- road --------------------------------------------------------------------------------------
def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class Road:
    r"""A centreline (x, y, heading, curvature) along arc length s, tabulated every ``ds``.

    Built from a graph y = f(x) (x increasing) with its first and second
    derivatives: heading :math:`\theta = \arctan f'`, curvature
    :math:`\kappa = f''/(1 + f'^2)^{3/2}` evaluated exactly at the nodes;
    between nodes the position is the cubic Hermite curve through the node
    positions and tangents (error O(ds^4)), heading and curvature are linear.
    Beyond the ends the road continues straight along the end heading.
    ``rho_ref`` of seed 001 is :meth:`curvature`.
    """

    def __init__(self, name: str, f, df, d2f, x0: float, x1: float, ds: float = 0.1):
        where = f"Road {name!r}"
        ds = _positive(ds, "ds", where, allow_none=False)
        if not x1 > x0:
            raise ConfigError(f"{where}: x1 = {x1!r} must be > x0 = {x0!r}")
        # the fine grid is 20 samples per ds: refuse a table that would not fit in memory
        n_est = (x1 - x0) / ds * 20.0
        if not n_est <= MAX_ROAD_SAMPLES:
            raise ConfigError(f"{where}: key 'ds' = {ds!r} over {x1 - x0:g} m needs {n_est:.3g} "
                              f"samples; allowed: at most {MAX_ROAD_SAMPLES:.0e} (ds >= "
                              f"{(x1 - x0) * 20.0 / MAX_ROAD_SAMPLES:.3g} m)")
        self.name = name
        # arc length of the graph on a fine grid (trapezoid of sqrt(1 + f'^2), dx = ds / 20)
        n_fine = int(math.ceil((x1 - x0) / (ds / 20.0))) + 1
        xf = np.linspace(x0, x1, n_fine)
        g = np.sqrt(1.0 + np.array([df(v) for v in xf]) ** 2)
        sf = np.concatenate([[0.0], np.cumsum(0.5 * (g[1:] + g[:-1]) * np.diff(xf))])
        n = int(sf[-1] // ds) + 1
        s = np.arange(n) * ds
        xs = np.interp(s, sf, xf)
        slope = np.array([df(v) for v in xs])
        curv2 = np.array([d2f(v) for v in xs])
        self.ds = ds
        self.s = s
        self.x = xs
        self.y = np.array([f(v) for v in xs])
        self.heading = np.arctan(slope)
        self.curvature = curv2 / (1.0 + slope * slope) ** 1.5
        self.length = float(s[-1])
        # plain lists for the scalar hot path
        self._x, self._y = self.x.tolist(), self.y.tolist()
        self._th, self._k = self.heading.tolist(), self.curvature.tolist()
        self._c = np.cos(self.heading).tolist()
        self._sn = np.sin(self.heading).tolist()
        self._n = n

    def __repr__(self) -> str:
        return f"Road({self.name!r}, length={self.length:.1f} m, ds={self.ds})"

    def at(self, s: float) -> tuple[float, float, float, float]:
        """(x, y, heading, curvature) at arc length s [m]."""
        n, ds = self._n, self.ds
        if s <= 0.0 or s >= self.length:
            i = 0 if s <= 0.0 else n - 1
            d = s - i * ds
            return (self._x[i] + d * self._c[i], self._y[i] + d * self._sn[i], self._th[i],
                    0.0 if d != 0.0 else self._k[i])
        i = int(s / ds)
        if i >= n - 1:
            i = n - 2
        t = s / ds - i
        t2, t3 = t * t, t * t * t
        h00, h10, h01, h11 = 2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t, -2 * t3 + 3 * t2, t3 - t2
        j = i + 1
        x = h00 * self._x[i] + h10 * ds * self._c[i] + h01 * self._x[j] + h11 * ds * self._c[j]
        y = h00 * self._y[i] + h10 * ds * self._sn[i] + h01 * self._y[j] + h11 * ds * self._sn[j]
        th = self._th[i] + t * (self._th[j] - self._th[i])
        k = self._k[i] + t * (self._k[j] - self._k[i])
        return x, y, th, k

    def curvature_at(self, s: float) -> float:
        """rho_ref(s) [1/m] (0 beyond the ends)."""
        if s <= 0.0 or s >= self.length:
            return 0.0
        i = int(s / self.ds)
        if i >= self._n - 1:
            i = self._n - 2
        t = s / self.ds - i
        return self._k[i] + t * (self._k[i + 1] - self._k[i])

    def project(self, px: float, py: float, s_guess: float | None = None) -> tuple[float, float]:
        """(s, e) of the point nearest to (px, py): arc length and signed offset (positive left).

        Newton on the orthogonality condition from ``s_guess`` (default: the
        nearest node, a vectorised search).
        """
        if s_guess is None:
            k = int(np.argmin((self.x - px) ** 2 + (self.y - py) ** 2))
            s = k * self.ds
        else:
            s = s_guess
        e = 0.0
        for _ in range(8):
            x, y, th, kap = self.at(s)
            c, sn = math.cos(th), math.sin(th)
            dx, dy = px - x, py - y
            along, e = dx * c + dy * sn, -dx * sn + dy * c
            den = 1.0 - kap * e
            step = along / (den if den > 0.1 else 0.1)
            s += step
            if abs(step) < 1e-10:
                break
        return s, e


def straight_road(length: float = 3000.0, ds: float = 0.5) -> Road:
    """The x axis from x = 0 (heading 0, curvature 0)."""
    return Road("straight", lambda x: 0.0, lambda x: 0.0, lambda x: 0.0, 0.0, length, ds)


def double_lane_change(offset: float = 3.5, start: float = 50.0, entry: float = 15.0,
                       change: float = 30.0, middle: float = 25.0, back: float = 25.0,
                       tail: float = 300.0, ds: float = 0.1, name: str = "double_lane_change") -> Road:
    r"""A double lane change: straight, lane change left by ``offset``, straight, back, straight.

    Defaults are the section lengths of ISO 3888-1 (section 1 ``entry`` 15 m,
    2 ``change`` 30 m, 3 ``middle`` 25 m, 4 ``back`` 25 m, then sections 5-6
    (30 m) and more straight in ``tail``), the 3.5 m lateral offset put on the
    centreline (the lane widths, which depend on the vehicle width, are not
    modelled), after ``start`` metres of straight run-in. Each transition of
    length L is a cycloid, continuous in curvature:

    .. math::

        y = h\left(\xi - \frac{\sin 2\pi\xi}{2\pi}\right),\quad \xi = \frac{x - x_0}{L},
        \qquad \max|y''| = \frac{2\pi h}{L^2}

    (seed 001 prints no path; at 20 m/s the ISO transition needs up to
    V^2 2 pi h / L^2 = 9.8 m/s^2: stretch ``change``/``back`` for a milder test).
    """
    where = f"double_lane_change({name!r})"
    h = float(offset)
    if not math.isfinite(h):
        raise ConfigError(f"{where}: offset = {offset!r}; allowed: a finite number [m]")
    for key, v in (("entry", entry), ("change", change), ("middle", middle), ("back", back)):
        _positive(v, key, where, allow_none=False)
    if not (float(start) >= 0.0 and float(tail) >= 0.0):
        raise ConfigError(f"{where}: start = {start!r}, tail = {tail!r}; allowed: >= 0 [m]")
    x1 = start + entry
    x2 = x1 + change
    x3 = x2 + middle
    x4 = x3 + back
    tp = 2.0 * math.pi

    def ramp(x, x0, L, sign):  # (y, y', y'') of one transition
        if x <= x0:
            return 0.0, 0.0, 0.0
        if x >= x0 + L:
            return sign * h, 0.0, 0.0
        xi = (x - x0) / L
        return (sign * h * (xi - math.sin(tp * xi) / tp), sign * h / L * (1.0 - math.cos(tp * xi)),
                sign * h / (L * L) * tp * math.sin(tp * xi))

    def f(x):
        return ramp(x, x1, change, 1.0)[0] + ramp(x, x3, back, -1.0)[0]

    def df(x):
        return ramp(x, x1, change, 1.0)[1] + ramp(x, x3, back, -1.0)[1]

    def d2f(x):
        return ramp(x, x1, change, 1.0)[2] + ramp(x, x3, back, -1.0)[2]

    return Road(name, f, df, d2f, 0.0, x4 + tail, ds)


ROADS = {"straight": straight_road, "double_lane_change": double_lane_change}


def make_road(road, where: str) -> Road:
    """A Road, one by name ('straight', 'double_lane_change' with ISO 3888-1 defaults), or a
    table ``{name = ..., <the builder's keyword options>}``, e.g.
    ``{name = "double_lane_change", change = 60.0, back = 60.0}`` (scenario ``plant_options.road``)."""
    import inspect

    if isinstance(road, Road):
        return road
    if isinstance(road, dict):
        options = dict(road)
        name = options.pop("name", None)
        if not isinstance(name, str) or name not in ROADS:
            raise ConfigError(f"{where}: road.name = {name!r}; allowed: {', '.join(map(repr, ROADS))}")
        builder = ROADS[name]
        allowed = [p for p in inspect.signature(builder).parameters if p != "name"]
        unknown = sorted(set(options) - set(allowed))
        if unknown:
            raise ConfigError(f"{where}: road.{unknown[0]} is not an option of road {name!r}; "
                              f"allowed: {', '.join(allowed)}")
        for key, value in options.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"{where}: road.{key} = {value!r}; allowed: a number [m]")
        return builder(**options)
    if not isinstance(road, str) or road not in ROADS:
        raise ConfigError(f"{where}: road = {road!r}; allowed: {', '.join(map(repr, ROADS))} or a Road "
                          "(or a table {name = ..., options})")
    return ROADS[road]()


def vision_outputs(road: Road, x: float, y: float, psi: float, look_ahead: float,
                   s_guess: float | None = None) -> tuple[float, float, float, float]:
    r"""(y_L, psi_L, s, e): seed 001's vision outputs (eqs. 2-3) for a CG at (x, y) heading psi.

    ``psi_L = psi - theta(s)`` with s the arc length of the CG's projection;
    ``y_L`` the signed distance (positive left) of the look-ahead point
    :math:`(x, y) + l_s(\cos\psi, \sin\psi)` from the centreline; ``e`` the
    CG's own offset. To first order :math:`y_L = e + l_s\psi_L`, and
    :math:`\dot\psi_L = r - V\rho_{ref}`, :math:`\dot y_L = V\beta + l_s r +
    V\psi_L - l_s V \rho_{ref}` (eqs. 2-3).
    """
    s, e = road.project(x, y, s_guess)
    psi_l = _wrap(psi - road.at(s)[2])
    _, y_l = road.project(x + look_ahead * math.cos(psi), y + look_ahead * math.sin(psi), s + look_ahead)
    return y_l, psi_l, s, e


# --- design models -----------------------------------------------------------------------------
LANE_STATE_NAMES = ("beta", "yaw_rate", "psi_L", "y_L")


@dataclass(frozen=True)
class LaneKeepingDesignModel:
    r"""Seed 001's TS lateral + vision model (13) at speed V, two rules i = 1, 2.

    .. math::

        \dot x = \sum_i h_i(|\alpha_f|)(A_i x + B_i \delta_f) + B_d [F_v, \rho_{ref}]^T,
        \quad y = C x + F f, \quad x = (\beta, r, \psi_L, y_L)

    with, per rule, per-tyre stiffnesses c_yfi, c_yri (factor 2: two tyres):

    .. math::

        A_i = \begin{bmatrix}
            -\frac{2(c_{yfi} + c_{yri})}{mV} & -1 + \frac{2(l_r c_{yri} - l_f c_{yfi})}{mV^2} & 0 & 0 \\
            \frac{2(l_r c_{yri} - l_f c_{yfi})}{J} & -\frac{2(l_f^2 c_{yfi} + l_r^2 c_{yri})}{J V} & 0 & 0 \\
            0 & 1 & 0 & 0 \\ V & l_s & V & 0 \end{bmatrix},\;
        B_i = \begin{bmatrix} \frac{2 c_{yfi}}{mV} \\ \frac{2 l_f c_{yfi}}{J} \\ 0 \\ 0\end{bmatrix},\;
        B_d = \begin{bmatrix} \frac{1}{mV} & 0 \\ \frac{l_w}{J} & 0 \\ 0 & -V \\ 0 & -l_s V \end{bmatrix}

    The extracted (13) prints ``A_i[1,1] = 2 (l_2^2 c_r - l_1^2 c_f) / J``
    (sign and 1/V lost: the yaw damping of (1), (7) is the entry above), and
    the state vector as ``(beta, psi', psi_L, psi_L)`` (the last is y_L). The
    printed L (8 x 4, ``[0 I]``) means all four states are measured: C = I.
    F: sensor faults (35) on psi_L and (36) on y_L. ``A``, ``B`` are the TS
    blend at zero slip, h(0) = (0.8392, 0.1608).
    """

    speed: float
    mass: float
    inertia: float
    lf: float
    lr: float
    look_ahead: float
    wind_arm: float
    c_yf: tuple[float, float]
    c_yr: tuple[float, float]
    A_rules: np.ndarray  # (2, 4, 4)
    B_rules: np.ndarray  # (2, 4, 1), input delta_f [rad]
    Bd: np.ndarray  # (4, 2), inputs F_v [N], rho_ref [1/m]
    C: np.ndarray  # (4, 4)
    F: np.ndarray  # (4, 2), faults (f_psi_L, f_y_L)
    A: np.ndarray  # (4, 4), blend at alpha_f = 0
    B: np.ndarray  # (4, 1)
    membership_a: tuple[float, float] = TS_A
    membership_b: tuple[float, float] = TS_B
    membership_c: tuple[float, float] = TS_C
    state_names: tuple[str, ...] = LANE_STATE_NAMES
    input_names: tuple[str, ...] = ("steer_front",)
    disturbance_names: tuple[str, ...] = ("gust_force", "road_curvature")
    output_names: tuple[str, ...] = LANE_STATE_NAMES
    fault_names: tuple[str, ...] = ("f_psi_L", "f_y_L")

    @staticmethod
    def membership(abs_alpha_f: float) -> tuple[float, float]:
        """h_1, h_2 of eqs. (11)-(12)."""
        return ts_membership(abs_alpha_f)

    @property
    def nx(self) -> int:
        return 4

    @property
    def linear(self) -> LinearModel:
        """(13) at zero slip (the TS blend ``A``, ``B``) as a named model."""
        units = {**UNITS, "f_psi_L": "rad", "f_y_L": "m"}
        return LinearModel(A=self.A, B=self.B, C=self.C, D=np.zeros((4, 1)),
                           states=signals(self.state_names, units), inputs=signals(self.input_names, units),
                           outputs=signals(self.output_names, units), F=self.F, G=self.Bd,
                           faults=signals(self.fault_names, units),
                           disturbances=signals(self.disturbance_names, units))


def design_model_lane_keeping(speed: float | None = None, vehicle: str = "seed001",
                              c_yf: tuple[float, float] | None = None,
                              c_yr: tuple[float, float] | None = None) -> LaneKeepingDesignModel:
    """Seed 001's model (13) at ``speed`` [m/s] (default Table I's 20 m/s) for ``vehicle``'s geometry.

    The tyre stiffnesses default to seed 001's identified c_yf, c_yr (they
    are the paper's; ``vehicle="seed002"`` only changes m, J, l_f, l_r);
    ``c_yf``, ``c_yr`` (two rule stiffnesses per tyre [N/rad], > 0) replace
    them, e.g. for a design-model mismatch study.
    """
    where = "design_model_lane_keeping"
    veh = _vehicle(vehicle, where)
    V = veh.speed if speed is None else _positive(speed, "speed", where, allow_none=False)
    stiff = []
    for key, value, default in (("c_yf", c_yf, TS_CYF), ("c_yr", c_yr, TS_CYR)):
        if value is None:
            stiff.append(default)
            continue
        if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:
            raise ConfigError(f"{where}: {key} = {value!r}; allowed: two finite numbers > 0 [N/rad]")
        stiff.append(tuple(_positive(v, key, where, allow_none=False) for v in value))
    cyf, cyr = stiff
    m, J, lf, lr, ls, lw = veh.mass, veh.yaw_inertia, veh.a, veh.b, veh.look_ahead, veh.wind_arm
    A_rules, B_rules = np.zeros((2, 4, 4)), np.zeros((2, 4, 1))
    for i in range(2):
        cf, cr = cyf[i], cyr[i]
        A_rules[i] = [
            [-2 * (cf + cr) / (m * V), -1 + 2 * (lr * cr - lf * cf) / (m * V * V), 0, 0],
            [2 * (lr * cr - lf * cf) / J, -2 * (lf * lf * cf + lr * lr * cr) / (J * V), 0, 0],
            [0, 1, 0, 0],
            [V, ls, V, 0],
        ]
        B_rules[i] = [[2 * cf / (m * V)], [2 * lf * cf / J], [0], [0]]
    Bd = np.array([[1 / (m * V), 0], [lw / J, 0], [0, -V], [0, -ls * V]])
    h1, h2 = ts_membership(0.0)
    F = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    return LaneKeepingDesignModel(V, m, J, lf, lr, ls, lw, cyf, cyr, A_rules, B_rules, Bd,
                                  np.eye(4), F, h1 * A_rules[0] + h2 * A_rules[1],
                                  h1 * B_rules[0] + h2 * B_rules[1])


@dataclass(frozen=True)
class FourWheelSteeringDesignModel:
    r"""Seed 002's (10)-(13) and the augmented system (14)-(15), x = (omega_r, beta) (the paper's order).

    .. math::

        \dot x = (A + \Delta A)x + (B + \Delta B)(u + f_a) + \tilde G d + \tilde\varphi(x)
        \quad (13), \qquad
        A = \begin{bmatrix} \frac{a^2k_1 + b^2k_2}{v_x I_z} & \frac{a k_1 - b k_2}{I_z} \\
                            \frac{a k_1 - b k_2}{m v_x^2} - 1 & \frac{k_1 + k_2}{m v_x}\end{bmatrix},\;
        B = \begin{bmatrix} -\frac{a k_1}{I_z} & \frac{b k_2}{I_z} \\
                            -\frac{k_1}{m v_x} & -\frac{k_2}{m v_x}\end{bmatrix},\;
        \Delta A = D_1 F E_1,\ \Delta B = D_2 F E_2,\ F = \sigma I

    with k_1, k_2 < 0 (seed 002's sign), D_1 = N A-without-the-(-1),
    D_2 = N B, E_1 = E_2 = I: F = sigma I is the tyre law (4), stiffness
    k_i (1 + sigma N). Augmented (15): x_bar = (x, f_a),
    A_bar = [[A, B], [0, 0]], B_bar = [B; 0], C_bar = [C, 0] (what our
    observers measure: yaw rate and side slip) and ``C_bar_paper`` = I_4 (the
    paper's simulation, which feeds the faults as measurements). Inputs
    (delta_1, delta_2) = (front, rear) [rad].

    Section 4's numbers: ``sigma`` = 0.25 (the value the paper simulates the
    true plant with; the design covers |sigma| <= 1), ``N`` = 0.25,
    ``phi`` = [0.1 sin x_2, 0.8 sin x_2] with its true Lipschitz constant
    ``lipschitz`` = sqrt(0.1^2 + 0.8^2) = 0.806 (the paper prints 0.3:
    ``lipschitz_printed``), d = ``disturbance_amplitude`` sin(``disturbance_frequency`` t)
    = 0.02 sin(0.5 t). ``G_tilde`` (2 x 1) is not printed: (pi/180) [1, 1]^T,
    d read in degree units on both rows, SI states (README "Seed 002").
    ``mu`` is recorded only: the printed matrices do not depend on it.
    """

    speed: float
    mass: float
    inertia: float
    a: float
    b: float
    k1: float
    k2: float
    N: float
    A: np.ndarray  # (2, 2)
    B: np.ndarray  # (2, 2)
    C: np.ndarray  # (2, 2)
    D1: np.ndarray
    D2: np.ndarray
    E1: np.ndarray
    E2: np.ndarray
    A_bar: np.ndarray  # (4, 4)
    B_bar: np.ndarray  # (4, 2)
    C_bar: np.ndarray  # (2, 4)
    C_bar_paper: np.ndarray  # (4, 4)
    D1_bar: np.ndarray  # (4, 2)
    D2_bar: np.ndarray  # (4, 2)
    E1_bar: np.ndarray  # (2, 4)
    G_tilde: np.ndarray  # (2, 1)
    mu: float = 0.85
    sigma: float = 0.25
    lipschitz: float = math.hypot(0.1, 0.8)
    lipschitz_printed: float = 0.3
    phi_gains: tuple[float, float] = (0.1, 0.8)
    disturbance_amplitude: float = 0.02
    disturbance_frequency: float = 0.5  # [rad/s]
    state_names: tuple[str, ...] = ("yaw_rate", "beta")
    input_names: tuple[str, ...] = ("steer_front", "steer_rear")
    output_names: tuple[str, ...] = ("yaw_rate", "side_slip")
    fault_names: tuple[str, ...] = ("f_af", "f_ar")

    @property
    def vx(self) -> float:
        """Longitudinal speed v_x [m/s] (= ``speed``)."""
        return self.speed

    @property
    def speed_kmh(self) -> float:
        return self.speed * 3.6

    @property
    def linear(self) -> LinearModel:
        """(13) at sigma = 0 as a named model: faults with the inputs (E = B), d through G~."""
        units = {**UNITS, "f_af": "rad", "f_ar": "rad"}
        return LinearModel(A=self.A, B=self.B, C=self.C, D=np.zeros((self.C.shape[0], 2)),
                           states=signals(self.state_names, units), inputs=signals(self.input_names, units),
                           outputs=signals(self.output_names, units), E=self.B, G=self.G_tilde,
                           faults=signals(self.fault_names, units), disturbances=signals(("d",), units))

    @property
    def G_bar(self) -> np.ndarray:
        """G = [G~; 0] of (15), (4, 1)."""
        return np.vstack([self.G_tilde, np.zeros((2, 1))])

    def true_AB(self, sigma: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """A + D1 F E1, B + D2 F E2 with F = sigma I (default: the model's sigma)."""
        s = self.sigma if sigma is None else float(sigma)
        return self.A + s * self.D1, self.B + s * self.D2

    def phi(self, x: np.ndarray) -> np.ndarray:
        """The Lipschitz nonlinearity of section 4, x in the paper's order (x_2 = beta)."""
        s = math.sin(float(x[1]))
        return np.array([self.phi_gains[0] * s, self.phi_gains[1] * s])

    def disturbance(self, t: float) -> float:
        """d(t) = 0.02 sin(0.5 t) of section 4 (paper units; G~ maps it to SI)."""
        return self.disturbance_amplitude * math.sin(self.disturbance_frequency * t)


SEED002_G_TILDE = (math.pi / 180.0, math.pi / 180.0)  # G~ of (13), d read in degree units


def design_model_4ws(speed: float | None = None, vehicle: str = "seed002", N: float = 0.25,
                     k1: float | None = None, k2: float | None = None, *, mu: float | None = None,
                     sigma: float = 0.25, lipschitz: float | None = None, G_tilde=None,
                     phi_gains=(0.1, 0.8), disturbance_amplitude: float = 0.02,
                     disturbance_frequency: float = 0.5) -> FourWheelSteeringDesignModel:
    """Seed 002's model at ``speed`` [m/s] (default 120 km/h); k1, k2 default to the recovered -84800, -144000 N/rad.

    At 120/3.6 m/s it reproduces the printed A_bar, B_bar of section 4.1 to
    the printed 4 decimals, at 80/3.6 m/s those of section 4.2 (tests).
    The paper's matrices do not depend on mu (recorded, default the
    vehicle's). ``sigma``: |sigma| <= 1 (eq. 11's ||F|| <= 1); ``lipschitz``
    default: the true constant of phi; ``G_tilde`` default
    :data:`SEED002_G_TILDE`.
    """
    where = "design_model_4ws"
    veh = _vehicle(vehicle, where)
    v = veh.speed if speed is None else _positive(speed, "speed", where, allow_none=False)
    mu = veh.mu if mu is None else _positive(mu, "mu", where, allow_none=False)
    if vehicle == "seed002":
        k1 = SEED002_K1 if k1 is None else float(k1)
        k2 = SEED002_K2 if k2 is None else float(k2)
    else:
        k1 = -veh.front.cornering_stiffness if k1 is None else float(k1)
        k2 = -veh.rear.cornering_stiffness if k2 is None else float(k2)
    N = _positive(N, "N", where, allow_none=False)
    if isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or not abs(sigma) <= 1.0:
        raise ConfigError(f"{where}: sigma = {sigma!r}; allowed: a number with |sigma| <= 1 (||F|| <= 1, eq. 11)")
    try:
        pg = tuple(float(g) for g in phi_gains)
    except (TypeError, ValueError):
        pg = ()
    if len(pg) != 2 or not all(math.isfinite(g) for g in pg):
        raise ConfigError(f"{where}: phi_gains = {phi_gains!r}; allowed: 2 finite numbers")
    lip = math.hypot(*pg) if lipschitz is None else _positive(lipschitz, "lipschitz", where, allow_none=False)
    try:
        Gt = np.array(SEED002_G_TILDE if G_tilde is None else G_tilde, dtype=float).reshape(-1, 1)
    except (TypeError, ValueError):
        Gt = np.zeros((0, 1))
    if Gt.shape != (2, 1) or not np.isfinite(Gt).all():
        raise ConfigError(f"{where}: G_tilde = {G_tilde!r}; allowed: 2 finite numbers")
    d_amp = float(disturbance_amplitude)
    d_om = float(disturbance_frequency)
    if not (math.isfinite(d_amp) and math.isfinite(d_om)):
        raise ConfigError(f"{where}: disturbance amplitude/frequency = {d_amp!r}/{d_om!r}; allowed: finite")
    m, Iz, a, b = veh.mass, veh.yaw_inertia, veh.a, veh.b

    def mats(q1, q2, minus_one):
        A = np.array([[(a * a * q1 + b * b * q2) / (v * Iz), (a * q1 - b * q2) / Iz],
                      [(a * q1 - b * q2) / (m * v * v) - minus_one, (q1 + q2) / (m * v)]])
        B = np.array([[-a * q1 / Iz, b * q2 / Iz], [-q1 / (m * v), -q2 / (m * v)]])
        return A, B

    A, B = mats(k1, k2, 1.0)
    D1, D2 = mats(N * k1, N * k2, 0.0)
    I2, Z2 = np.eye(2), np.zeros((2, 2))
    A_bar = np.block([[A, B], [Z2, Z2]])
    B_bar = np.vstack([B, Z2])
    return FourWheelSteeringDesignModel(
        v, m, Iz, a, b, k1, k2, N, A, B, I2.copy(), D1, D2, I2.copy(), I2.copy(), A_bar, B_bar,
        np.hstack([I2, Z2]), np.eye(4), np.vstack([D1, Z2]), np.vstack([D2, Z2]), np.hstack([I2, Z2]),
        Gt, mu=mu, sigma=float(sigma), lipschitz=lip, phi_gains=pg, disturbance_amplitude=d_amp,
        disturbance_frequency=d_om)


def linear_bicycle(vehicle: str = "seed001", speed: float | None = None, mu: float | None = None,
                   tire_scaling: str = "similarity"):
    r"""(A, B) of the linear bicycle in x = (beta, r), u = (delta_f, delta_r), axle stiffnesses from the tyres.

    .. math::

        A = \begin{bmatrix} -\frac{C_f + C_r}{mV} & \frac{b C_r - a C_f}{mV^2} - 1 \\
                            \frac{b C_r - a C_f}{J} & -\frac{a^2 C_f + b^2 C_r}{J V}\end{bmatrix},\quad
        B = \begin{bmatrix} \frac{C_f}{mV} & \frac{C_r}{mV} \\ \frac{a C_f}{J} & -\frac{b C_r}{J}\end{bmatrix}

    with :math:`C_i = B_i C_i D_i` at mu (:func:`tire_at_mu`).
    """
    where = "linear_bicycle"
    veh = _vehicle(vehicle, where)
    V = veh.speed if speed is None else _positive(speed, "speed", where, allow_none=False)
    mu = veh.mu if mu is None else _positive(mu, "mu", where, allow_none=False)
    if tire_scaling not in TIRE_SCALINGS:
        raise ConfigError(f"{where}: tire_scaling = {tire_scaling!r}; allowed: {', '.join(map(repr, TIRE_SCALINGS))}")
    Bf, Cf_, Df, _ = tire_at_mu(veh.front, mu, tire_scaling)
    Br, Cr_, Dr, _ = tire_at_mu(veh.rear, mu, tire_scaling)
    Cf, Cr = Bf * Cf_ * Df, Br * Cr_ * Dr
    m, J, a, b = veh.mass, veh.yaw_inertia, veh.a, veh.b
    A = np.array([[-(Cf + Cr) / (m * V), (b * Cr - a * Cf) / (m * V * V) - 1.0],
                  [(b * Cr - a * Cf) / J, -(a * a * Cf + b * b * Cr) / (J * V)]])
    B = np.array([[Cf / (m * V), Cr / (m * V)], [a * Cf / J, -b * Cr / J]])
    return A, B


# --- plants ------------------------------------------------------------------------------------
import mujoco  # noqa: E402

from mjfault.models import model_path  # noqa: E402

from .base import MujocoPlant, register_plant  # noqa: E402
from .nominal import NominalPlant  # noqa: E402

INPUT_NAMES = ("steer_front", "steer_rear")
# road_curvature: rho_ref at the CG's projection on the road [1/m], the path plan's (fault-free)
# curvature that seed 001's observer (20) takes as a known input
OUTPUT_NAMES = ("yaw_rate", "side_slip", "lateral_accel", "y_L", "psi_L", "lateral_deviation",
                "steer_front_angle", "steer_rear_angle", "speed", "x", "y", "yaw", "roll",
                "road_curvature")
DISTURBANCE_INPUTS = ("gust_force",)
UNITS = {"x": "m", "y": "m", "yaw": "rad", "roll": "rad", "vx": "m/s", "vy": "m/s", "yaw_rate": "rad/s",
         "roll_rate": "rad/s", "steer_front_angle": "rad", "steer_rear_angle": "rad", "steer_front": "rad",
         "steer_rear": "rad", "side_slip": "rad", "beta": "rad", "lateral_accel": "m/s^2", "y_L": "m",
         "psi_L": "rad", "lateral_deviation": "m", "speed": "m/s", "road_curvature": "1/m", "s": "m",
         "gust_force": "N", "d": "deg"}
ROAD_TARGET = "road"  # geom whose friction[0] is mu
ROLL_LOCK = 1e12  # armature [kg m^2] and stiffness [N m/rad] that freeze the roll joint (roll=False)


@register_plant("bicycle_car")
class BicycleCarMujoco(MujocoPlant):
    r"""The MJCF ``models/bicycle_car/bicycle_car.xml`` as the true plant.

    MuJoCo integrates the unsprung frame ``car`` (slide ``slide_x``, slide
    ``slide_y``, hinge ``yaw``) and the sprung ``chassis`` on hinge ``roll``
    (spring, damper, CG height: not in any observer's model). Once per physics
    step :meth:`custom_physics`

    1. rate-limits the steering servos: servo ctrl = act + clamp(cmd - act,
       +- w), w = R h / (1 - exp(-h/tau)) (~ R tau), so the filterexact servo
       runs the lag act' = (cmd - act)/tau, exact per step, but moves at most
       R h per step (tau = actuator dynprm[0], R = actuator user[0];
       commands clamped to the ctrlrange, angles to the actrange);
    2. computes the slip angles from the body-frame velocity (u, v),
       :math:`\alpha_f = \delta_f - \arctan\frac{v + a r}{u}`,
       :math:`\alpha_r = \delta_r - \arctan\frac{v - b r}{u}` (eq. 7 without the
       small-angle approximation), the axle forces of eqs. (5)-(6) at the
       road's adhesion mu (geom ``road`` friction[0], :func:`tire_at_mu`);
    3. applies at the CG (``xfrc_applied`` of ``car``, world frame) the tyre
       forces along each wheel's lateral axis with their yaw moments, the gust
       F_v (``userdata[0]``) at l_w ahead of the CG along the body y axis, and
       the speed hold along the body x axis,
       :math:`F_x = m(k_v(V - u) - v r)` net of the tyre drag
       :math:`-F_f\sin\delta_f - F_r\sin\delta_r` (so u' = k_v (V - u)).

    Options: ``vehicle`` ("seed001" | "seed002"), ``speed`` [m/s] (default the
    vehicle's), ``mu`` (default the vehicle's), ``road`` ("straight" |
    "double_lane_change" | a :class:`Road`), ``roll`` (False freezes the roll
    joint), ``tire_scaling`` ("similarity" | "peak", :func:`tire_at_mu`).
    Inputs: ``steer_front``, ``steer_rear`` [rad] servo commands. Outputs
    (:data:`OUTPUT_NAMES`, SI/rad): yaw rate r, side slip beta = atan2(v, u),
    lateral acceleration (body y, from qacc), y_L, psi_L (eqs. 2-3 from the
    road geometry), the CG's lateral deviation e, the road-wheel angles, u,
    x, y, yaw, roll. Parameter faults: ``("geom", "road", "friction")`` is mu;
    every other model field through the base class (tau: ``("actuator",
    "front_servo", "dynprm")``, rate limit ``("actuator", "front_servo",
    "user")``).
    """

    units = UNITS

    state_spec = (
        ("x", "qpos", "slide_x"),
        ("y", "qpos", "slide_y"),
        ("yaw", "qpos", "yaw"),
        ("roll", "qpos", "roll"),
        ("vx", "qvel", "slide_x"),
        ("vy", "qvel", "slide_y"),
        ("yaw_rate", "qvel", "yaw"),
        ("roll_rate", "qvel", "roll"),
        ("steer_front_angle", "act", "front_servo"),
        ("steer_rear_angle", "act", "rear_servo"),
    )
    input_names = INPUT_NAMES
    output_names = ()  # computed, set after __init__
    disturbance_inputs = DISTURBANCE_INPUTS

    def __init__(self, physics_dt: float | None = None, vehicle: str = "seed001", speed: float | None = None,
                 mu: float | None = None, road="straight", roll: bool = True,
                 tire_scaling: str = "similarity", xml_path=None):
        where = type(self).__name__
        self.vehicle = _vehicle(vehicle, where)
        self.speed = self.vehicle.speed if speed is None else _positive(speed, "speed", where)
        mu = self.vehicle.mu if mu is None else _positive(mu, "mu", where)
        if tire_scaling not in TIRE_SCALINGS:
            raise ConfigError(f"{where}: tire_scaling = {tire_scaling!r}; allowed: "
                              f"{', '.join(map(repr, TIRE_SCALINGS))}")
        if not isinstance(roll, bool):
            raise ConfigError(f"{where}: roll = {roll!r}; allowed: true (roll joint with suspension) "
                              "or false (roll frozen)")
        self.tire_scaling, self.roll = tire_scaling, roll
        self.road = make_road(road, where)
        self._s_hint: float | None = None
        self._v_ref = self.speed  # the speed hold's target [m/s] (set_speed); constant over an advance
        super().__init__(model_path("bicycle_car") if xml_path is None else xml_path, physics_dt)
        self.output_names = OUTPUT_NAMES
        m, d, obj = self.model, self.data, mujoco.mjtObj
        jnt = {n: self._id(obj.mjOBJ_JOINT, n, where) for n in ("slide_x", "slide_y", "yaw", "roll")}
        self._dx, self._dy, self._dpsi, self._droll = (int(m.jnt_dofadr[jnt[n]]) for n in
                                                       ("slide_x", "slide_y", "yaw", "roll"))
        self._qpsi, self._qroll = int(m.jnt_qposadr[jnt["yaw"]]), int(m.jnt_qposadr[jnt["roll"]])
        self._jroll = jnt["roll"]
        self._cmd_f = self._id(obj.mjOBJ_ACTUATOR, "steer_front", where)
        self._cmd_r = self._id(obj.mjOBJ_ACTUATOR, "steer_rear", where)
        self._srv_f = self._id(obj.mjOBJ_ACTUATOR, "front_servo", where)
        self._srv_r = self._id(obj.mjOBJ_ACTUATOR, "rear_servo", where)
        self._act_f, self._act_r = int(m.actuator_actadr[self._srv_f]), int(m.actuator_actadr[self._srv_r])
        self._body = self._id(obj.mjOBJ_BODY, "car", where)
        self._chassis = self._id(obj.mjOBJ_BODY, "chassis", where)
        self._geom_road = self._id(obj.mjOBJ_GEOM, ROAD_TARGET, where)
        self._site = {n: self._id(obj.mjOBJ_SITE, n, where) for n in
                      ("cg", "front_axle", "rear_axle", "wind_point", "look_ahead")}
        self._num = {n: self._id(obj.mjOBJ_NUMERIC, n, where) for n in ("tire_front", "tire_rear", "speed_hold")}
        if m.nuserdata < 1 or m.nuser_actuator < 1:
            raise ConfigError(f"{where}: {self.xml_path} needs <size nuserdata='1' nuser_actuator='1'/>")
        self._apply_vehicle()
        m.geom_friction[self._geom_road, 0] = mu
        if not roll:
            m.dof_armature[self._droll] = ROLL_LOCK
            m.jnt_stiffness[self._jroll] = ROLL_LOCK
            m.dof_damping[self._droll] = 2.0 * ROLL_LOCK  # critical: omega_n = 1 rad/s
        mujoco.mj_setConst(m, d)
        key = self._key_id
        m.key_qvel[key, self._dx] = self.speed
        self._xfrc = d.xfrc_applied[self._body]
        self._userdata = d.userdata
        self._ay = 0.0
        self._dist = {"gust_force": 0.0, "front_tire_force": 0.0, "rear_tire_force": 0.0,
                      "road_curvature": 0.0, "mu": 0.0}
        self._refresh()
        self.reset()

    # -- vehicle ---------------------------------------------------------------------------------
    def _apply_vehicle(self) -> None:
        """Write the parameter set into the compiled model (masses, inertias, axle sites, tyres, roll)."""
        v, m = self.vehicle, self.model
        mu_frac = v.unsprung_fraction
        ms, mu_ = v.sprung_mass, v.mass * mu_frac
        izu, izs = v.yaw_inertia * mu_frac, v.yaw_inertia * (1.0 - mu_frac)
        m.body_mass[self._body] = mu_
        m.body_inertia[self._body] = (izu * 150.0 / 287.04, izu * 150.0 / 287.04, izu)
        m.body_mass[self._chassis] = ms
        m.body_inertia[self._chassis] = (v.sprung_roll_inertia, izs, izs)
        m.body_pos[self._chassis] = (0.0, 0.0, v.roll_axis_height)
        m.body_ipos[self._chassis] = (0.0, 0.0, v.cg_height)
        m.jnt_stiffness[self._jroll] = v.roll_stiffness
        m.dof_damping[self._droll] = v.roll_damping
        m.site_pos[self._site["front_axle"]] = (v.a, 0.0, 0.0)
        m.site_pos[self._site["rear_axle"]] = (-v.b, 0.0, 0.0)
        m.site_pos[self._site["wind_point"]] = (v.wind_arm, 0.0, 0.0)
        m.site_pos[self._site["look_ahead"]] = (v.look_ahead, 0.0, 0.0)
        for name, tire in (("tire_front", v.front), ("tire_rear", v.rear)):
            adr = int(m.numeric_adr[self._num[name]])
            m.numeric_data[adr:adr + 4] = (tire.B, tire.C, tire.D, tire.E)

    def _refresh(self) -> None:
        """Cache the numbers custom_physics reads as Python floats; after every set_parameter."""
        m = self.model
        self._mass = float(m.body_mass[self._body] + m.body_mass[self._chassis])
        self._a = float(m.site_pos[self._site["front_axle"], 0])
        self._b = -float(m.site_pos[self._site["rear_axle"], 0])
        self._lw = float(m.site_pos[self._site["wind_point"], 0])
        self._ls = float(m.site_pos[self._site["look_ahead"], 0])
        mu = float(m.geom_friction[self._geom_road, 0])
        if not (math.isfinite(mu) and mu > 0.0):
            raise ConfigError(f"{type(self).__name__}: road adhesion mu = geom 'road' friction[0] = {mu}; "
                              "allowed: > 0")
        self._mu = mu
        tires = []
        for name in ("tire_front", "tire_rear"):
            adr = int(m.numeric_adr[self._num[name]])
            B, C, D, E = (float(x) for x in m.numeric_data[adr:adr + 4])
            tires.append(tire_at_mu(Tire(B, C, D, E), mu, self.tire_scaling))
        (self._Bf, self._Cf, self._Df, self._Ef), (self._Br, self._Cr, self._Dr, self._Er) = tires
        self._kv = float(m.numeric_data[int(m.numeric_adr[self._num["speed_hold"]])])
        self._servo = []
        for cmd, srv in ((self._cmd_f, self._srv_f), (self._cmd_r, self._srv_r)):
            tau = float(m.actuator_dynprm[srv, 0])
            rate = float(m.actuator_user[srv, 0])
            if not (tau > 0.0 and rate > 0.0):
                raise ConfigError(f"{type(self).__name__}: servo {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, srv)!r}"
                                  f": tau = {tau}, rate limit = {rate}; allowed: both > 0")
            lo, hi = (float(x) for x in m.actuator_ctrlrange[cmd])
            # filterexact moves act by (c - act)(1 - exp(-h/tau)) per step: a target offset of
            # R h / (1 - exp(-h/tau)) moves it by exactly R h (-> R tau for h << tau)
            h = float(m.opt.timestep)
            self._servo.append((lo, hi, rate * h / -math.expm1(-h / tau)))
        (self._lof, self._hif, self._stepf), (self._lor, self._hir, self._stepr) = self._servo

    @property
    def mu(self) -> float:
        return self._mu

    def cornering_stiffness(self) -> tuple[float, float]:
        """(front, rear) axle slope B C D at the current mu [N/rad]."""
        return self._Bf * self._Cf * self._Df, self._Br * self._Cr * self._Dr

    # -- interface -------------------------------------------------------------------------------
    def reset(self, x0=None) -> None:
        super().reset(x0)
        d = self.data
        d.xfrc_applied[:] = 0.0
        d.userdata[:] = 0.0
        self._v_ref = self.speed
        self._s_hint = None
        self._sensors_stale = True

    def set_gust(self, force: float) -> None:
        """Lateral wind-gust force F_v [N] (body y, positive left) at l_w ahead of the CG, from the next step."""
        f = float(force)
        if not math.isfinite(f):
            raise ConfigError(f"{type(self).__name__}.set_gust: force = {force!r}; allowed: a finite number [N]")
        self._userdata[0] = f
        self._sensors_stale = True

    def set_disturbance_inputs(self, values) -> None:
        """``disturbance_inputs`` order: (gust_force [N],)."""
        self.set_gust(values[0])

    def set_speed(self, speed: float) -> None:
        """The speed the speed hold keeps [m/s] (from the next step)."""
        self._v_ref = _positive(speed, "speed", f"{type(self).__name__}.set_speed", allow_none=False)

    def disturbances(self) -> dict[str, float]:
        """Gust F_v [N], current axle tyre forces [N], road curvature at the CG [1/m], mu."""
        Ff, Fr = self._tires()
        dist = self._dist
        dist["gust_force"] = self._userdata.item(0)
        dist["front_tire_force"] = Ff
        dist["rear_tire_force"] = Fr
        s = self._s_hint if self._s_hint is not None else self.road.project(
            self._qpos.item(0), self._qpos.item(1))[0]
        dist["road_curvature"] = self.road.curvature_at(s)
        dist["mu"] = self._mu
        return dist

    # -- physics ---------------------------------------------------------------------------------
    def _tires(self) -> tuple[float, float]:
        """Axle lateral forces (F_f, F_r) [N] at the current state, eqs. (5)-(7)."""
        qv, act = self._qvel, self._act
        psi = self._qpos.item(self._qpsi)
        c, s = math.cos(psi), math.sin(psi)
        vx, vy, r = qv.item(self._dx), qv.item(self._dy), qv.item(self._dpsi)
        u, v = c * vx + s * vy, -s * vx + c * vy
        us = u if u > MIN_SPEED else MIN_SPEED
        af = act.item(self._act_f) - math.atan((v + self._a * r) / us)
        ar = act.item(self._act_r) - math.atan((v - self._b * r) / us)
        B, E = self._Bf, self._Ef
        x = B * af
        Ff = self._Df * math.sin(self._Cf * math.atan(x - E * (x - math.atan(x))))
        B, E = self._Br, self._Er
        x = B * ar
        Fr = self._Dr * math.sin(self._Cr * math.atan(x - E * (x - math.atan(x))))
        return Ff, Fr

    def _apply_forces(self) -> None:
        """Tyre forces, gust and speed hold into xfrc_applied (world frame, at the CG)."""
        qv, act = self._qvel, self._act
        psi = self._qpos.item(self._qpsi)
        c, s = math.cos(psi), math.sin(psi)
        vx, vy, r = qv.item(self._dx), qv.item(self._dy), qv.item(self._dpsi)
        u, v = c * vx + s * vy, -s * vx + c * vy
        us = u if u > MIN_SPEED else MIN_SPEED
        df, dr = act.item(self._act_f), act.item(self._act_r)
        a, b = self._a, self._b
        x = self._Bf * (df - math.atan((v + a * r) / us))
        Ff = self._Df * math.sin(self._Cf * math.atan(x - self._Ef * (x - math.atan(x))))
        x = self._Br * (dr - math.atan((v - b * r) / us))
        Fr = self._Dr * math.sin(self._Cr * math.atan(x - self._Er * (x - math.atan(x))))
        fv = self._userdata.item(0)
        cf, cr = math.cos(df), math.cos(dr)
        fy = Ff * cf + Fr * cr + fv  # body y
        mz = a * Ff * cf - b * Fr * cr + self._lw * fv
        # speed hold: body x net force m (k_v (V - u) - v r); the tyre drag is part of it
        fx = self._mass * (self._kv * (self._v_ref - u) - v * r)
        f = self._xfrc
        f[0] = c * fx - s * fy
        f[1] = s * fx + c * fy
        f[5] = mz

    def custom_physics(self) -> None:
        """Rate-limited servo targets, then the forces of :meth:`_apply_forces` (once per physics step)."""
        ctrl, act = self._ctrl, self._act
        cmd = ctrl.item(self._cmd_f)
        cmd = self._lof if cmd < self._lof else (self._hif if cmd > self._hif else cmd)
        cur = act.item(self._act_f)
        e, lim = cmd - cur, self._stepf
        ctrl[self._srv_f] = cur + (lim if e > lim else (-lim if e < -lim else e))
        cmd = ctrl.item(self._cmd_r)
        cmd = self._lor if cmd < self._lor else (self._hir if cmd > self._hir else cmd)
        cur = act.item(self._act_r)
        e, lim = cmd - cur, self._stepr
        ctrl[self._srv_r] = cur + (lim if e > lim else (-lim if e < -lim else e))
        self._apply_forces()

    def _compute_outputs(self, out: np.ndarray) -> None:
        """Outputs from qpos/qvel/qacc (qacc consistent with the forces: call after mj_forward)."""
        qp, qv, qa, act = self._qpos, self._qvel, self._qacc, self._act
        psi = qp.item(self._qpsi)
        c, s = math.cos(psi), math.sin(psi)
        vx, vy = qv.item(self._dx), qv.item(self._dy)
        u, v = c * vx + s * vy, -s * vx + c * vy
        X, Y = qp.item(0), qp.item(1)
        y_l, psi_l, s_cg, e = vision_outputs(self.road, X, Y, psi, self._ls, self._s_hint)
        self._s_hint = s_cg
        out[0] = qv.item(self._dpsi)
        out[1] = math.atan2(v, u)
        out[2] = -s * qa.item(self._dx) + c * qa.item(self._dy)
        out[3] = y_l
        out[4] = psi_l
        out[5] = e
        out[6] = act.item(self._act_f)
        out[7] = act.item(self._act_r)
        out[8] = u
        out[9] = X
        out[10] = Y
        out[11] = psi
        out[12] = qp.item(self._qroll)
        out[13] = self.road.curvature_at(s_cg)

    def outputs(self, out: np.ndarray) -> None:
        if self._sensors_stale:
            self._apply_forces()  # forces of the current state (custom_physics rewrites them before a step)
            mujoco.mj_forward(self.model, self.data)
            self._sensors_stale = False
        self._compute_outputs(out)

    def _outputs_after_forward(self, yout: np.ndarray) -> None:
        if yout.shape[0] == len(self.output_names):
            self._compute_outputs(yout)

    def linearize(self, x0=None, u0=None, eps: float = 1e-6):
        """Base-class central differences; the road projection hint is kept out of it."""
        hint = self._s_hint
        try:
            self._s_hint = None
            return super().linearize(x0, u0, eps)
        finally:
            self._s_hint = hint

    def linearize_bicycle(self, eps: float = 1e-6):
        r"""(A, B) in the linear bicycle's x = (beta, r), u = (delta_f, delta_r) at the keyframe.

        From :meth:`linearize` (straight driving along x, psi = 0): with
        beta = v_y / V - psi, the rows and columns map as
        :math:`A_{\beta\beta} = A_{v_y v_y}`, :math:`A_{\beta r} = A_{v_y r}/V - 1`,
        :math:`A_{r\beta} = V A_{r v_y}`, :math:`A_{rr}`; the steering columns
        are the servo-angle columns (servo bypassed).
        """
        A = self.linearize(eps=eps).A
        n = {name: i for i, name in enumerate(self.state_names)}
        vy, r, f, rr = n["vy"], n["yaw_rate"], n["steer_front_angle"], n["steer_rear_angle"]
        V = self.speed
        Ab = np.array([[A[vy, vy], A[vy, r] / V - 1.0], [V * A[r, vy], A[r, r]]])
        Bb = np.array([[A[vy, f] / V, A[vy, rr] / V], [A[r, f], A[r, rr]]])
        return Ab, Bb

    # -- parameters ------------------------------------------------------------------------------
    def set_parameter(self, element: str, target: str | None, field: str, value) -> None:
        """Base class, then the cached numbers are refreshed; a rejected value leaves the model as it was."""
        before = super().get_parameter(element, target, field)
        super().set_parameter(element, target, field, value)
        try:
            self._refresh()
        except ConfigError:
            super().set_parameter(element, target, field, before)
            self._refresh()
            raise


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

    disturbance_inputs = DISTURBANCE_INPUTS

    def __init__(self, physics_dt: float | None = None, vehicle: str = "seed001", speed: float | None = None,
                 mu: float | None = None, road="straight", tire: str = "linear",
                 tire_scaling: str = "similarity", model: str = "bicycle", sigma: float | None = None):
        where = type(self).__name__
        veh = _vehicle(vehicle, where)
        if model not in NOMINAL_MODELS:
            raise ConfigError(f"{where}: model = {model!r}; allowed: {', '.join(map(repr, NOMINAL_MODELS))}")
        if model == "bicycle" and sigma is not None:
            raise ConfigError(f"{where}: sigma = {sigma!r} is an option of model = 'paper_4ws' only")
        if model == "paper_4ws" and tire != "linear":
            raise ConfigError(f"{where}: model = 'paper_4ws' has seed 002's linear tyres; allowed: "
                              f"tire = 'linear' (got {tire!r})")
        V = veh.speed if speed is None else _positive(speed, "speed", where)
        mu = veh.mu if mu is None else _positive(mu, "mu", where)
        if tire not in NOMINAL_TIRES:
            raise ConfigError(f"{where}: tire = {tire!r}; allowed: {', '.join(map(repr, NOMINAL_TIRES))}")
        if tire == "ts" and vehicle != "seed001":
            raise ConfigError(f"{where}: tire = 'ts' is seed 001's identified tyre; allowed with "
                              f"vehicle = 'seed001' only (got {vehicle!r})")
        if tire_scaling not in TIRE_SCALINGS:
            raise ConfigError(f"{where}: tire_scaling = {tire_scaling!r}; allowed: "
                              f"{', '.join(map(repr, TIRE_SCALINGS))}")
        self.vehicle, self.speed, self.tire, self.tire_scaling = veh, V, tire, tire_scaling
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
            e[i] = eps
            self._out(list(x + e), list(u), yp)
            self._out(list(x - e), list(u), ym)
            C[:, i] = (yp - ym) / (2 * eps)
        for j in range(2):
            e = np.zeros(2)
            e[j] = eps
            self._out(list(x), list(u + e), yp)
            self._out(list(x), list(u - e), ym)
            D[:, j] = (yp - ym) / (2 * eps)
        return self.linear_model(A, B, C, D)
