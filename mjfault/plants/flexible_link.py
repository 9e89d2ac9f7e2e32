"""Single-link flexible-joint robot (seed 004_429384d5be43a514.txt, section 4).

This module holds three things for one plant, as every plant module does:

* the physical parameters, derived in ``models/flexible_link/README.md``;
* the paper's **design model** (eq. 28-29), which is all the observers know;
* the MuJoCo plant and the **nominal plant** (the design model as an ODE).

State order everywhere: ``theta_m, omega_m, theta_l, omega_l`` (paper's x1..x4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# --- physical parameters (seed 004, section 4; see models/flexible_link/README.md) ---
J_M = 0.0037  # motor rotor inertia [kg m^2]
J_L = 0.093  # link inertia about the joint axis [kg m^2]
K_SPRING = 0.18  # joint stiffness [N m / rad]
LINK_MASS = 0.21  # [kg]
GRAVITY = 9.81  # [m / s^2]
K_TAU = 0.08  # amplifier gain [N m / V]
S_M = 0.0083  # motor viscous friction [N m s / rad] (the paper prints "N m / V")
# Not printed in the paper: b follows from the printed B2 entry mgb/Jl = 3.3227
# with the printed m, g, Jl (3.3227 * 0.093 / (0.21 * 9.81) = 0.14999 m);
# S_l (unknown to the observer) is our choice.
LINK_COM = 0.15  # distance joint axis -> link centre of mass [m]
S_L = 0.02  # link viscous friction [N m s / rad]

STATE_NAMES = ("theta_m", "omega_m", "theta_l", "omega_l")
OUTPUT_NAMES = ("theta_m", "omega_m", "omega_l")  # C of eq. (29)

# Actuator-fault distribution printed in section 4 (e1..e4). The printed
# transformed matrices A1, A3, A4 correspond to (1.2, 0.5, 1.1, 0.2) instead;
# see README and tests/test_flexible_link_design.py.
PAPER_E = np.array([1.2, 0.4, 0.8, 0.2])
PAPER_E_IMPLIED_BY_A4 = np.array([1.2, 0.5, 1.1, 0.2])
PAPER_D = np.array([0.0, 0.1, 0.2])  # sensor-fault distribution of eq. (29)
# On the MuJoCo plant the actuator fault is a real motor input, so it enters
# omega_m only; the observer's transformation (3)-(4) then needs omega_m to be
# measured without sensor fault, so the sensor fault moves to theta_m.
MOTOR_D = np.array([0.1, 0.0, 0.2])


@dataclass(frozen=True)
class DesignModel:
    """Eq. (1) of seed 004: x' = A x + B phi(x, u) + E fa + Gamma xi, y = C x + D fs.

    ``phi(x, u) = [u, sin(x3)]`` (the u column of B is the amplifier, the
    second the gravity torque). ``lipschitz`` bounds phi's Lipschitz constant
    in x (eq. 2). ``fault_units`` says what fa is measured in.
    """

    variant: str
    A: np.ndarray
    B: np.ndarray
    E: np.ndarray  # (n, 1)
    Gamma: np.ndarray  # (n, 1)
    C: np.ndarray
    D: np.ndarray  # (p, 1)
    lipschitz: float
    fault_units: str
    state_names: tuple[str, ...] = STATE_NAMES
    output_names: tuple[str, ...] = OUTPUT_NAMES

    @staticmethod
    def phi(x: np.ndarray, u: float) -> np.ndarray:
        return np.array([u, np.sin(x[2])])

    @property
    def nx(self) -> int:
        return self.A.shape[0]


def design_model(variant: str = "paper") -> DesignModel:
    """The paper's model (28)-(29).

    ``variant="paper"``: the printed fault distributions E and D (fa enters
    every state derivative; dimensionless, as in the paper).
    ``variant="motor"``: a physical actuator fault, fa in volts added to the
    amplifier input, so E is the amplifier column of B; D moves to theta_m.
    """
    A = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-K_SPRING / J_M, -S_M / J_M, K_SPRING / J_M, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [K_SPRING / J_L, 0.0, -K_SPRING / J_L, 0.0],
        ]
    )
    B = np.array(
        [
            [0.0, 0.0],
            [K_TAU / J_M, 0.0],
            [0.0, 0.0],
            [0.0, -LINK_MASS * GRAVITY * LINK_COM / J_L],
        ]
    )
    Gamma = np.array([[0.0], [0.0], [0.0], [1.0]])
    C = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])
    if variant == "paper":
        E, D, units = PAPER_E.reshape(-1, 1), PAPER_D.reshape(-1, 1), "1 (as in the paper)"
    elif variant == "motor":
        E, D, units = B[:, :1].copy(), MOTOR_D.reshape(-1, 1), "V (amplifier input)"
    else:
        raise ValueError(f"design_model: unknown variant {variant!r}; allowed: 'paper', 'motor'")
    return DesignModel(variant, A, B, E, Gamma, C, D, lipschitz=1.0, fault_units=units)


def perturbation(omega_l: float, link_friction: float = S_L) -> float:
    """The paper's xi (eq. 28): the link friction the design model leaves out.

    Sign chosen so that Gamma = e4 (the printed Gamma2 = [0 0 1]^T).
    """
    return -link_friction / J_L * omega_l
