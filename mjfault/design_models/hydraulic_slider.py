r"""Seed 000's design model: what its observers know of the hydraulic slider.

Seed 000 (Van Nguyen, Tran, Nguyen, Electronics 2021, 10, 2774), eqs. (8)-(9) with the matrices
printed in section 6.1 (``models/hydraulic_slider/README.md`` shows where Table 1 and the
printed matrices disagree and which numbers were kept). The true plants
(:mod:`mjfault.plants.hydraulic_slider`) are built on these numbers; the observers and their
syntheses see only this module.

The paper's input u is the load pressure (section 6.1 prints a one-column Theta = S1/Mp):

.. math::

    u = p_1 - \frac{S_2}{S_1} p_2, \qquad \Theta u = \frac{S_1 p_1 - S_2 p_2}{M_p}.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mjfault.design_models.base import NamedStates
from mjfault.errors import ConfigError
from mjfault.linear import LinearModel, signals

M_P = 7.0  # the moving mass Mp [kg], from Theta = S1 / Mp = 1.857e-4 (Table 1 prints m_p = 10 kg)

# --- the printed matrices of section 6.1 -----------------------------------------------------
PAPER_PHI = np.array([[0.0, 1.0], [-554.57, -1464.2857]])
PAPER_THETA = np.array([[0.0], [1.857e-4]])
PAPER_PSI = np.array([[0.25e-4], [-1.42861e-4]])
PAPER_Y = np.array([[1.0, 0.0]])  # section 6.1 prints position only
LIPSCHITZ_SMO = 0.5  # section 6.2.1 (lambda)
LIPSCHITZ_UIO = 5.0  # section 6.3.1 (zeta_s)

STATE_NAMES = ("position", "velocity")
OUTPUT_NAMES = ("position", "velocity")
UNITS = {"position": "m", "velocity": "m/s", "load_pressure": "Pa"}
LOAD_PRESSURE = "load_pressure"


@dataclass(frozen=True)
class DesignModel(NamedStates):
    r"""Eq. (9) of seed 000 with the matrices of section 6.1.

    .. math::

        \dot\chi = \Phi \chi + \Theta u + f(\chi, t) + F f_a + \Psi \zeta,
        \qquad y = Y \chi + S \begin{bmatrix} f_p \\ f_v \end{bmatrix}

    ``f(chi, t) = [0, -N_frc / Mp]`` (eq. 8) is the friction nonlinearity with
    Lipschitz constant ``lipschitz`` (section 6.2.1). ``Y`` is the identity
    (position and velocity measured, as the UIO of section 4 needs);
    ``Y_paper`` the printed ``[1 0]``. ``S`` distributes the sensor faults of
    eq. (83). ``u`` is the load pressure [Pa].
    """

    variant: str
    Phi: np.ndarray  # (2, 2)
    Theta: np.ndarray  # (2, 1)
    F: np.ndarray  # (2, 1) actuator-fault distribution
    Psi: np.ndarray  # (2, 1) disturbance distribution
    Y: np.ndarray  # (2, 2)
    S: np.ndarray  # (2, 2) sensor-fault distribution (83)
    Y_paper: np.ndarray  # (1, 2)
    lipschitz: float
    lipschitz_uio: float
    fault_units: str
    disturbance_units: str
    state_names: tuple[str, ...] = STATE_NAMES
    output_names: tuple[str, ...] = OUTPUT_NAMES

    @property
    def linear(self) -> LinearModel:
        """(9) as a named model (the paper's Phi, Theta, F, Psi, Y, S are A, B, E, G, C, F)."""
        units = {**UNITS, "fa": self.fault_units, "fp": "m", "fv": "m/s", "zeta": self.disturbance_units}
        ny = self.Y.shape[0]
        return LinearModel(A=self.Phi, B=self.Theta, C=self.Y, D=np.zeros((ny, 1)),
                           states=signals(self.state_names, units),
                           inputs=signals((LOAD_PRESSURE,), units),
                           outputs=signals(self.output_names, units),
                           E=np.hstack([self.F, np.zeros((self.nx, 2))]),
                           F=np.hstack([np.zeros((ny, 1)), self.S]), G=self.Psi,
                           faults=signals(("fa", "fp", "fv"), units),
                           disturbances=signals(("zeta",), units))


def design_model(variant: str = "paper") -> DesignModel:
    """The paper's model (8)-(9) with the printed Phi, Theta (section 6.1).

    ``variant="paper"``: F = Psi as printed (``F_z = [Psi; 0.001]`` of section
    6.2.1), so f_a and zeta are in the paper's units (Psi_2 = -1/7000: mN or
    a force per 1000, README).
    ``variant="pressure"``: a physical actuator fault, f_a [Pa] added to the
    load pressure u, so F = Theta; zeta a force [N], Psi = [0, -1/Mp]. That is
    what an actuator fault on the MuJoCo plant's ``load_pressure`` input is.
    """
    Phi, Theta = PAPER_PHI.copy(), PAPER_THETA.copy()
    if variant == "paper":
        F, Psi = PAPER_PSI.copy(), PAPER_PSI.copy()
        # the printed Psi fixes no unit (README): the number is the paper's
        fu, du = "paper units", "paper units"
    elif variant == "pressure":
        F, Psi = Theta.copy(), np.array([[0.0], [-1.0 / M_P]])
        fu, du = "Pa", "N"  # a load-pressure bias; a force on the piston
    else:
        raise ConfigError(f"design_model: variant = {variant!r}; allowed: 'paper', 'pressure'")
    return DesignModel(variant, Phi, Theta, F, Psi, np.eye(2), np.eye(2), PAPER_Y.copy(),
                       LIPSCHITZ_SMO, LIPSCHITZ_UIO, fu, du)


DESIGN_VARIANTS = ("auto", "paper", "pressure")


def design_variant(value, plant_kind: str, where: str) -> str:
    """An observer's ``design`` key: "auto" is "pressure" (a load-pressure fault in Pa) on both
    plants; "paper" (F = the printed Psi) exists only on the nominal plant."""
    if value not in DESIGN_VARIANTS:
        raise ConfigError(f"{where}: key 'design' = {value!r}; allowed: {', '.join(DESIGN_VARIANTS)}")
    if value == "paper" and plant_kind != "nominal":
        raise ConfigError(
            f"{where}: key 'design' = 'paper' (F = the printed Psi) has no physical actuator port on "
            "the MuJoCo plant; allowed there: 'auto', 'pressure'")
    return "pressure" if value == "auto" else value
