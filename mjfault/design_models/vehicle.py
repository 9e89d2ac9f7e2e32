"""The car both papers design for: the two parameter sets (seeds 001 and 002), the tyres (magic
formula, the TS rule stiffnesses), the linear bicycle both papers linearise to, and the names
and units of the car's signals. The true plants (:mod:`mjfault.plants.bicycle_car`) are built
on these numbers; the observers' design models (:mod:`.lane_keeping`, :mod:`.car_4ws`) too."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mjfault.errors import ConfigError

__all__ = [
    'DEG', 'GRAVITY', 'INPUT_NAMES', 'OUTPUT_NAMES',
    'DISTURBANCE_INPUTS', 'UNITS', 'Tire', 'Vehicle', 'TS_A', 'TS_B', 'TS_C',
    'TS_CYF', 'TS_CYR', 'ts_membership', 'ts_tire_force', 'SEED002_K1', 'SEED002_K2',
    'SEED002_G', 'VEHICLES', 'VEHICLE_NAMES', 'TIRE_SCALINGS', 'vehicle_by_name',
    'positive_or_none', 'pacejka', 'tire_at_mu', 'linear_bicycle'
]

DEG = 180.0 / math.pi  # degrees per radian
GRAVITY = 9.81  # MuJoCo's gravity [m/s^2] (seed 002 uses 9.8 for its normal loads)

# --- the car's signals -------------------------------------------------------------------------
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
         "gust_force": "N", "d": "deg", "front_tire_force": "N", "rear_tire_force": "N", "mu": "1"}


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


def vehicle_by_name(vehicle: str, where: str) -> Vehicle:
    if not isinstance(vehicle, str) or vehicle not in VEHICLES:
        raise ConfigError(f"{where}: vehicle = {vehicle!r}; allowed: {', '.join(map(repr, VEHICLES))}")
    return VEHICLES[vehicle]


def positive_or_none(value, name: str, where: str, allow_none=True) -> float | None:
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
    veh = vehicle_by_name(vehicle, where)
    V = veh.speed if speed is None else positive_or_none(speed, "speed", where, allow_none=False)
    mu = veh.mu if mu is None else positive_or_none(mu, "mu", where, allow_none=False)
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
