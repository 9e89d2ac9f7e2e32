r"""Seed 001's design model: the Takagi-Sugeno lateral + vision model (13) of the lane-keeping car,
what its observer (20) knows (Boukhari, Chaibet, Boukhnifer, Glaser, SSD 2016)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mjfault.design_models.base import NamedStates
from mjfault.errors import ConfigError
from mjfault.linear import LinearModel, signals

from .vehicle import TS_A, TS_B, TS_C, TS_CYF, TS_CYR, UNITS, positive_or_none, ts_membership, vehicle_by_name

__all__ = ['LANE_STATE_NAMES', 'LaneKeepingDesignModel', 'design_model_lane_keeping']

LANE_STATE_NAMES = ("beta", "yaw_rate", "psi_L", "y_L")


@dataclass(frozen=True)
class LaneKeepingDesignModel(NamedStates):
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
    veh = vehicle_by_name(vehicle, where)
    V = veh.speed if speed is None else positive_or_none(speed, "speed", where, allow_none=False)
    stiff = []
    for key, value, default in (("c_yf", c_yf, TS_CYF), ("c_yr", c_yr, TS_CYR)):
        if value is None:
            stiff.append(default)
            continue
        if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:
            raise ConfigError(f"{where}: {key} = {value!r}; allowed: two finite numbers > 0 [N/rad]")
        stiff.append(tuple(positive_or_none(v, key, where, allow_none=False) for v in value))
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
