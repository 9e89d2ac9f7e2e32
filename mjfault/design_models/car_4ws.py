r"""Seed 002's design model: the two-input (front, rear steering) 4WS model (10)-(11), augmented
(15), what its H-infinity observer (18) knows."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from mjfault.errors import ConfigError
from mjfault.linear import LinearModel, signals

from .vehicle import SEED002_K1, SEED002_K2, UNITS, positive_or_none, vehicle_by_name

__all__ = ['FourWheelSteeringDesignModel', 'SEED002_G_TILDE', 'design_model_4ws', 'identified_4ws']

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
    veh = vehicle_by_name(vehicle, where)
    v = veh.speed if speed is None else positive_or_none(speed, "speed", where, allow_none=False)
    mu = veh.mu if mu is None else positive_or_none(mu, "mu", where, allow_none=False)
    if vehicle == "seed002":
        k1 = SEED002_K1 if k1 is None else float(k1)
        k2 = SEED002_K2 if k2 is None else float(k2)
    else:
        k1 = -veh.front.cornering_stiffness if k1 is None else float(k1)
        k2 = -veh.rear.cornering_stiffness if k2 is None else float(k2)
    N = positive_or_none(N, "N", where, allow_none=False)
    if isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or not abs(sigma) <= 1.0:
        raise ConfigError(f"{where}: sigma = {sigma!r}; allowed: a number with |sigma| <= 1 (||F|| <= 1, eq. 11)")
    try:
        pg = tuple(float(g) for g in phi_gains)
    except (TypeError, ValueError):
        pg = ()
    if len(pg) != 2 or not all(math.isfinite(g) for g in pg):
        raise ConfigError(f"{where}: phi_gains = {phi_gains!r}; allowed: 2 finite numbers")
    lip = math.hypot(*pg) if lipschitz is None else positive_or_none(lipschitz, "lipschitz", where, allow_none=False)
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


def identified_4ws(kind: str, params: dict, A_beta_r: np.ndarray, B_beta_r: np.ndarray
                   ) -> FourWheelSteeringDesignModel:
    """Seed 002's model (``kind`` "seed002_4ws", keys speed_kmh and mu as the observer's) with A
    and B from a plant's own linearization in (beta, r) order; the uncertainty structure D1, D2,
    G~ and phi stay the paper's (they bound what the model leaves out, not what it is). The
    observer adds phi(x) to A x, so A is the linearization less phi's Jacobian at 0: A x +
    phi(x) then agrees with the plant to first order."""
    if kind != "seed002_4ws" or set(params) - {"speed_kmh", "mu"}:
        raise ConfigError(f"bicycle_car: identified design model {kind!r} {params}; allowed: "
                          "'seed002_4ws' with speed_kmh, mu")
    paper = design_model_4ws(params.get("speed_kmh", 120.0) / 3.6, mu=params.get("mu"))
    swap = [1, 0]  # (beta, r) -> the paper's (omega_r, beta)
    g1, g2 = paper.phi_gains  # phi = (g1 sin x2, g2 sin x2), x2 = beta
    A = np.asarray(A_beta_r, dtype=float)[np.ix_(swap, swap)] - np.array([[0.0, g1], [0.0, g2]])
    B = np.asarray(B_beta_r, dtype=float)[swap]
    Z2 = np.zeros((2, 2))
    return dataclasses.replace(paper, A=A, B=B, A_bar=np.block([[A, B], [Z2, Z2]]), B_bar=np.vstack([B, Z2]))
