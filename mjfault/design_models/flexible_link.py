"""Seed 004's design model: what its observers know of the flexible-joint link.

Seed 004 (section 4): the physical parameters (derived in ``models/flexible_link/README.md``)
and the design model (28)-(29), the printed fault distributions E and D and the physical
motor-fault variant. The true plants (:mod:`mjfault.plants.flexible_link`: MuJoCo, and the
design model as an ODE) are built on these numbers plus the link friction S_L that (28) leaves
out (the paper's perturbation xi).

State order everywhere: ``theta_m, omega_m, theta_l, omega_l`` (paper's x1..x4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mjfault.design_models.base import NamedStates
from mjfault.errors import ConfigError
from mjfault.linear import LinearModel, signals
from mjfault.units import joint

# --- physical parameters (seed 004, section 4; see models/flexible_link/README.md) ---
J_M = 0.0037  # motor rotor inertia [kg m^2]
J_L = 0.093  # link inertia about the joint axis [kg m^2]
K_SPRING = 0.18  # joint stiffness [N m / rad]
LINK_MASS = 0.21  # [kg]
GRAVITY = 9.81  # [m / s^2]
K_TAU = 0.08  # amplifier gain [N m / V]
S_M = 0.0083  # motor viscous friction [N m s / rad] (the paper prints "N m / V")
# Not printed in the paper: b follows from the printed B2 entry mgb/Jl = 3.3227
# with the printed m, g, Jl (3.3227 * 0.093 / (0.21 * 9.81) = 0.14999 m).
LINK_COM = 0.15  # distance joint axis -> link centre of mass [m]

STATE_NAMES = ("theta_m", "omega_m", "theta_l", "omega_l")
OUTPUT_NAMES = ("theta_m", "omega_m", "omega_l")  # C of eq. (29)
UNITS = {"theta_m": "rad", "omega_m": "rad/s", "theta_l": "rad", "omega_l": "rad/s", "motor": "V",
         "xi": "rad/s^2"}  # xi: the link perturbation -S_L/J_L omega_l (eq. 28), disturbances()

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
class DesignModel(NamedStates):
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
    def linear(self) -> LinearModel:
        """(1) as a named model: inputs phi = (u, sin theta_l), faults (fa, fs), disturbance xi."""
        # fs is one signal weighted into the outputs D picks: theirs is its unit
        fs = joint(UNITS[o] for o, d in zip(self.output_names, self.D[:, 0]) if d)
        units = {**UNITS, "sin_theta_l": "1", "fa": self.fault_units, "fs": fs, "xi": "rad/s^2"}
        p = self.C.shape[0]
        return LinearModel(A=self.A, B=self.B, C=self.C, D=np.zeros((p, 2)),
                           states=signals(self.state_names, units),
                           inputs=signals(("motor", "sin_theta_l"), units),
                           outputs=signals(self.output_names, units),
                           E=np.hstack([self.E, np.zeros_like(self.E)]),
                           F=np.hstack([np.zeros((p, 1)), self.D]), G=self.Gamma,
                           faults=signals(("fa", "fs"), units), disturbances=signals(("xi",), units))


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
        E, D, units = PAPER_E.reshape(-1, 1), PAPER_D.reshape(-1, 1), "1"  # dimensionless, as in the paper
    elif variant == "motor":
        E, D, units = B[:, :1].copy(), MOTOR_D.reshape(-1, 1), "V"  # the amplifier input
    else:
        raise ConfigError(f"design_model: variant = {variant!r}; allowed: 'paper', 'motor'")
    return DesignModel(variant, A, B, E, Gamma, C, D, lipschitz=1.0, fault_units=units)


DESIGN_VARIANTS = ("auto", "paper", "motor")


def design_variant(value, plant_kind: str, where: str) -> str:
    """An observer's ``design`` key: "auto" is the paper's E and D on the nominal plant (which
    simulates the paper's fault) and the physical motor fault on MuJoCo."""
    if value not in DESIGN_VARIANTS:
        raise ConfigError(f"{where}: key 'design' = {value!r}; allowed: {', '.join(DESIGN_VARIANTS)}")
    if value != "auto":
        return value
    return "paper" if plant_kind == "nominal" else "motor"
