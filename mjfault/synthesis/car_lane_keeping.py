r"""Descriptor observer of seed 001 (sensor-fault-tolerant lane keeping): design model and LMIs.

Seed: ``001_c599f710974b27ab.txt`` (Boukhari, Chaibet, Boukhnifer, Glaser, SSD 2016).

Design model (numbers from :mod:`mjfault.design_models.lane_keeping`)
-------------------------------------------------------------
The plant module holds Table I (``VEHICLES["seed001"]``), the identified TS
parameters and memberships (``TS_A, TS_B, TS_C, TS_CYF, TS_CYR``,
``ts_membership``) and the model (13) (``design_model_lane_keeping``);
:class:`LaneKeepingModel` is this module's view of it (curvature as a known input).
Bicycle model + vision model (1)-(4), Table I, with the Takagi-Sugeno (TS) tyre
forces (9) of two rules and the membership functions (11)-(12) identified in the
paper's ref. [2]; substituting (7) and (9) in (4) gives the TS model (13):

.. math::

    \dot x = \sum_{i=1}^2 h_i(|\alpha_f|)\,(A_i x + B_i \bar u) + B_d F_v, \qquad
    x = [\beta,\ \dot\psi,\ \psi_L,\ y_L]^T,\quad \bar u = [\delta_f,\ \rho_{ref}]^T

    A_i = \begin{bmatrix}
      -2\frac{c_{yfi}+c_{yri}}{mV} & -1 + 2\frac{l_r c_{yri} - l_f c_{yfi}}{mV^2} & 0 & 0\\
      2\frac{l_r c_{yri} - l_f c_{yfi}}{J} & -2\frac{l_f^2 c_{yfi} + l_r^2 c_{yri}}{JV} & 0 & 0\\
      0 & 1 & 0 & 0\\ V & l_s & V & 0\end{bmatrix},\quad
    B_i = \begin{bmatrix} 2\frac{c_{yfi}}{mV} & 0\\ 2\frac{l_f c_{yfi}}{J} & 0\\
      0 & -V\\ 0 & -l_s V\end{bmatrix},\quad
    B_d = \begin{bmatrix}\frac{1}{mV}\\ \frac{l_w}{J}\\ 0\\ 0\end{bmatrix}

    h_i = \frac{\xi_i}{\xi_1 + \xi_2}\ (11), \qquad
    \xi_i(|\alpha_f|) = \frac{1}{1 + \left|\frac{|\alpha_f| - c_i}{a_i}\right|^{2 b_i}}\ (12),
    \qquad \alpha_f = \delta_f - \beta - \frac{l_f\dot\psi}{V}\ (7)

y = C x + F f with C = I_4 (the paper's printed L is 8 x 4 and its printed E-bar has
the block [RC R] with RC = R, so all four states are measured) and F = [e_3 e_4]:
the additive sensor faults f = [f_psiL, f_yL] of (35)-(36).

Reconstructed from the garbled extraction:

* (13) prints the (2,2) entry as ``2(l2^2 c_yr - l1^2 c_yf)/J``; from (1), (7), (9)
  it is -2 (l_f^2 c_yf + l_r^2 c_yr)/(J V) (the extraction lost the sign, the plus
  and the 1/V). ``l_1, l_2`` are l_f, l_r; the last state of the printed x is
  y_L (printed psi_L twice).
* (12) prints the exponent 2 b_i outside the bracket. The standard generalised
  bell 1/(1 + |(x - c)/a|^{2b}) (the form of ref. [2]) gives a front tyre force
  sum_i h_i c_yfi alpha that saturates at ~2.9 kN per tyre near alpha = 0.12 rad
  (a Pacejka-like curve); the printed form would peak at 9 kN near 0.2 rad
  (mu ~ 2 for a 4.4 kN wheel load): the standard form is used.
* (13) lists the inputs [delta_f, F_v, rho_ref]. The curvature is treated as a
  *known* input (the planned path / the camera's curvature estimate), F_v as the
  disturbance d of (14). With rho_ref unknown a sensor fault on psi_L could not
  be told apart from a curvature (psi_L' = psi' - V rho_ref).
* The printed gains (S_1, S_2, R, Theta, E-bar) are partly legible. R and Theta
  can be read from the printed E-bar (its rows 5-8 are [R R]); S_1 = 10^3 [...]
  is not the S_j of (27) (whose blocks are A_j, -C, -I), its (1,1) entries
  -2255 and -153.7 are ~280 times -2 (c_yf + c_yr)/(m V) = -8.05 and -0.549 of
  Table I; they cannot be reproduced and are not used.

Observer (20) with the matrices (27)
------------------------------------
.. math::

    \bar E\dot z = \sum_j h_j (S_j z + \bar B_j \bar u), \quad \hat{\bar x} = z + L y,\qquad
    S_j = \begin{bmatrix} A_j & 0\\ -C & -I\end{bmatrix},\ L = \begin{bmatrix}0\\ I\end{bmatrix},\
    \bar E = \begin{bmatrix} I + \Theta C & \Theta\\ R C & R\end{bmatrix}

with E-bar^-1 of (31-a) and the error dynamics (30)-(31):
e' = sum h_i h_j (S~_j e + A~_ij x + B~_ij u + B~_d d). The algebra (28) is rechecked:
E-bar = E + E-bar L C-bar, S_j L = -F-bar and S_j (I - L C-bar) = diag(A_j, 0), which
is why the sensor faults drop out of the error dynamics for *any* waveform.

Structural fact (proved here, checked numerically in the tests). With
T = [[I, 0], [C, I]],

.. math::

    T\,\tilde S_j\,T^{-1} = \begin{bmatrix} A_j & \Theta R^{-1}\\ 0 & -R^{-1}\end{bmatrix},
    \qquad T\tilde A_{ij} = \begin{bmatrix}A_i - A_j\\ 0\end{bmatrix},\quad
    T\tilde B_{ij} = \begin{bmatrix}B_i - B_j\\ 0\end{bmatrix},\quad
    T\tilde B_d = \begin{bmatrix}B_d\\ 0\end{bmatrix}

so eig(S~_j) = eig(A_j) U eig(-R^-1) for every Theta, R, and the state estimate is an
open-loop copy of the TS model (every sensor carries a fault state in f-bar in R^p,
so no measurement is trusted). A_j has a double eigenvalue 0 (psi_L, y_L are
integrators of the yaw rate and the lateral speed), hence:

* LMI (34) as printed is **infeasible** for the paper's own model: its block
  H(P1 S~_j) + I (eq. 40) needs S~_j Hurwitz, and its block H(P2 A_i) needs A_i
  Hurwitz (a nilpotent 2x2 Jordan block admits no P2 > 0 with H(P2 A) <= 0).
  :func:`design_lane_keeping_observer` with ``discount=0`` reproduces this and raises
  :class:`InfeasibleDesign`; the paper's lambda = 4.23 (solved with penlab) can only
  be an inaccurate solve.
* We therefore solve (34) in its discounted form: every A_j, S~_j in the LMI is
  replaced by A_j - a I, S~_j - a I (a > 0, ``discount``). This certifies the
  exponentially weighted L2 gains
  int e^{-2at}(|e|^2 + |r|^2) <= lambda^2 int e^{-2at}|u|^2 + gamma^2 int e^{-2at}|d|^2,
  finite although the plain L2 gains are infinite (lambda(a) -> inf as a -> 0; see
  the tests for the measured curve). The attenuation levels are thus only
  comparable with the paper's 4.23 at a stated a.
* Theta and R only act on the output error eps = C x-hat + f-bar-hat - y, which
  the inputs never excite (T B~ has a zero lower block); the attenuation levels are
  properties of the model, not of the gains.

Choices: the "+I" of (33) is applied to the full error e (eq. 40; eq. 43 prints it
on the state block only), W = I_p is a fixed weight (as a decision variable the
solver would set W = 0), and ``x_channel`` selects the paper's Lyapunov block
P2 for the plant state (``"plant"``, eqs. 32, 37) or treats x as an exogenous
input with the same lambda (``"exogenous"``, the usual robust-observer form).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from mjfault.design_models.lane_keeping import LaneKeepingDesignModel, design_model_lane_keeping
from mjfault.design_models.vehicle import ts_membership, ts_tire_force
from mjfault.errors import ConfigError, InfeasibleDesign
from mjfault.synthesis.common import (
    Design,
    LMIProblem,
    Recheck,
    lmi_design,
    residual_norm,
    solve_lmi,
    spectral_abscissa,
    sym,
)

STATE_NAMES = ("beta", "yaw_rate", "psi_L", "y_L")
OUTPUT_NAMES = STATE_NAMES  # C = I_4
INPUT_NAMES = ("steer", "rho_ref")  # u-bar of (13) without the wind
DISTURBANCE_NAMES = ("F_v",)
FAULT_NAMES = ("f_psiL", "f_yL")


@dataclass(frozen=True)
class LaneKeepingModel:
    """The synthesis view of seed 001's design model (13): y = C x + F f, SI units.

    Built by :func:`paper_lane_keeping_model` from the plant module's
    :class:`~mjfault.design_models.lane_keeping.LaneKeepingDesignModel` (``plant_model``:
    Table I through ``VEHICLES``, the identified TS stiffnesses and memberships);
    nothing here repeats those numbers. The known road curvature is moved from
    the plant model's ``Bd`` into the input: ``A`` is (2, 4, 4) (rule i = A[i]),
    ``B`` (2, 4, 2) on u-bar = [steer, rho_ref], ``Bd`` (4, 1) on the wind force
    F_v [N], ``C`` (p, 4), ``F`` (p, 2) on [f_psiL, f_yL]. Units: beta [rad],
    yaw_rate [rad/s], psi_L [rad], y_L [m]; steer [rad], rho_ref [1/m].
    """

    plant_model: LaneKeepingDesignModel
    A: np.ndarray
    B: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    F: np.ndarray
    state_names: tuple[str, ...] = STATE_NAMES
    input_names: tuple[str, ...] = INPUT_NAMES
    output_names: tuple[str, ...] = OUTPUT_NAMES
    disturbance_names: tuple[str, ...] = DISTURBANCE_NAMES
    fault_names: tuple[str, ...] = FAULT_NAMES
    variant: str = "paper"

    # Table I and the TS parameters, read from the plant's design model
    m = property(lambda self: self.plant_model.mass)
    V = property(lambda self: self.plant_model.speed)
    J = property(lambda self: self.plant_model.inertia)
    lf = property(lambda self: self.plant_model.lf)
    lr = property(lambda self: self.plant_model.lr)
    ls = property(lambda self: self.plant_model.look_ahead)
    lw = property(lambda self: self.plant_model.wind_arm)
    a = property(lambda self: self.plant_model.membership_a)
    b = property(lambda self: self.plant_model.membership_b)
    c = property(lambda self: self.plant_model.membership_c)
    cyf = property(lambda self: self.plant_model.c_yf)
    cyr = property(lambda self: self.plant_model.c_yr)

    @property
    def n(self) -> int:
        return self.A.shape[1]

    @property
    def p(self) -> int:
        return self.C.shape[0]

    def memberships(self, abs_alpha: float) -> tuple[float, float]:
        """(h_1, h_2) of (11)-(12) at |alpha_f| (the plant module's ts_membership)."""
        return ts_membership(abs_alpha)

    def alpha_f(self, beta: float, yaw_rate: float, steer: float) -> float:
        """Front slip angle (7) [rad]."""
        return steer - beta - self.lf * yaw_rate / self.V

    def rhs(self, x: np.ndarray, steer: float, rho_ref: float, F_v: float = 0.0) -> np.ndarray:
        """x' of (13) with the memberships at the true |alpha_f| (the TS plant)."""
        h1, h2 = self.memberships(abs(self.alpha_f(x[0], x[1], steer)))
        Ah = h1 * self.A[0] + h2 * self.A[1]
        Bh = h1 * self.B[0] + h2 * self.B[1]
        return Ah @ x + Bh @ np.array([steer, rho_ref]) + self.Bd[:, 0] * F_v

    def tyre_forces(self, alpha_f: float, alpha_r: float) -> tuple[float, float]:
        """TS lateral forces (9) per tyre [N]; both rules use h(|alpha_f|) as printed."""
        aa = abs(alpha_f)
        return ts_tire_force(alpha_f, self.cyf, aa), ts_tire_force(alpha_r, self.cyr, aa)


def _positive(name: str, value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value <= 0:
        raise ConfigError(f"{where}: {name} = {value!r}; allowed: finite number > 0")
    return float(value)


def paper_lane_keeping_model(*, speed: float | None = None, vehicle: str = "seed001",
                             outputs: tuple[str, ...] = OUTPUT_NAMES,
                             c_yf: tuple[float, float] | None = None,
                             c_yr: tuple[float, float] | None = None) -> LaneKeepingModel:
    """Seed 001's TS design model (13) from :func:`~mjfault.design_models.lane_keeping.design_model_lane_keeping`.

    ``speed`` [m/s] (default the vehicle's, Table I's 20 m/s), ``vehicle``
    (``VEHICLES``: "seed001" is Table I), ``c_yf``, ``c_yr`` (rule stiffnesses
    per tyre, default the identified ones of section II.A). ``outputs`` picks
    the measured states (default all four, the paper's C = I_4); psi_L and y_L
    must be among them (they carry the faults).
    """
    where = "paper_lane_keeping_model"
    pm = design_model_lane_keeping(speed, vehicle, c_yf=c_yf, c_yr=c_yr)
    outputs = tuple(outputs)
    if (len(set(outputs)) != len(outputs) or any(o not in STATE_NAMES for o in outputs)
            or "psi_L" not in outputs or "y_L" not in outputs):
        raise ConfigError(f"{where}: outputs = {outputs!r}; allowed: distinct names of "
                          f"{STATE_NAMES} including 'psi_L' and 'y_L'")
    if pm.state_names != STATE_NAMES:
        raise ConfigError(f"{where}: the plant's design model has states {pm.state_names}; "
                          f"expected {STATE_NAMES}")
    # u-bar = [delta_f, rho_ref]: the curvature column of the plant model's Bd is a known input
    B = np.concatenate([pm.B_rules, np.broadcast_to(pm.Bd[:, 1:2], pm.B_rules.shape)], axis=2)
    Bd = pm.Bd[:, 0:1].copy()
    rows = [STATE_NAMES.index(o) for o in outputs]
    C = pm.C[rows]
    F = pm.F[rows]
    custom = (speed is not None or vehicle != "seed001" or c_yf is not None or c_yr is not None
              or outputs != OUTPUT_NAMES)
    return LaneKeepingModel(plant_model=pm, A=pm.A_rules.copy(), B=B, Bd=Bd, C=C, F=F,
                            output_names=outputs, variant="custom" if custom else "paper")


# --- the observer design ---------------------------------------------------------------------

@dataclass(frozen=True)
class DescriptorMatrices:
    """The augmented system (15) and the observer matrices (27), (31) of seed 001."""

    E: np.ndarray
    Abar: np.ndarray  # (r, n+p, n+p)
    Bbar: np.ndarray  # (r, n+p, nu)
    Bdbar: np.ndarray
    Fbar: np.ndarray
    Cbar: np.ndarray
    C0: np.ndarray
    S: np.ndarray  # (r, n+p, n+p), eq. (27)
    L: np.ndarray
    Ebar: np.ndarray
    Ebar_inv: np.ndarray
    Stilde: np.ndarray  # (r, n+p, n+p), eq. (31-b)
    Btilde: np.ndarray  # (r, n+p, nu), E-bar^-1 B-bar_j
    Bdtilde: np.ndarray  # eq. (31-e)


def descriptor_matrices(model: LaneKeepingModel, Theta: np.ndarray, R: np.ndarray
                        ) -> DescriptorMatrices:
    """Eqs. (15), (27), (31) for given Theta (n x p) and nonsingular R (p x p)."""
    A, B, Bd, C = model.A, model.B, model.Bd, model.C
    r, n, _ = A.shape
    p = C.shape[0]
    Theta = np.asarray(Theta, float)
    R = np.asarray(R, float)
    if Theta.shape != (n, p) or R.shape != (p, p):
        raise ConfigError(f"descriptor_matrices: Theta {Theta.shape}, R {R.shape}; "
                          f"allowed: ({n}, {p}), ({p}, {p})")
    Z, I = np.zeros, np.eye
    E = np.block([[I(n), Z((n, p))], [Z((p, n)), Z((p, p))]])
    Abar = np.stack([np.block([[A[j], Z((n, p))], [Z((p, n)), -I(p)]]) for j in range(r)])
    Bbar = np.stack([np.vstack([B[j], Z((p, B.shape[2]))]) for j in range(r)])
    Bdbar = np.vstack([Bd, Z((p, Bd.shape[1]))])
    Fbar = np.vstack([Z((n, p)), I(p)])
    Cbar = np.hstack([C, I(p)])
    C0 = np.hstack([C, Z((p, p))])
    S = np.stack([np.block([[A[j], Z((n, p))], [-C, -I(p)]]) for j in range(r)])
    L = np.vstack([Z((n, p)), I(p)])
    Ebar = np.block([[I(n) + Theta @ C, Theta], [R @ C, R]])
    Ri = np.linalg.inv(R)
    Ebar_inv = np.block([[I(n), -Theta @ Ri], [-C, Ri + C @ Theta @ Ri]])  # (31-a)
    Stilde = np.stack([Ebar_inv @ S[j] for j in range(r)])
    Btilde = np.stack([Ebar_inv @ Bbar[j] for j in range(r)])
    return DescriptorMatrices(E, Abar, Bbar, Bdbar, Fbar, Cbar, C0, S, L, Ebar, Ebar_inv, Stilde,
                              Btilde, Ebar_inv @ Bdbar)


@dataclass(frozen=True, kw_only=True)
class LaneKeepingObserverDesign(Design):
    """Gains and certificate of seed 001's descriptor observer (20), (27), Theorem 1.

    gains: ``Theta`` (n x p), ``R`` (p x p), ``K1`` = Theta R^-1, ``K2`` = R^-1 + C K1,
      ``Ebar``, ``Ebar_inv``, ``L``, ``S`` (r, n+p, n+p), ``Stilde``, ``Btilde``,
      ``Bdtilde``, ``W`` (the residual weight).
    certificate: ``P11, P12, P2`` (P2 empty for ``x_channel="exogenous"``), ``N1, N2``,
      ``lambda``, ``gamma`` (the discounted L2 gains), ``discount``, ``margins``
      (dict (i, j) -> rechecked margin of M_ij, with d in units of ``disturbance_scale``
      newtons; ``gamma`` is per newton, ``gamma_scaled`` per disturbance_scale N), ``eig_Stilde_real``,
      ``eig_Stilde_imag`` (r, n+p; real arrays so that the JSON of ``mjfault design`` keeps
      both parts), ``spectral_abscissa`` (max over j), ``eig_R_inv_real``, ``eig_R_inv_imag``.
    residuals: the algebra of (28) and (31-a), rechecked.
    """

    model: LaneKeepingModel
    matrices: DescriptorMatrices
    x_channel: str
    extras: dict = field(default_factory=dict)


def _mij_numpy(Stj, Atij, Btij, Bdt, A_i, B_i, Bd, P1, P2, lam2, gam2, WC0, a, x_channel):
    """Numeric M_ij (eq. 40 with the plant block of 39 and the discount a)."""
    N = P1.shape[0]
    n = A_i.shape[0]
    nu, nd, pw = B_i.shape[1], Bd.shape[1], WC0.shape[0]
    Z = np.zeros
    H11 = sym(P1 @ (Stj - a * np.eye(N))) * 2 + np.eye(N)
    if x_channel == "plant":
        H22 = 2 * sym(P2 @ (A_i - a * np.eye(n)))
        X2u, X2d = P2 @ B_i, P2 @ Bd
    else:
        H22 = -lam2 * np.eye(n)
        X2u, X2d = Z((n, nu)), Z((n, nd))
    return np.block([
        [H11, P1 @ Atij, P1 @ Btij, P1 @ Bdt, WC0.T],
        [(P1 @ Atij).T, H22, X2u, X2d, Z((n, pw))],
        [(P1 @ Btij).T, X2u.T, -lam2 * np.eye(nu), Z((nu, nd)), Z((nu, pw))],
        [(P1 @ Bdt).T, X2d.T, Z((nd, nu)), -gam2 * np.eye(nd), Z((nd, pw))],
        [WC0, Z((pw, n)), Z((pw, nu)), Z((pw, nd)), -np.eye(pw)],
    ])


@lmi_design
def design_lane_keeping_observer(
    model: LaneKeepingModel,
    *,
    discount: float = 1.0,
    x_channel: str = "plant",
    disturbance_scale: float = 1e3,
    W: np.ndarray | None = None,
    lmi_eps: float = 1e-2,
    gain_max: float = 1e3,
    r_inv_min: float = 1.0,
    gamma_weight: float = 1e-2,
    input_scale: float = 10.0,
    tie_weight: float = 1.0,
    lyapunov_scales: tuple[float, float] = (1e3, 1e4),
) -> LaneKeepingObserverDesign:
    r"""Gains E-bar, S_j, L of (20), (27) from the LMIs (34) of Theorem 1 (discounted).

    Solves with cvxpy + Clarabel, for i, j = 1, 2, over P11 > 0 (n x n), P12 > 0
    (p x p), P2 > 0 (n x n, ``x_channel="plant"`` only), N1 (n x p), N2 (p x p),
    lambda^2, gamma^2:

    .. math::

        \min\ \lambda^2 + w_\gamma\gamma^2 + w_t(\|N_1\|_F + \|N_2\|_F)
        \ \text{s.t.}\
        \mathfrak M_{ij} =
        \begin{bmatrix}
        \Delta_{j} & * & * & * & *\\
        \tilde A_{ij}^T P_1 & \mathcal H(P_2 (A_i - aI)) & * & * & *\\
        \tilde B_{ij}^T P_1 & B_i^T P_2 & -\lambda^2 I & * & *\\
        \tilde B_d^T P_1 & B_d^T P_2 & 0 & -\gamma^2 I & *\\
        W C_0 & 0 & 0 & 0 & -I
        \end{bmatrix} \preceq -\epsilon I \quad (34), (40)

    with P1 = diag(P11, P12), N1 = P11 Theta R^-1, N2 = P12 (R^-1 + C Theta R^-1) (42) and

    .. math::

        \Delta_j = \mathcal H(P_1(\tilde S_j - aI)) + I = \begin{bmatrix}
        \mathcal H(P_{11}(A_j - aI)) + \mathcal H(N_1 C) + I & *\\
        N_1^T - P_{12} C A_j - N_2 C & -\mathcal H(N_2) - 2aP_{12} + I\end{bmatrix}

    (the paper's Delta_1j, Delta_2j, -H(N2) with the discount a and the full +I).
    Then Theta R^-1 = P11^-1 N1, R^-1 = P12^-1 N2 - C P11^-1 N1, R = (R^-1)^-1,
    Theta = (Theta R^-1) R. Extra constraints (ours, keep the gains finite and
    the output-error pole fast): ||N1||, ||N2|| <= gain_max via Schur blocks and N2 + N2^T >= 2 r_inv_min P12 - the eigenvalues of -R^-1 then
    lie left of -r_inv_min (a Lyapunov bound on the eps-dynamics eps' = -R^-1 eps).

    One solve. The objective's tie term (ours, ``tie_weight``) fixes the gains, which
    lambda^2 + w gamma^2 alone leaves on a flat face (Theta, R do not change the
    attenuation levels, see the module docstring); it takes Theta to 0. (An earlier version solved a second stage, min gamma^2 with lambda^2 within
    1 %, and kept stage 1 when stage 2 raised a SolverError: machines disagreed on
    whether it did, and gamma came out 0.044 or 0.071.) Every inequality is imposed
    with ``lmi_eps`` and rechecked with numpy to that margin less the solver's accuracy
    at the matrix's scale; u is scaled by ``input_scale`` (u / 10) and d by
    ``disturbance_scale`` (kN) so that lambda^2 and gamma^2 are not 1e6 apart in the
    solve (``gamma_weight`` 1e-2 on the scaled gamma^2 is the weight 1 of lambda^2 +
    gamma^2 in rad and kN, the earlier objective). The scaling is kept mild on purpose:
    the margin ``lmi_eps`` of the -lambda^2 I block bounds lambda below by
    input_scale sqrt(lmi_eps) = 1.

    ``discount = 0`` is the paper's literal LMI: infeasible (module docstring); the
    function then raises InfeasibleDesign naming the zero eigenvalues of A_j.
    Everything is rechecked with numpy (margins of every M_ij, P > 0, (28), (31-a)).
    """
    where = "design_lane_keeping_observer"
    if not isinstance(model, LaneKeepingModel):
        raise ConfigError(f"{where}: model must be a LaneKeepingModel (paper_lane_keeping_model())")
    if x_channel not in ("plant", "exogenous"):
        raise ConfigError(f"{where}: x_channel = {x_channel!r}; allowed: 'plant', 'exogenous'")
    if isinstance(discount, bool) or not isinstance(discount, (int, float)) \
            or not math.isfinite(discount) or discount < 0:
        raise ConfigError(f"{where}: discount = {discount!r}; allowed: finite >= 0 [1/s]")
    for name, v in (("lmi_eps", lmi_eps), ("gain_max", gain_max), ("gamma_weight", gamma_weight),
                    ("input_scale", input_scale), ("tie_weight", tie_weight)):
        _positive(name, v, where)
    if not (isinstance(r_inv_min, (int, float)) and math.isfinite(r_inv_min) and r_inv_min >= 0):
        raise ConfigError(f"{where}: r_inv_min = {r_inv_min!r}; allowed: finite >= 0")
    a = float(discount)
    _positive("disturbance_scale", disturbance_scale, where)
    # d in units of disturbance_scale (kN by default), u in 1/input_scale of its unit
    # (mrad, 1/km): the same LMI with lambda, gamma of order one
    A, C = model.A, model.C
    B = model.B / input_scale
    Bd = model.Bd * disturbance_scale
    r, n, _ = A.shape
    p = C.shape[0]
    nu, nd = B.shape[2], Bd.shape[1]
    W = np.eye(p) if W is None else np.asarray(W, float)
    if W.ndim != 2 or W.shape[1] != p or not np.all(np.isfinite(W)):
        raise ConfigError(f"{where}: W has shape {W.shape}; allowed: (q, {p}), finite")
    pw = W.shape[0]
    N = n + p
    Z, I = np.zeros, np.eye
    WC0 = W @ np.hstack([C, Z((p, p))])

    s11, s2 = lyapunov_scales

    def build(cp):
        # P11 = s11 P11t, P2 = s2 P2t: solver variables of order one (a change of variables;
        # the solution has |P11| ~ 1e3, |P2| ~ 1e4, and residuals scale with the variables)
        P11t = cp.Variable((n, n), symmetric=True)
        P11 = s11 * P11t
        P12 = cp.Variable((p, p), symmetric=True)
        N1 = cp.Variable((n, p))
        N2 = cp.Variable((p, p))
        lam2 = cp.Variable(nonneg=True)
        gam2 = cp.Variable(nonneg=True)
        P2t = cp.Variable((n, n), symmetric=True) if x_channel == "plant" else None
        P2 = s2 * P2t if P2t is not None else None
        cons = [P11 >> lmi_eps * I(n), P12 >> lmi_eps * I(p),
                cp.bmat([[gain_max * I(n), N1], [N1.T, gain_max * I(p)]]) >> lmi_eps * I(n + p),
                cp.bmat([[gain_max * I(p), N2], [N2.T, gain_max * I(p)]]) >> lmi_eps * I(2 * p),
                N2 + N2.T >> 2 * r_inv_min * P12 + lmi_eps * I(p)]
        if P2 is not None:
            cons += [P2 >> lmi_eps * I(n)]
        for i in range(r):
            for j in range(r):
                dA, dB = A[i] - A[j], B[i] - B[j]
                # P1 S~_j blocks in (P11, P12, N1, N2), eq. (31-b) with (42)
                T11 = P11 @ (A[j] - a * I(n)) + N1 @ C
                T12 = N1
                T21 = -P12 @ C @ A[j] - N2 @ C
                T22 = -N2 - a * P12
                D11 = T11 + T11.T + I(n)
                D21 = T21 + T12.T
                D22 = T22 + T22.T + I(p)
                PA = cp.vstack([P11 @ dA, -P12 @ C @ dA])  # P1 A~_ij
                PB = cp.vstack([P11 @ dB, -P12 @ C @ dB])  # P1 B~_ij
                PD = cp.vstack([P11 @ Bd, -P12 @ C @ Bd])  # P1 B~_d
                if P2 is not None:
                    X22 = P2 @ (A[i] - a * I(n))
                    H22 = X22 + X22.T
                    X2u, X2d = P2 @ B[i], P2 @ Bd
                else:
                    H22 = -lam2 * I(n)
                    X2u, X2d = Z((n, nu)), Z((n, nd))
                D = cp.bmat([[D11, D21.T], [D21, D22]])
                M = cp.bmat([
                    [D, PA, PB, PD, WC0.T],
                    [PA.T, H22, X2u, X2d, Z((n, pw))],
                    [PB.T, X2u.T, -lam2 * I(nu), Z((nu, nd)), Z((nu, pw))],
                    [PD.T, X2d.T, Z((nd, nu)), -gam2 * I(nd), Z((nd, pw))],
                    [WC0, Z((pw, n)), Z((pw, nu)), Z((pw, nd)), -I(pw)],
                ])
                cons.append(0.5 * (M + M.T) << -lmi_eps * I(M.shape[0]))
        # lambda^2 + w gamma^2 alone leaves the gains N1, N2 (Theta, R) and P on a flat face:
        # the norm terms (ours, weight tie_weight) fix them
        tie = cp.norm(N1, "fro") + cp.norm(N2, "fro")
        variables = {"P11t": P11t, "P12": P12, "N1": N1, "N2": N2, "lam2": lam2, "gam2": gam2}
        if P2 is not None:
            variables["P2t"] = P2t
        return LMIProblem(lam2 + gamma_weight * gam2 + tie_weight * tie, cons, variables)

    bad_modes = sorted({complex(np.round(e, 9)) for j in range(r) for e in np.linalg.eigvals(A[j])
                        if e.real >= a - 1e-12}, key=lambda e: e.real)
    why = (f"; eig(A_j) {bad_modes} are eigenvalues of E-bar^-1 S_j for every Theta, R "
           f"(and of the plant block H(P2 A_i)) and are not left of the discount {a}"
           ) if bad_modes else ""
    try:
        sol = solve_lmi(where, f"(34), discount {a}", build)
    except InfeasibleDesign as exc:
        raise InfeasibleDesign(f"{exc}{why}", residual=exc.residual) from None

    # --- recover the gains and recheck with numpy --------------------------------------------
    P11v, P12v = s11 * sym(sol["P11t"]), sym(sol["P12"])
    N1v, N2v = sol["N1"], sol["N2"]
    lam2v, gam2v = float(sol["lam2"]), float(sol["gam2"])
    has_p2 = x_channel == "plant"
    P2v = s2 * sym(sol["P2t"]) if has_p2 else np.zeros((0, 0))
    K1 = np.linalg.solve(P11v, N1v)  # Theta R^-1
    K2 = np.linalg.solve(P12v, N2v)  # R^-1 + C Theta R^-1
    Rinv = K2 - C @ K1
    if np.linalg.cond(Rinv) > 1e12:
        raise InfeasibleDesign(f"{where}: R^-1 = P12^-1 N2 - C P11^-1 N1 is singular "
                               f"(cond {np.linalg.cond(Rinv):.2e})")
    Rv = np.linalg.inv(Rinv)
    Theta = K1 @ Rv
    dm_s = descriptor_matrices(dataclasses.replace(model, B=B, Bd=Bd), Theta, Rv)  # scaled u, d
    dm = descriptor_matrices(model, Theta, Rv)
    P1v = np.block([[P11v, Z((n, p))], [Z((p, n)), P12v]])
    rc = Recheck(where, sol)
    margins = {}
    for i in range(r):
        for j in range(r):
            Atij = dm.Ebar_inv @ np.vstack([A[i] - A[j], Z((p, n))])
            Btij = dm.Ebar_inv @ np.vstack([B[i] - B[j], Z((p, nu))])
            M = _mij_numpy(dm.Stilde[j], Atij, Btij, dm_s.Bdtilde, A[i], B[i], Bd, P1v,
                           P2v if has_p2 else None, lam2v, gam2v, WC0, a, x_channel)
            margins[(i + 1, j + 1)] = rc.neg(f"LMI (34) M_{i + 1}{j + 1}", M, lmi_eps)
    margin = min(margins.values())
    rc.pos("P11 > 0", P11v, lmi_eps)
    rc.pos("P12 > 0", P12v, lmi_eps)
    if has_p2:
        rc.pos("P2 > 0", P2v, lmi_eps)
    rc.pos("||N1|| <= gain_max", np.block([[gain_max * I(n), N1v], [N1v.T, gain_max * I(p)]]), lmi_eps)
    rc.pos("||N2|| <= gain_max", np.block([[gain_max * I(p), N2v], [N2v.T, gain_max * I(p)]]), lmi_eps)
    rc.pos("N2 + N2^T >= 2 r_inv_min P12", N2v + N2v.T - 2 * r_inv_min * P12v, lmi_eps)
    # the algebra of (28), (31-a)
    ECbar = dm.Ebar @ dm.L @ dm.Cbar
    res = {
        "Ebar_inverse_31a": residual_norm(dm.Ebar @ dm.Ebar_inv, I(N)),
        "Ebar_eq_E_plus_EbarLCbar_28": residual_norm(dm.Ebar, dm.E + ECbar),
        "SjL_eq_minus_Fbar_28": max(residual_norm(dm.S[j] @ dm.L, -dm.Fbar) for j in range(r)),
        "fault_cancellation": max(residual_norm(dm.S[j] @ (I(N) - dm.L @ dm.Cbar),
                                                dm.Abar[j] + dm.Fbar @ np.hstack(
                                                    [Z((p, n)), I(p)])) for j in range(r)),
        "N1_eq_P11_Theta_Rinv_42": residual_norm(N1v, P11v @ Theta @ Rinv),
        "N2_eq_P12_K2_42": residual_norm(N2v, P12v @ (Rinv + C @ Theta @ Rinv)),
    }
    for key, value in res.items():
        rc.equal(f"{key}", value, max(1.0, np.abs(dm.Ebar).max(), gain_max))
    eigS = np.stack([np.linalg.eigvals(dm.Stilde[j]) for j in range(r)])
    eigR = np.linalg.eigvals(Rinv)
    absc = max(spectral_abscissa(dm.Stilde[j]) for j in range(r))
    rc.fact("eig(S~_j) left of the discount", a - absc, -1e-9)
    return LaneKeepingObserverDesign(
        gains={"Theta": Theta, "R": Rv, "K1": K1, "K2": K2, "Ebar": dm.Ebar,
               "Ebar_inv": dm.Ebar_inv, "L": dm.L, "S": dm.S, "Stilde": dm.Stilde,
               "Btilde": dm.Btilde, "Bdtilde": dm.Bdtilde, "W": W},
        certificate={"P11": P11v, "P12": P12v, "P2": P2v, "N1": N1v, "N2": N2v,
                     "lambda": math.sqrt(lam2v) * input_scale,
                     "gamma": math.sqrt(gam2v) / disturbance_scale,
                     "gamma_scaled": math.sqrt(gam2v), "disturbance_scale": float(disturbance_scale),
                     "input_scale": float(input_scale),
                     "discount": a,
                     "margins": margins, "eig_Stilde_real": eigS.real, "eig_Stilde_imag": eigS.imag,
                     "spectral_abscissa": absc, "eig_R_inv_real": eigR.real,
                     "eig_R_inv_imag": eigR.imag},
        solver_status=sol.record.status,
        margin=float(margin),
        residuals=res,
        checks=rc.checks,
        model=model,
        matrices=dm,
        x_channel=x_channel,
    )
