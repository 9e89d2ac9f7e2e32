r"""Seed 003's design model: what its observers and its sliding-mode controller know of the UAV.

Seed 003 (Zhang, Zhu, Yi, Electronics 2021, 10, 1487), section 5: Table 1 (signs recovered,
``models/uav_longitudinal/README.md`` "Signs"), the nonlinear longitudinal model (25) (its trim
and analytic linearisation) and the linear model (26) with the printed A, B1, B2, C and the
exosystem matrices W, V of Models 1 and 2, the signs the extraction lost recovered from the
physics (:func:`design_model`). The true plants (:mod:`mjfault.plants.uav_longitudinal`) are
built on these numbers.

Units: radians inside (25); the **paper's units** (V m/s, alpha deg, q deg/s, theta deg, T N,
delta_e deg) in (26) and in what the plants expose.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from mjfault.design_models.base import NamedStates
from mjfault.errors import ConfigError
from mjfault.linear import LinearModel, signals

# --- Table 1 (signs recovered, README "Signs") ---------------------------------------------
GRAVITY = 9.81  # [m/s^2]
RHO = 1.205  # air density [kg/m^3]
MASS = 28.0  # [kg]
WING_AREA = 1.8  # S [m^2]
CHORD = 0.58  # mean aerodynamic chord c_bar [m]
IYY = 10.9  # pitch moment of inertia [kg m^2]
# Force coefficients along the wind axes: X forward (negative = drag), Z down (negative = lift).
CX1 = -2.12e-2
CXA = -2.66e-2  # [1/rad]
CXA2 = -1.55  # [1/rad^2]
CZ1 = -1.29e-2
CZA = -3.25  # [1/rad]
CM1 = 2.08e-2
CME = -5.45e-1  # [1/rad], trailing edge down positive -> nose-down moment
CMA = -9.03e-2  # [1/rad], statically stable
CMQ = -9.83  # per unit q_tilde = c q / (2V)
TABLE1_MAGNITUDES = {"CX1": 2.12e-2, "CXA": 2.66e-2, "CXA2": 1.55, "CZ1": 1.29e-2, "CZA": 3.25,
                     "CM1": 2.08e-2, "CME": 5.45e-1, "CMA": 9.03e-2, "CMQ": 9.83}
# Not in the paper (our choices, README):
ELEVATOR_LIMIT_DEG = 25.0
THRUST_MAX = 1000.0  # [N]

TRIM_AIRSPEED = 100.0  # V0 of section 5 [m/s]; level flight (gamma = 0)
DEG = 180.0 / math.pi

STATE_NAMES = ("airspeed", "alpha", "pitch_rate", "pitch")  # paper's x = (V, alpha, q, theta)
OUTPUT_NAMES = STATE_NAMES
INPUT_NAMES = ("thrust", "elevator")  # T [N], delta_e [deg]
DISTURBANCE_INPUT = "d"  # nominal plant: d of (26), column B2 (a scenario's [[disturbances]])
# the outputs, the elevator and d in the paper's units (26)
UNITS = {"airspeed": "m/s", "alpha": "deg", "pitch_rate": "deg/s", "pitch": "deg", "thrust": "N",
         "elevator": "deg", "d": "1"}

# --- section 5, printed magnitudes (every minus sign lost in the extraction) -----------------
PAPER_A_ABS = np.array([
    [0.0088, 0.0105, 0.0, 0.0409],
    [0.0915, 0.4917, 1.0, 0.0],
    [0.0294, 2.5464, 0.8966, 0.0],
    [0.0, 0.0, 1.0, 0.0],
])
PAPER_B1_ABS = np.array([[0.0], [0.1011], [7.7307], [0.0]])
PAPER_B2_ABS = np.array([[0.1], [0.0], [3.0], [0.1]])
PAPER_C = np.array([[1.0, 0.0, 0.0, 0.0]])  # printed "C = [1 0 0 0]^T"
# Recovered signs (README "Signs"): from the analytic/MJCF linearisation where it is
# nonzero; M_V (row 3, col 1) is 0 at trim (Cm = 0, q = 0) and B2 is a disturbance
# distribution with no physics behind it: printed (positive) signs kept.
PAPER_A_SIGN = np.array([
    [-1.0, -1.0, 0.0, -1.0],
    [-1.0, -1.0, 1.0, 0.0],
    [1.0, -1.0, -1.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
])
PAPER_B1_SIGN = np.array([[0.0], [-1.0], [-1.0], [0.0]])
PAPER_A = PAPER_A_ABS * PAPER_A_SIGN
PAPER_B1 = PAPER_B1_ABS * PAPER_B1_SIGN
PAPER_B2 = PAPER_B2_ABS.copy()
# Exosystem (4)/(9) w' = W w, d = V w. W printed [0 4; 4 0.3] ("attenuated harmonic",
# Fig. 3): skew-symmetric with damping -> [0 4; -4 -0.3]; Model 2 [0 5; -5 0].
PAPER_W = {1: np.array([[0.0, 4.0], [-4.0, -0.3]]), 2: np.array([[0.0, 5.0], [-5.0, 0.0]])}
PAPER_V = {1: np.array([[0.5, 0.1]]), 2: np.array([[1.0, 0.0]])}
# Section 5's design parameters per model (lambda0 is not printed: 1), and ours
# (mjfault/synthesis/uav_composite.py, mjfault/control/uav_smc.py): ``decay``, the observers'
# decay rate added to LMIs (11) and (15); ``sliding_decay``, the sliding motion's in (20);
# ``h`` of (23) in the scale-free sigma units. The printed h (1 and 1e-6) belongs to the
# paper's P3 scale (~1e-6) and is kept as ``h_printed``: applied to sigma it would leave
# Model 2's adaptation inert (theta_d = 1e-7 after 30 s).
SECTION5_PARAMETERS = {
    1: {"lambda0": 1.0, "lambda1": 1.0, "lambda2": 1.0, "gamma": 1.0, "eta": 0.1, "h_printed": 1.0,
        "h": 1.0, "decay": 4.0, "sliding_decay": 0.05},
    2: {"lambda0": 1.0, "lambda1": 0.5, "lambda2": 0.5, "gamma": 1.0, "eta": 0.5, "h_printed": 1e-6,
        "h": 1.0, "decay": 4.0, "sliding_decay": 0.05},
}


def model_parameters(model: int) -> dict[str, float]:
    """Section 5's lambda, gamma, eta, h of Model 1 or 2 (and our decay rate)."""
    if model not in SECTION5_PARAMETERS:
        raise ConfigError(f"model = {model!r}; allowed: 1, 2 (seed 003 section 5, Model 1/2)")
    return dict(SECTION5_PARAMETERS[model])


@dataclass(frozen=True)
class DesignModel(NamedStates):
    r"""Eq. (26) of seed 003 with the recovered signs, states and inputs in the paper's units.

    .. math::

        \dot x = A x + B_1 (u + F) + B_2 d, \quad y = C x, \quad
        \dot w = W w, \quad d = V w

    x = (V [m/s], alpha [deg], q [deg/s], theta [deg]) as deviations from
    the trim, u = delta_e [deg] (the paper's one input). ``A_abs`` etc. are
    the printed magnitudes.
    """

    model: int
    A: np.ndarray  # (4, 4)
    B1: np.ndarray  # (4, 1)
    B2: np.ndarray  # (4, 1)
    C: np.ndarray  # (1, 4)
    W: np.ndarray  # (2, 2)
    V: np.ndarray  # (1, 2)
    A_abs: np.ndarray
    B1_abs: np.ndarray
    B2_abs: np.ndarray
    state_names: tuple[str, ...] = STATE_NAMES

    @property
    def linear(self) -> LinearModel:
        """(26) as a named model: the fault F enters with the elevator (E = B1), d through B2."""
        units = {**UNITS, "F": "deg"}
        ny = self.C.shape[0]
        return LinearModel(A=self.A, B=self.B1, C=self.C, D=np.zeros((ny, 1)),
                           states=signals(self.state_names, units), inputs=signals(("elevator",), units),
                           outputs=signals(self.state_names[:ny], units), E=self.B1, G=self.B2,
                           faults=signals(("F",), units), disturbances=signals((DISTURBANCE_INPUT,), units))


def design_model(model: int = 1) -> DesignModel:
    """The paper's (26) with the recovered signs; ``model`` 1 or 2 selects W, V of section 5."""
    if model not in (1, 2):
        raise ConfigError(f"design_model: model = {model!r}; allowed: 1, 2 (section 5, Model 1/2)")
    return DesignModel(model, PAPER_A.copy(), PAPER_B1.copy(), PAPER_B2.copy(), PAPER_C.copy(),
                       PAPER_W[model].copy(), PAPER_V[model].copy(), PAPER_A_ABS.copy(),
                       PAPER_B1_ABS.copy(), PAPER_B2_ABS.copy())


DESIGN_VARIANTS = ("auto", "paper")


def identified(kind: str, params: dict, A: np.ndarray, B: np.ndarray) -> "DesignModel":
    """(26) with A and B1 identified ((thrust, elevator) columns of B in the paper's units)."""
    if kind != "seed003" or set(params) - {"model"}:
        raise ConfigError(f"uav_longitudinal: identified design model {kind!r} {params}; allowed: "
                          "'seed003' with model = 1 | 2")
    paper = design_model(params.get("model", 1))
    return dataclasses.replace(paper, A=np.array(A, dtype=float), B1=np.array(B, dtype=float)[:, 1:2])


def design_variant(value, plant_kind: str, where: str) -> str:
    """An observer's ``design`` key: the printed (26) with the recovered signs on both plants."""
    if value not in DESIGN_VARIANTS:
        raise ConfigError(f"{where}: key 'design' = {value!r}; allowed: {', '.join(DESIGN_VARIANTS)}")
    return "paper"


# --- eq. (25): the nonlinear airframe, trim, analytic linearisation --------------------------
def aero_coefficients(alpha: float, elevator: float, q_tilde: float) -> tuple[float, float, float]:
    """(C_X, C_Z, C_M) of eq. (25); alpha, elevator [rad]."""
    cx = CX1 + CXA * alpha + CXA2 * alpha * alpha
    cz = CZ1 + CZA * alpha
    cm = CM1 + CME * elevator + CMA * alpha + CMQ * q_tilde
    return cx, cz, cm


@dataclass(frozen=True)
class Trim:
    """Steady level flight: SI/radian values and the paper-unit vectors."""

    airspeed: float  # [m/s]
    alpha: float  # [rad]
    theta: float  # [rad]
    thrust: float  # [N]
    elevator: float  # [rad]

    @property
    def x_paper(self) -> np.ndarray:
        return np.array([self.airspeed, self.alpha * DEG, 0.0, self.theta * DEG])

    @property
    def u_paper(self) -> np.ndarray:
        return np.array([self.thrust, self.elevator * DEG])


def trim(airspeed: float = TRIM_AIRSPEED, gamma: float = 0.0) -> Trim:
    """Solve (25) for alpha, T, delta_e with V' = alpha' = q' = 0, q = 0 (Newton on alpha)."""
    Q = 0.5 * RHO * airspeed * airspeed * WING_AREA
    w = MASS * GRAVITY

    def residual(a):
        T = (w * math.sin(gamma) - Q * (CX1 + CXA * a + CXA2 * a * a)) / math.cos(a)
        return Q * (CZ1 + CZA * a) - T * math.sin(a) + w * math.cos(gamma), T

    a = 0.0
    for _ in range(50):
        r, _ = residual(a)
        dr = (residual(a + 1e-7)[0] - residual(a - 1e-7)[0]) / 2e-7
        step = r / dr
        a -= step
        if abs(step) < 1e-15:
            break
    T = residual(a)[1]
    de = -(CM1 + CMA * a) / CME
    return Trim(airspeed, a, a + gamma, T, de)


def analytic_linearization(tr: Trim | None = None, paper_units: bool = True):
    r"""Closed-form Jacobians (A, B) of eq. (25) at ``tr`` (default: :func:`trim`).

    B columns: (T, delta_e). With ``paper_units`` states/inputs in deg where
    the paper uses deg: :math:`A_p = D A D^{-1}`, :math:`B_p = D B D_u^{-1}`.
    """
    tr = trim() if tr is None else tr
    V, a, q, th, T, de = tr.airspeed, tr.alpha, 0.0, tr.theta, tr.thrust, tr.elevator
    m, S, c, g0 = MASS, WING_AREA, CHORD, GRAVITY
    Q = 0.5 * RHO * V * V * S
    cx, cz, cm = aero_coefficients(a, de, c * q / (2 * V))
    g = th - a
    A = np.zeros((4, 4))
    B = np.zeros((4, 2))
    A[0] = [RHO * V * S * cx / m, (Q * (CXA + 2 * CXA2 * a) - T * math.sin(a)) / m + g0 * math.cos(g),
            0.0, -g0 * math.cos(g)]
    A[1] = [RHO * S * cz / (2 * m) + T * math.sin(a) / (m * V * V) - g0 * math.cos(g) / (V * V),
            (Q * CZA - T * math.cos(a)) / (m * V) + g0 * math.sin(g) / V, 1.0, -g0 * math.sin(g) / V]
    A[2] = [RHO * V * S * c * cm / IYY - Q * c * CMQ * c * q / (2 * V * V) / IYY,
            Q * c * CMA / IYY, Q * c * CMQ * c / (2 * V) / IYY, 0.0]
    A[3] = [0.0, 0.0, 1.0, 0.0]
    B[0, 0] = math.cos(a) / m
    B[1, 0] = -math.sin(a) / (m * V)
    B[2, 1] = Q * c * CME / IYY
    if paper_units:
        D = np.diag([1.0, DEG, DEG, DEG])
        Du = np.diag([1.0, DEG])
        A = D @ A @ np.linalg.inv(D)
        B = D @ B @ np.linalg.inv(Du)
    return A, B
