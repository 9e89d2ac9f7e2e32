"""Four-wheel-steering actuator-fault H-infinity observer of seed 002 (design model + LMIs).

Seed: ``002_836f6228d3cfd55a.txt`` (Wang, Wang, Zhang, Han: actuator fault diagnosis of an
uncertain 4WS vehicle with an H-infinity observer). Everything here runs at design time
(cvxpy + Clarabel); the runtime observer is :class:`mjfault.observers.car_4ws.Car4WSObserver`.

Design model (eqs. 4, 5, 10-13)
-------------------------------
State :math:`x = [\\omega_r, \\beta]^T` (yaw rate in rad/s, side slip in rad -- the paper's
order), input :math:`u = [\\delta_1, \\delta_2]^T` (front, rear steering, rad), actuator fault
:math:`f_a = [f_{af}, f_{ar}]^T` added to the steering (12):

.. math::

    \\dot x = (A + \\Delta A)x + (B + \\Delta B)(u + f_a) + \\tilde G d + \\tilde\\varphi(x),
    \\qquad y = Cx \\quad (13)

    A = \\begin{bmatrix} \\frac{a^2k_1 + b^2k_2}{v_xI_z} & \\frac{ak_1 - bk_2}{I_z} \\\\
        \\frac{ak_1 - bk_2}{mv_x^2} - 1 & \\frac{k_1 + k_2}{mv_x}\\end{bmatrix},\\quad
    B = \\begin{bmatrix} -\\frac{ak_1}{I_z} & \\frac{bk_2}{I_z} \\\\
        -\\frac{k_1}{mv_x} & -\\frac{k_2}{mv_x}\\end{bmatrix},\\quad C = I_2 \\quad (11)

with the paper's (negative) tire stiffnesses :math:`k_i = -c_i`. The tire law (4)
:math:`F_{Yi} = (k_i + \\sigma N k_i)\\alpha_i` gives :math:`\\Delta A = D_1 F E_1`,
:math:`\\Delta B = D_2 F E_2`, :math:`F = \\sigma I` (:math:`|\\sigma| \\le 1`), where
:math:`D_1 = N(A - A_0)`, :math:`A_0 = [[0, 0], [-1, 0]]` (the kinematic -1 carries no
stiffness), :math:`D_2 = NB`, :math:`E_1 = E_2 = I`. *N* is the relative amplitude of the
stiffness deviation, *sigma* its normalised, possibly time-varying value: the true
stiffness is :math:`k_i(1 + \\sigma N)`. Section 4 uses sigma = N = 0.25 (stiffness
+6.25 %; the design covers +-25 %).

Reconstructed numbers (the seed prints no stiffness)
----------------------------------------------------
The printed section-4.1 matrices (A-bar of (15) at 120 km/h) fix them exactly:
:math:`B_{11} = -ak_1/I_z = 56.5705` gives :math:`c_1 = 84\\,800` N/rad and
:math:`B_{12} = bk_2/I_z = -147.6875` gives :math:`c_2 = 144\\,000` N/rad; with these every
other printed entry (A at 120 and at 80 km/h, B at 80 km/h) is reproduced to the 4
printed decimals (``tests/test_car_4ws_observer.py`` checks it). The slippery-road
matrices of section 4.2 use the *same* stiffness: the paper's mu = 0.5 only changes the
speed (80 km/h) in its design model; mu acts in CarSim's tire model only. Hence
:func:`paper_4ws_model` records mu and ignores it (pass ``k1``, ``k2`` to scale the
stiffness). The matrices themselves come from
:func:`mjfault.design_models.car_4ws.design_model_4ws` (one source for the vehicle numbers);
this module keeps only the paper's printed constants for comparison.

Garbled or inconsistent in the seed, and what is used
-----------------------------------------------------
* The printed :math:`\\bar B` has 3 rows and :math:`\\bar C` is labelled ``[C 0]`` but printed
  as :math:`I_4`; the printed L1, L2 are 4 x 4, so the paper's simulation used
  :math:`\\bar C = I_4` of (14): it measures the faults themselves. ``measured=
  "paper_identity"`` reproduces that; the default ``"yaw_side_slip"`` uses
  :math:`\\bar C = [C\\ 0]` (only yaw rate and side slip). (:math:`\\bar A, \\bar C`) is then
  observable because B is invertible (PBH at s = 0: :math:`[-A, -B; C, 0]` has full rank
  iff det B != 0); :func:`design_4ws_observer` checks it.
* Lipschitz constant: :math:`\\tilde\\varphi = [0.1\\sin x_2, 0.8\\sin x_2]^T` has
  :math:`\\varepsilon = \\sqrt{0.1^2 + 0.8^2} = 0.806`, not the printed
  :math:`\\varepsilon_1 = \\varepsilon_2 = 0.3`; 0.806 is the default (``lipschitz=0.3``
  reproduces the paper's figure).
* :math:`\\tilde G` is not printed. The figures are in degrees and the model is linear but
  for :math:`\\tilde\\varphi` (which is unit-invariant to first order), so d = 0.02 sin(0.5 t)
  is read in degree units on both state equations: :math:`\\tilde G = (\\pi/180)[1, 1]^T` in
  SI. Read in rad, it would be the fault-equivalent :math:`B^{-1}\\tilde G d`
  = [0.36, 0.13] deg -- bigger than half the faults of section 4.1 (0.6, 0.35 deg), and,
  B being invertible, no observer could tell it from a fault.
* :math:`\\Delta\\bar A = \\bar D_1F\\bar E_1` with :math:`\\bar E_1 = [E_1\\ 0]` drops the
  :math:`\\Delta B` block of :math:`\\Delta\\bar A = [[\\Delta A, \\Delta B], [0, 0]]`; kept as
  printed (the dropped :math:`\\Delta B f_a` is 6.25 % of the fault and is absorbed into
  :math:`\\hat f_a`, see below).
* (27) is infeasible for the augmented system as stated: the fault states are
  uncontrollable modes at 0 of (:math:`\\bar A, \\bar B`) (:math:`v = [0; w]` is a left
  eigenvector with :math:`v^T\\bar B = 0`), so with :math:`Y = Q^{-1}`,
  :math:`v^T(Y\\Omega_6Y)v = \\alpha_5^{-1}\\|w\\|^2 + \\ldots > 0`. Also its
  :math:`-2\\gamma Q\\bar B\\bar B^TQ` term is written as a Schur block with the positive
  diagonal :math:`1/(2\\gamma)I`, which is not a Schur complement. We solve (27) on the
  controllable part (x only) in :math:`Y = Q_x^{-1}` (exact congruence, then Schur), so
  :math:`M = \\gamma B^TQ_x` (23) acts on :math:`\\hat x` and :math:`\\bar M = [M\\ 0]`;
  :math:`\\bar Q = \\mathrm{diag}(Q_x, 0)` enters (26) through its :math:`Q\\bar B` terms.
* (26): :math:`\\Omega_1`'s :math:`\\alpha_1\\varepsilon_1^2 I` is used on the x block only
  (:math:`\\tilde\\varphi` depends on x only). The scalars :math:`\\alpha_1, \\alpha_2` and
  :math:`\\lambda^2` are decision variables; the others are shared with (27) and fixed there.
  Ours: a decay rate :math:`2\\kappa P` (the paper has none: without it the LMI admits
  arbitrarily slow observers), :math:`P \\succeq I` and :math:`\\|X\\| \\le k_{max}` (so
  :math:`\\|L\\| \\le k_{max}`).

What no observer can remove (measured in the tests)
---------------------------------------------------
B is invertible, so every term of the x equation is matched: at low frequency
:math:`\\hat f_a \\to f_a + B^{-1}(\\Delta Ax + \\Delta B(u + f_a) + \\tilde Gd)`, i.e.
:math:`\\hat f_a - f_a \\approx -\\sigma N\\alpha + B^{-1}\\tilde G d` with
:math:`\\alpha` the axle slip angles (5): the stiffness uncertainty reads as a fault of
6.25 % of the slip angle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mjfault.errors import ConfigError, InfeasibleDesign
from mjfault.design_models.car_4ws import FourWheelSteeringDesignModel, design_model_4ws
from mjfault.synthesis.common import (
    Design,
    LMIProblem,
    Recheck,
    lmi_design,
    lmi_margin,
    pbh_detectable,
    pd_margin,
    solve_lmi,
    spectral_abscissa,
    sym,
)


# --- as printed in section 4 (rows: omega_r, beta, f_af, f_ar) ---
PAPER_ABAR_DRY = np.array([[-8.6449, 91.1170, 56.5705, -147.6875],
                           [-0.9020, -5.3878, 1.9969, 3.3909],
                           [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
PAPER_ABAR_WET = np.array([[-12.9674, 91.1170, 56.5705, -147.6875],
                           [-0.7794, -8.0816, 2.9953, 5.0863],
                           [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
# eq. (57), 120 km/h; the (2, 3) entry is printed "1" (B21 / 2 = 0.998 by the pattern).
PAPER_L1 = np.array([[4900.62, 916.11, 28.29, -73.84],
                     [770.95, 2638.15, 1.0, 1.70],
                     [0.92, -0.19, 151.72, 0.0],
                     [-2.45, 0.76, 0.0, 151.72]])
# eq. (58), 80 km/h
PAPER_L2 = np.array([[3613.92, 273.34, 28.29, -73.84],
                     [143.33, 1321.94, 1.50, 2.55],
                     [0.94, 0.083, 119.23, 0.0],
                     [-2.47, 0.46, 0.0, 119.23]])

MEASURED = ("yaw_side_slip", "paper_identity")
STATE_NAMES = ("yaw_rate", "side_slip")
FAULT_NAMES = ("f_front", "f_rear")


def paper_4ws_model(speed_kmh: float, mu: float, **options) -> FourWheelSteeringDesignModel:
    """Seed 002's design model at the paper's operating point (speed in km/h, as printed):
    :func:`mjfault.design_models.car_4ws.design_model_4ws` at ``speed_kmh / 3.6`` m/s.

    The paper's two: ``(120, 0.85)`` ordinary road (section 4.1) and ``(80, 0.5)``
    slippery road (section 4.2). ``options``: design_model_4ws's keywords (N, k1, k2,
    sigma, lipschitz, G_tilde, phi_gains, disturbance_amplitude, disturbance_frequency).
    """
    if isinstance(speed_kmh, bool) or not isinstance(speed_kmh, (int, float)) or not (
            math.isfinite(speed_kmh) and speed_kmh > 0):
        raise ConfigError(f"paper_4ws_model: speed_kmh = {speed_kmh!r}; allowed: finite > 0")
    allowed = {"N", "k1", "k2", "sigma", "lipschitz", "G_tilde", "phi_gains", "disturbance_amplitude",
               "disturbance_frequency", "vehicle"}
    bad = sorted(set(options) - allowed)
    if bad:
        raise ConfigError(f"paper_4ws_model: unknown parameter(s) {bad}; allowed: {sorted(allowed)}")
    return design_model_4ws(speed_kmh / 3.6, mu=mu, **options)


@dataclass(frozen=True)
class Augmented4WS:
    """The augmented system (14)-(15): xbar = [omega_r, beta, f_af, f_ar].

    ``Abar, Bbar, Cbar, D1bar = [D1; 0], D2bar = [D2; 0], E1bar = [E1 0], E2, G = [G~; 0]``
    and ``measured`` (which Cbar).
    """

    Abar: np.ndarray
    Bbar: np.ndarray
    Cbar: np.ndarray
    D1bar: np.ndarray
    D2bar: np.ndarray
    E1bar: np.ndarray
    E2: np.ndarray
    G: np.ndarray
    measured: str


def augmented_4ws(model: FourWheelSteeringDesignModel, measured: str = "yaw_side_slip") -> Augmented4WS:
    """Matrices of (15). ``measured``: ``"yaw_side_slip"`` (Cbar = [C 0]) or
    ``"paper_identity"`` (Cbar = I_4, the paper's simulation)."""
    if measured not in MEASURED:
        raise ConfigError(f"augmented_4ws: measured = {measured!r}; allowed: {MEASURED}")
    Cbar = model.C_bar if measured == "yaw_side_slip" else model.C_bar_paper
    return Augmented4WS(Abar=model.A_bar.copy(), Bbar=model.B_bar.copy(), Cbar=Cbar.copy(),
                        D1bar=model.D1_bar.copy(), D2bar=model.D2_bar.copy(),
                        E1bar=model.E1_bar.copy(), E2=model.E2.copy(), G=model.G_bar,
                        measured=measured)


@dataclass(frozen=True, kw_only=True)
class Car4WSDesign(Design):
    """Gains and certificate of the seed-002 observer (18) and feedback (23).

    gains: ``L`` (4 x p, eq. 18), ``M`` (2 x 2 on xhat, eq. 23), ``Mbar`` = [M 0] (2 x 4),
      ``Abar, Bbar, Cbar`` (of (15) as used), ``phi_coeffs`` (2,) (the design model's ``phi_gains``).
    certificate: ``P`` (4x4), ``X`` (= P L), ``Qx`` (2x2), ``Y`` (= Qx^-1), ``gamma``,
      ``alphas`` (9,), ``lambda_obs``, ``lambda_ctrl``, ``lambda`` (max of both),
      ``decay_rate``, ``lipschitz``, ``margin26``, ``margin27``, ``eig_obs``
      (eig(Abar - L Cbar)), ``eig_ctrl`` (eig(A - B M)), ``observability_rank``.
    measured: ``"yaw_side_slip"`` or ``"paper_identity"``; p: number of measurements.
    """

    measured: str
    p: int
    speed_kmh: float
    mu: float


def _pos(name, v):
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        raise ConfigError(f"design_4ws_observer: {name} = {v!r}; allowed: finite > 0")
    return float(v)


def observability_rank(Abar: np.ndarray, Cbar: np.ndarray) -> int:
    """Rank of the observability matrix [C; CA; CA^2; CA^3] (scaled by its largest entry)."""
    n = Abar.shape[0]
    blocks = [Cbar]
    for _ in range(n - 1):
        blocks.append(blocks[-1] @ Abar)
    O = np.vstack(blocks)
    # row-normalise: the powers of Abar differ by orders of magnitude
    O = O / np.maximum(np.linalg.norm(O, axis=1, keepdims=True), 1e-300)
    return int(np.linalg.matrix_rank(O, tol=1e-9))


def _ctrl_parts(model, gamma, al):
    """Constant and weight terms of the congruence-transformed (27) on the x subsystem."""
    a1, a2, a3, a4, a5, a6, a7, a8, a9 = al
    C = model.C
    D1, D2, E1, E2 = model.D1, model.D2, model.E1, model.E2
    eps2 = model.lipschitz
    # coefficient of -Q B B^T Q in Omega_4 (47) with E2 = I: 2 gamma - (a4 + a7) gamma - gamma/a9
    if not np.allclose(E2, np.eye(2)):
        raise ConfigError("design_4ws_observer: E2 must be I (eq. 11)")
    c = gamma * (2.0 - a4 - a7 - 1.0 / a9)
    const = np.eye(2) / a5 + D1 @ D1.T / a6 + gamma * (1.0 / a7 + 1.0 / a8) * D2 @ D2.T
    W = (a3 + a6) * E1.T @ E1 + a5 * eps2**2 * np.eye(2) + C.T @ C
    return c, const, W


@lmi_design
def design_4ws_observer(
    model: FourWheelSteeringDesignModel,
    *,
    measured: str = "yaw_side_slip",
    gamma: float = 0.01,
    alphas=(1.0, 1.0, 1.0, 0.25, 3.0, 3.0, 0.25, 1.0, 2.0),
    lambda_max: float = 1.0,
    decay_rate: float = 40.0,
    gain_bound: float = 2.0e4,
    p_min: float | None = None,
    y_min: float = 1e-9,
    margin: float = 1e-2,
    margin26: float = 1e-2,
    tie_weight: float = 1e-3,
    disturbance_scale: float = 100.0,
) -> Car4WSDesign:
    """LMIs (27) then (26) of seed 002 (Theorem 1), reconstructed as in the module docstring.

    Parameters
    ----------
    model : :func:`paper_4ws_model` output.
    measured : ``"yaw_side_slip"`` (default, Cbar = [C 0]) or ``"paper_identity"``
        (Cbar = I_4: the faults are measured, as the paper's section-4 simulation does).
    gamma : the scalar of M = gamma B^T Q (Theorem 1); not printed.
    alphas : alpha_1 ... alpha_9 of (31)-(43). alpha_1, alpha_2 are re-optimised in (26);
        alpha_3 ... alpha_9 are fixed (they couple (26) and (27)). Not printed; the default
        keeps the Q B B^T Q coefficient of (47), gamma (2 - a4 - a7 - 1/a9), positive.
    decay_rate : kappa of the 2 kappa P term added to (26) (ours): eig(Abar - L Cbar)
        real parts <= -kappa.
    gain_bound, p_min : P >= p_min I and ||X|| <= gain_bound (ours), so
        ||L|| <= gain_bound / p_min. p_min default: 1e-3 for ``yaw_side_slip`` ((26) is
        infeasible with P >= I at decay 40), 1.0 for ``paper_identity`` (smaller values
        give eigenvalues down to -1e6 for no benefit).
    lambda_max : the H-infinity level (27) is solved at; (27)'s objective (ours) is the
        smallest feedback gain: max t with Y = Qx^-1 >= t I, so ||M|| <= gamma ||B|| / t
        (the minimum-lambda solution has a closed-loop pole near -1e3 rad/s, unstable when
        sampled at 10 ms). The attained lambda_ctrl is reported.
    y_min : lower bound on t.
    margin, margin26 : every inequality is imposed with a margin ((27) <= -margin I,
        (26) <= -margin26 I, P >= (1 + margin) p_min I, ||X|| <= (1 - margin) gain_bound),
        so that the numpy rechecks have room above the solver's accuracy at the scale of
        each matrix ((26)'s is ~6e2).
    tie_weight : weight of tr Y in (27) and of tr P / p_min + ||X||_F / gain_bound in (26)
        (ours): the objectives max t and min lambda_obs alone do not fix Y, P, X. Even so
        (26) stays ill-conditioned (gains of 1e6 beside P entries of 1e-3): L agrees to
        ~5 % across Clarabel's tolerances and 1e-9 perturbations (measured), which moves
        the scenario metrics by less than their tolerances (tests/test_design_portability.py).
    disturbance_scale : d enters (26) in units of 1/disturbance_scale (lambda_obs^2 of
        order one in the solve); lambda_obs is reported per unit of d.

    Returns a :class:`Car4WSDesign`; raises ConfigError on bad input and InfeasibleDesign
    (with the residual) when a solve fails or a numpy recheck does not hold.
    """
    if not isinstance(model, FourWheelSteeringDesignModel):
        raise ConfigError(f"design_4ws_observer: model is {type(model).__name__}; allowed: "
                          "FourWheelSteeringDesignModel (mjfault.design_models.car_4ws.design_model_4ws)")
    if measured not in MEASURED:
        raise ConfigError(f"design_4ws_observer: measured = {measured!r}; allowed: {MEASURED}")
    gamma = _pos("gamma", gamma)
    decay_rate = _pos("decay_rate", decay_rate)
    lambda_max = _pos("lambda_max", lambda_max)
    gain_bound = _pos("gain_bound", gain_bound)
    if p_min is None:
        p_min = 1e-3 if measured == "yaw_side_slip" else 1.0
    p_min = _pos("p_min", p_min)
    y_min = _pos("y_min", y_min)
    margin = _pos("margin", margin)
    margin26 = _pos("margin26", margin26)
    tie_weight = _pos("tie_weight", tie_weight)
    disturbance_scale = _pos("disturbance_scale", disturbance_scale)
    al = tuple(float(a) for a in np.ravel(alphas))
    if len(al) != 9 or not all(math.isfinite(a) and a > 0 for a in al):
        raise ConfigError(f"design_4ws_observer: alphas = {alphas!r}; allowed: 9 finite > 0")
    c, const, W = _ctrl_parts(model, gamma, al)
    if c <= 0:
        raise ConfigError(f"design_4ws_observer: gamma (2 - alpha4 - alpha7 - 1/alpha9) = {c:.3g}"
                          " <= 0: the feedback term of (47) would not be stabilising")
    aug = augmented_4ws(model, measured)
    Abar, Cbar, G = aug.Abar, aug.Cbar, aug.G
    n, p = 4, Cbar.shape[0]
    Z = np.zeros
    # observability (PBH at every eigenvalue, and the rank of the observability matrix)
    det_B = float(np.linalg.det(model.B))
    orank = observability_rank(Abar, Cbar)
    ok, bad = pbh_detectable(Abar, Cbar)
    if not ok or orank < n:
        raise InfeasibleDesign(f"design_4ws_observer: (Abar, Cbar) not observable (rank {orank},"
                               f" det B = {det_B:.3g}, undetectable {bad})", residual=float(orank))

    A, B, Gt = model.A, model.B, model.G_tilde
    Wh = np.linalg.cholesky(W).T  # W = Wh^T Wh

    # ---- (27) on the x subsystem, in Y = Qx^-1 ----
    # Y Omega_6 Y = A Y + Y A^T - c B B^T + K0 + Y W Y + (2 / lambda^2) G~ G~^T < 0 (exact
    # congruence of (54) restricted to x), Schur on Y W Y. Objective (ours): the smallest
    # feedback gain, max t with Y >= t I (||M|| <= gamma ||B|| / t), at lambda = lambda_max;
    # the attained lambda_ctrl is computed in closed form afterwards.
    where = "design_4ws_observer"
    rc = Recheck(where)

    def l27(Y, bmat):
        top = A @ Y + Y @ A.T - c * (B @ B.T) + const + (2.0 / lambda_max**2) * (Gt @ Gt.T)
        return bmat([[top, Y @ Wh.T], [Wh @ Y, -np.eye(2)]])

    def build27(cp):
        Yv = cp.Variable((2, 2), symmetric=True)
        tv = cp.Variable()
        L27 = l27(Yv, cp.bmat)
        cons = [Yv >> tv * np.eye(2), tv >= y_min, 0.5 * (L27 + L27.T) << -margin * np.eye(4)]
        # max t fixes the smallest eigenvalue of Y only; the trace term (ours) fixes Y
        return LMIProblem(-tv - tie_weight * cp.trace(Yv), cons, {"Y": Yv, "t": tv})

    try:
        s27 = solve_lmi(where, "(27)", build27)
    except InfeasibleDesign as exc:
        raise InfeasibleDesign(f"{exc} (gamma {gamma}, alphas {al})", residual=exc.residual) from None
    rc.include(s27)
    Yx = sym(s27["Y"])
    rc.neg("LMI (27) (Schur form, solved)", l27(Yx, np.block), margin)
    rc.fact("Y >= y_min I", pd_margin(Yx), y_min * (1.0 - 1e-6), y_min)
    Qx = np.linalg.inv(Yx)
    Qx = 0.5 * (Qx + Qx.T)
    M = gamma * B.T @ Qx
    # recheck (27): Omega_6 (54) in Q coordinates, before the congruence
    a1, a2, a3, a4, a5, a6, a7, a8, a9 = al
    D1, D2 = model.D1, model.D2
    QB = Qx @ B
    eps = model.lipschitz
    Om6_0 = (A.T @ Qx + Qx @ A - 2 * gamma * QB @ QB.T + (a3 + a6) * np.eye(2)
             + (a4 + a7) * gamma * QB @ QB.T + a5 * eps**2 * np.eye(2) + Qx @ Qx / a5
             + Qx @ D1 @ D1.T @ Qx / a6 + gamma * (1 / a7 + 1 / a8) * Qx @ D2 @ D2.T @ Qx
             + gamma / a9 * QB @ QB.T + model.C.T @ model.C)
    QG = Qx @ Gt
    # smallest lambda with Om6_0 + (2 / lambda^2) QG QG^T < 0 (Om6_0 < 0 checked below)
    tcv = 2.0 * float((QG.T @ np.linalg.solve(-Om6_0, QG))[0, 0]) if lmi_margin(Om6_0) > 0 else math.inf
    lam_c = math.sqrt(tcv) * (1.0 + 1e-6)
    m27 = lmi_margin(Om6_0 + 2.0 / lambda_max**2 * QG @ QG.T)
    # the Schur form's margin implies this one is positive (congruence by Q)
    rc.fact("LMI (27) as Omega_6 (54) in Q", m27, 0.0)
    rc.fact("Q > 0", pd_margin(Qx), 0.0)
    eig_ctrl = np.linalg.eigvals(A - B @ M)

    # ---- (26) for P, X given Qbar = diag(Qx, 0) ----
    Qbar = np.zeros((n, n))
    Qbar[:2, :2] = Qx
    QBb = Qbar @ aug.Bbar  # n x 2
    KQ = gamma * QBb @ aug.E2.T @ aug.E2 @ QBb.T  # gamma Q Bbar E2^T E2 Bbar^T Q
    KB = gamma * QBb @ QBb.T
    Pi_x = np.diag([1.0, 1.0, 0.0, 0.0])
    D1b, D2b = aug.D1bar, aug.D2bar
    nd1, nd2, ng = D1b.shape[1], D2b.shape[1], G.shape[1]
    I = np.eye
    # d in units of 1/disturbance_scale: lambda_obs^2 of order one in the solve (else the
    # margin of its -lambda^2/2 block would bound lambda_obs from below)
    Gs = G * disturbance_scale

    def l26(P, X, v1, v2, to, bmat):
        PA = P @ Abar - X @ Cbar
        Om1 = PA + PA.T + 2 * decay_rate * P + v1 * eps**2 * Pi_x + (v2 + a8) * KQ + a9 * KB
        return bmat([
            [Om1, P, P @ D2b, P @ D2b, P @ D1b, P @ Gs],
            [P, -v1 * I(n), Z((n, nd2)), Z((n, nd2)), Z((n, nd1)), Z((n, ng))],
            [(P @ D2b).T, Z((nd2, n)), -(v2 / gamma) * I(nd2), Z((nd2, nd2)), Z((nd2, nd1)),
             Z((nd2, ng))],
            [(P @ D2b).T, Z((nd2, n)), Z((nd2, nd2)), -(a4 / gamma) * I(nd2), Z((nd2, nd1)),
             Z((nd2, ng))],
            [(P @ D1b).T, Z((nd1, n)), Z((nd1, nd2)), Z((nd1, nd2)), -a3 * I(nd1), Z((nd1, ng))],
            [(P @ Gs).T, Z((ng, n)), Z((ng, nd2)), Z((ng, nd2)), Z((ng, nd1)), -0.5 * to * I(ng)],
        ])

    def build26(cp):
        # variables of order one: P = p_min Pt, X = gain_bound Xt (a change of variables;
        # a solver's residuals are relative to its variables' size)
        Pt = cp.Variable((n, n), symmetric=True)
        Xt = cp.Variable((n, p))
        v1 = cp.Variable(nonneg=True)  # alpha_1
        v2 = cp.Variable(nonneg=True)  # alpha_2
        to = cp.Variable(nonneg=True)  # lambda_obs^2
        P, X = p_min * Pt, gain_bound * Xt
        L26 = l26(P, X, v1, v2, to, cp.bmat)
        L26 = 0.5 * (L26 + L26.T)
        nl = L26.shape[0]
        cons = [Pt >> (1.0 + margin) * I(n), L26 << -margin26 * I(nl),
                cp.bmat([[I(n), Xt], [Xt.T, I(p)]]) >> margin * I(n + p)]
        # lambda_obs^2 alone leaves P and X (so L = P^-1 X) on a flat face; the trace and
        # norm terms (ours) fix them
        objective = to + tie_weight * (cp.trace(Pt) + cp.norm(Xt, "fro"))
        return LMIProblem(objective, cons, {"Pt": Pt, "Xt": Xt, "v1": v1, "v2": v2, "to": to})

    try:
        s26 = solve_lmi(where, "(26)", build26)
    except InfeasibleDesign as exc:
        raise InfeasibleDesign(f"{exc} (decay_rate {decay_rate}, gain_bound {gain_bound})",
                               residual=exc.residual) from None
    rc.include(s26)
    Pv = p_min * sym(s26["Pt"])
    Xv = gain_bound * s26["Xt"]
    L = np.linalg.solve(Pv, Xv)
    v1v, v2v, tov = float(s26["v1"]), float(s26["v2"]), float(s26["to"])
    rc.neg("LMI (26) (Schur form, solved)", l26(Pv, Xv, v1v, v2v, tov, np.block), margin26)
    rc.pos("P >= p_min I", Pv / p_min, margin, bound=1.0)
    Xt = Xv / gain_bound
    rc.pos("||X|| <= gain_bound", np.block([[I(n), Xt], [Xt.T, I(p)]]), margin)
    # recheck (26) as Omega_5 (53) with the decay term, no Schur complement
    Ae = Abar - L @ Cbar
    Om5 = (Pv @ Ae + Ae.T @ Pv + 2 * decay_rate * Pv + v1v * eps**2 * Pi_x + Pv @ Pv / v1v
           + (v2v + a8) * KQ + a9 * KB + gamma * (1 / v2v + 1 / a4) * Pv @ D2b @ D2b.T @ Pv
           + Pv @ D1b @ D1b.T @ Pv / a3 + 2.0 / tov * Pv @ Gs @ Gs.T @ Pv)
    m26 = rc.fact("LMI (26) as Omega_5 (53)", lmi_margin(Om5), 0.0)
    eig_obs = np.linalg.eigvals(Ae)
    absc = spectral_abscissa(Ae)
    rc.fact("decay rate of Abar - L Cbar", -absc, decay_rate, decay_rate)
    lam_o = math.sqrt(tov) / disturbance_scale
    Mbar = np.hstack([M, np.zeros((2, 2))])
    alphas_out = np.array([v1v, v2v, a3, a4, a5, a6, a7, a8, a9])
    return Car4WSDesign(
        gains={"L": L, "M": M, "Mbar": Mbar, "Abar": Abar, "Bbar": aug.Bbar, "Cbar": Cbar,
               "phi_coeffs": np.asarray(model.phi_gains, float)},
        certificate={"P": Pv, "X": Xv, "Qx": Qx, "Y": Yx, "gamma": gamma, "alphas": alphas_out,
                     "lambda_obs": lam_o, "lambda_ctrl": lam_c, "lambda": max(lam_o, lam_c),
                     "decay_rate": decay_rate, "lipschitz": float(eps), "margin26": m26,
                     "margin27": m27, "eig_obs": eig_obs, "eig_ctrl": eig_ctrl,
                     "observability_rank": float(orank), "spectral_abscissa": absc},
        solver_status=s26.record.status,
        margin=min(m26, m27),
        checks=rc.checks,
        residuals={"L_solve": float(np.linalg.norm(Pv @ L - Xv) / max(1.0, np.linalg.norm(Xv))),
                   "det_B": det_B},
        measured=measured, p=p, speed_kmh=model.speed_kmh, mu=model.mu,
    )


def compare_with_paper(design: Car4WSDesign) -> dict:
    """Our L next to the paper's L1 (120 km/h) / L2 (80 km/h) (only for ``paper_identity``;
    with Cbar = [C 0] L is 4 x 2 and has no printed counterpart).

    Returns eig(Abar - L_paper I4), eig(Abar - L_ours Cbar), the printed L and ours.
    """
    Lp = PAPER_L1 if design.speed_kmh >= 100 else PAPER_L2
    Abar = design.gains["Abar"]
    out = {"L_paper": Lp, "L_ours": design.gains["L"],
           "eig_paper": np.linalg.eigvals(Abar - Lp),
           "eig_ours": design.certificate["eig_obs"]}
    return out
