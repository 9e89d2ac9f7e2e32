"""Sliding-mode observer for the actuator fault of the hydraulic slider (seed 000, section 3).

Seed: ``000_8930b98878fd397e.txt``, eqs. (9)-(50). One pure function,
:func:`design_hydraulic_smo`, takes the design model (9)

.. math::

    \\dot\\chi = \\Phi\\chi + \\Theta u + F f_a + \\zeta, \\qquad y = Y\\chi

as arrays and returns a rechecked :class:`HydraulicSMODesign`:

1. coordinate change (10): :math:`T_Y = [N^T;\\ Y]` with the columns of N an
   orthonormal basis of null(Y), so that :math:`Y T_Y^{-1} = [0\\ I_p]`;
2. LMIs (26) and (38) (cvxpy + Clarabel) for :math:`U_{11}, U_{12}, U_0` and
   :math:`Q = U_0\\bar\\Phi_0` (the paper's ":math:`\\Phi_0 = U_0^{-1}Q`");
3. coordinate change (15): :math:`T = [[I, U_{11}^{-1}U_{12}], [0, I]]`,
   which makes :math:`F_z = T T_Y F = [0; F_2]` (Lemma 1, eq. 27);
4. the injection gain k of (19) (:math:`k = \\|F_2\\|\\rho_a + \\eta`) for the
   runtime observer (18)-(19)/(46) and the reconstruction (50).

What was reconstructed (the seed text is a garbled PDF extraction)
-------------------------------------------------------------------
* LMI (26) as printed has a zero in block (3, 2), while its own derivation
  (37) has :math:`U_0^T` there (the :math:`T_2\\zeta = \\zeta_2` term of the
  :math:`\\xi_2` equation). We use (37)'s block. Block ordering, with
  m = n - p: :math:`[\\xi_1 (m), \\xi_2 (p), \\zeta_2 (p), \\Delta f_1 (m),
  \\Delta f_2 (p), \\zeta_1 (m), \\Delta f (p)]`:

  .. math::

     \\begin{bmatrix}
     \\varphi_{11} & * & * & * & * & * & * \\\\
     U_0\\Phi_{21} & \\varphi_{22} & * & * & * & * & * \\\\
     U_{12}^T & U_0 & -\\mu I_p & * & * & * & * \\\\
     U_{11} & 0 & 0 & -\\alpha_1 I_m & * & * & * \\\\
     U_{12}^T & 0 & 0 & 0 & -\\alpha_1 I_p & * & * \\\\
     U_{11} & 0 & 0 & 0 & 0 & -\\mu I_m & * \\\\
     0 & U_0 & 0 & 0 & 0 & 0 & -\\alpha_0 I_p
     \\end{bmatrix} \\preceq -\\epsilon I \\quad (26)/(37)

  :math:`\\varphi_{11} = \\mathrm{He}(U_{11}\\Phi_{11} + U_{12}\\Phi_{21}) +
  ((\\alpha_0+\\alpha_1)\\lambda^2 + 1) I_m` (= :math:`\\mathrm{He}(U_{11}
  \\bar\\Phi_{11})` by Lemma 1: :math:`\\bar\\Phi_{11} = \\Phi_{11} +
  U_{11}^{-1}U_{12}\\Phi_{21}`, :math:`\\bar\\Phi_{21} = \\Phi_{21}`),
  :math:`\\varphi_{22} = \\mathrm{He}(Q) + I_p`. The blocks are those of the
  T_Y coordinates; the paper's :math:`U_{11} = ZG_1, U_{12} = ZG_2`
  parametrisation of (25) is replaced by the equivalent linear equality, or
  by (38) (``eq25="lmi38"``, the paper's route).
* (38): :math:`[[\\mu_{38} I, U_{11}F_1 + U_{12}F_2], [*, \\mu_{38} I]] \\succeq 0`,
  minimised. The paper reuses the symbol :math:`\\mu` of (26); here it is
  ``mu38``. (38) is homogeneous in F, so F is normalised to unit norm in it.
* Bounds that are ours (the LMI is otherwise unbounded in Q): the
  eigenvalues of :math:`\\bar\\Phi_0` are confined by
  :math:`\\mathrm{He}(Q) \\preceq -2\\,\\mathrm{decay}\\,U_0` and
  :math:`[[\\sigma U_0, Q],[Q^T, \\sigma U_0]] \\succeq 0` with
  :math:`\\sigma` = ``phi0_max`` (so :math:`|\\lambda(\\bar\\Phi_0)| \\le \\sigma`).
* For n = p (every state measured, m = 0) the :math:`\\xi_1` blocks vanish,
  T_Y = Y and T = I: the observer is the output-injection SMO
  :math:`\\dot{\\hat y} = \\Phi y + \\Theta u - \\bar\\Phi_0(y - \\hat y) + v`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import null_space

from mjfault.errors import ConfigError, InfeasibleDesign
from mjfault.synthesis.common import (
    Design,
    LMIProblem,
    Recheck,
    lmi_design,
    pbh_detectable,
    pd_margin,
    solve_lmi,
    spectral_abscissa,
    sym,
)


def _as2d(name: str, M, rows: int | None = None, cols: int | None = None) -> np.ndarray:
    try:
        A = np.atleast_2d(np.asarray(M, dtype=float))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"design_hydraulic_smo: {name} is not a numeric matrix ({exc})") from None
    if A.ndim != 2 or not np.all(np.isfinite(A)):
        raise ConfigError(f"design_hydraulic_smo: {name} must be a finite 2-D matrix")
    if rows is not None and A.shape[0] != rows:
        raise ConfigError(f"design_hydraulic_smo: {name} has {A.shape[0]} rows; allowed: {rows}")
    if cols is not None and A.shape[1] != cols:
        raise ConfigError(f"design_hydraulic_smo: {name} has {A.shape[1]} columns; allowed: {cols}")
    return A


def _rank(M: np.ndarray) -> int:
    return int(np.linalg.matrix_rank(M, tol=1e-9 * max(1e-300, np.abs(M).max()) * max(M.shape)))


@dataclass(frozen=True, kw_only=True)
class HydraulicSMODesign(Design):
    """Gains and certificate of the SMO (18)-(19), (46), (50) of seed 000.

    gains (all in the z = T T_Y chi coordinates of (16)-(17)):
      ``Phi11b, Phi12b, Phi21b, Phi22b`` (blocks of Phi_z), ``Theta1b, Theta2b``,
      ``Phi0`` (the stable design matrix of (18)), ``U0``, ``F2`` (F_z = [0; F2]),
      ``F2pinv`` = (F2^T F2)^-1 F2^T of (47), ``k`` (1-array, eq. 19),
      ``Tc = T T_Y`` (chi -> z), ``Tcinv``.
    certificate: ``U11, U12, U0, Q, alpha0, alpha1, mu, mu38, U`` (= Tc^T Uz Tc, the
      Lyapunov matrix in chi coordinates, eq. 29), ``lambda``, ``Phi11b_abscissa``,
      ``Phi0_abscissa``, ``margin26``.
    residuals: ``eq25`` = ||U11 F1 + U12 F2|| / (||U11|| ||F||) and ``Fz1`` = ||F_z1|| / ||F||.
    """

    TY: np.ndarray
    T: np.ndarray
    n: int
    p: int
    r: int


@lmi_design
def design_hydraulic_smo(
    model,
    *,
    lipschitz: float | None = None,
    alpha0: float = 0.2,
    decay: float = 1.0,
    phi0_max: float = 1000.0,
    lmi_eps: float = 1e-3,
    margin: float = 0.01,
    eq25: str = "exact",
    rho_a: float = 0.05,
    eta: float | None = None,
    TY=None,
) -> HydraulicSMODesign:
    """Design the actuator-fault SMO of seed 000 section 3 (Theorem 1, eqs. 25, 26, 38).

    Parameters
    ----------
    model : the design model (9) (:class:`mjfault.design_models.hydraulic_slider.DesignModel`):
        its Phi, Theta, F, Y (n x n, n x q, n x r, p x n; p >= r, rank Y = p) and lipschitz.
    lipschitz : lambda of Assumption 3 (default the model's; paper: 0.5).
    alpha0 : fixed S-procedure scalar of (26) (paper: 0.2); alpha1 and mu are decision variables.
    decay, phi0_max : bounds on the eigenvalues of Phi0 (ours, see the module docstring).
    lmi_eps : strictness margin of (26) and the lower bound of U0, U11 (real margins
        instead of strict inequalities).
    margin : relative margin of the decay and disk bounds on Phi0 (He(Q) <= -2 decay
        (1 + margin) U0; the disk of radius (1 - margin) phi0_max), so that their numpy
        rechecks have room above the solver's accuracy.
    eq25 : ``"exact"`` imposes (25) U11 F1 + U12 F2 = 0 as an equality (what the paper's
        U11 = Z G1, U12 = Z G2 parametrisation does); ``"lmi38"`` minimises mu38 of (38)
        instead (the paper's stated route) with weight 1e3 against mu.
    rho_a : bound of |f_a| (delta_a of (14)); k = ||F2|| rho_a + eta (19), eta default
        0.1 ||F2|| rho_a.
    TY : optional coordinate change (10) to use instead of [N^T; Y] (its last p rows must
        equal Y).

    Raises ConfigError on malformed input, InfeasibleDesign when the structural
    conditions (rank(YF) = rank(F), detectability) fail, the solve fails, or the
    numpy recheck does not hold.
    """
    Phi, Theta, F, Y = model.Phi, model.Theta, model.F, model.Y
    lipschitz = model.lipschitz if lipschitz is None else lipschitz
    Phi = _as2d("Phi", Phi)
    n = Phi.shape[0]
    if Phi.shape != (n, n):
        raise ConfigError(f"design_hydraulic_smo: Phi is {Phi.shape}; allowed: square")
    Theta = _as2d("Theta", Theta, rows=n) if np.ndim(Theta) == 2 else _as2d(
        "Theta", np.reshape(Theta, (n, -1)), rows=n)
    F = _as2d("F", np.reshape(F, (n, -1)) if np.ndim(F) < 2 else F, rows=n)
    Y = _as2d("Y", Y, cols=n)
    p, r = Y.shape[0], F.shape[1]
    for name, v in (("lipschitz", lipschitz), ("alpha0", alpha0), ("decay", decay),
                    ("phi0_max", phi0_max), ("lmi_eps", lmi_eps), ("rho_a", rho_a)):
        if not (np.isfinite(v) and v > 0):
            raise ConfigError(f"design_hydraulic_smo: {name} = {v!r}; allowed: finite > 0")
    if not phi0_max > decay:
        raise ConfigError(f"design_hydraulic_smo: phi0_max = {phi0_max} must exceed decay = {decay}")
    if eq25 not in ("exact", "lmi38"):
        raise ConfigError(f"design_hydraulic_smo: eq25 = {eq25!r}; allowed: 'exact', 'lmi38'")
    if _rank(Y) < p or p > n:
        raise ConfigError(f"design_hydraulic_smo: Y ({p}x{n}) must have full row rank <= n")
    if _rank(F) < r:
        raise InfeasibleDesign("design_hydraulic_smo: F is not full column rank")
    if p < r or _rank(Y @ F) < r:
        raise InfeasibleDesign(
            f"design_hydraulic_smo: rank(YF) = {_rank(Y @ F)} < rank(F) = {r}: the fault is "
            "not seen at relative degree one (the SMO matching condition behind (13)/(25))"
        )
    ok, bad = pbh_detectable(Phi, Y)
    if not ok:
        raise InfeasibleDesign(f"design_hydraulic_smo: Assumption 1 fails, undetectable modes {bad}")
    m = n - p

    # --- (10) ---
    if TY is None:
        TY = np.vstack([null_space(Y).T, Y]) if m > 0 else Y.copy()
    else:
        TY = _as2d("TY", TY, rows=n, cols=n)
        if np.abs(TY[m:] - Y).max() > 1e-12 * max(1.0, np.abs(Y).max()):
            raise ConfigError("design_hydraulic_smo: the last p rows of TY must equal Y (eq. 10)")
    if _rank(TY) < n:
        raise ConfigError("design_hydraulic_smo: TY is singular (eq. 10 needs det TY != 0)")
    TYi = np.linalg.inv(TY)
    Pt = TY @ Phi @ TYi
    Ft = TY @ F
    Ph11, Ph12, Ph21, Ph22 = Pt[:m, :m], Pt[:m, m:], Pt[m:, :m], Pt[m:, m:]
    Fn = Ft / np.linalg.norm(Ft, 2)
    F1n, F2n = Fn[:m], Fn[m:]

    # --- LMI (26)/(37) and (38) ---
    Ip, Im = np.eye(p), np.eye(m)
    Zpp = np.zeros((p, p))
    where = "design_hydraulic_smo"

    def blocks(U11, U12, U0, Q, mu, alpha1, Z, He):
        """The block rows of (26)/(37) (cvxpy expressions or numpy arrays)."""
        if m == 0:
            return [[He(Q) + Ip, U0, U0], [U0, -mu * Ip, Zpp], [U0, Zpp, -alpha0 * Ip]]
        X11 = U11 @ Ph11 + U12 @ Ph21
        phi11 = He(X11) + ((alpha0 + alpha1) * lipschitz**2 + 1.0) * Im
        Zmp, Zpm, Zmm = Z((m, p)), Z((p, m)), Z((m, m))
        A21 = U0 @ Ph21
        return [
            [phi11, A21.T, U12, U11, U12, U11, Zmp],
            [A21, He(Q) + Ip, U0, Zpm, Zpp, Zpm, U0],
            [U12.T, U0, -mu * Ip, Zpm, Zpp, Zpm, Zpp],
            [U11, Zmp, Zmp, -alpha1 * Im, Zmp, Zmm, Zmp],
            [U12.T, Zpp, Zpp, Zpm, -alpha1 * Ip, Zpm, Zpp],
            [U11, Zmp, Zmp, Zmm, Zmp, -mu * Im, Zmp],
            [Zpm, U0, Zpp, Zpm, Zpp, Zpm, -alpha0 * Ip],
        ]

    def He(X):
        return X + X.T

    def build(cp):
        U0 = cp.Variable((p, p), symmetric=True)
        Q = cp.Variable((p, p))
        mu = cp.Variable(nonneg=True)
        U11 = cp.Variable((m, m), symmetric=True) if m else None
        U12 = cp.Variable((m, p)) if m else None
        alpha1 = cp.Variable(nonneg=True) if m else None
        cons = [U0 >> lmi_eps * Ip,
                He(Q) << -2.0 * decay * (1.0 + margin) * U0,
                cp.bmat([[phi0_max * U0, Q], [Q.T, phi0_max * U0]]) >> margin * phi0_max * U0_block(cp, U0)]
        L26 = cp.bmat(blocks(U11, U12, U0, Q, mu, alpha1, np.zeros, He))
        cons.append(L26 << -lmi_eps * np.eye(L26.shape[0]))
        objective = mu
        variables = {"U0": U0, "Q": Q, "mu": mu}
        if m > 0:
            cons.append(U11 >> lmi_eps * Im)
            E25 = U11 @ F1n + U12 @ F2n
            if eq25 == "exact":
                cons.append(E25 == 0)
            else:
                mu38 = cp.Variable(nonneg=True)
                cons.append(cp.bmat([[mu38 * Im, E25], [E25.T, mu38 * np.eye(r)]]) >> 0)
                objective = objective + 1e3 * mu38
                variables["mu38"] = mu38
            variables.update(U11=U11, U12=U12, alpha1=alpha1)
        return LMIProblem(objective, cons, variables)

    def U0_block(cp, U0):
        return cp.bmat([[U0, np.zeros((p, p))], [np.zeros((p, p)), U0]])

    sol = solve_lmi(where, "(26)/(38)", build)

    # --- numpy recheck on the recovered values ---
    U0v = sym(sol["U0"])
    Qv = sol["Q"]
    muv = float(sol["mu"])
    if m > 0:
        U11v = sym(sol["U11"])
        U12v = sol["U12"]
        a1 = float(sol["alpha1"])
        K = np.linalg.solve(U11v, U12v)
    else:
        U11v = np.zeros((0, 0))
        U12v = np.zeros((0, p))
        a1 = 0.0
        K = np.zeros((0, p))
    Phi0 = np.linalg.solve(U0v, Qv)
    rc = Recheck(where, sol)
    M26 = np.block(blocks(U11v, U12v, U0v, Qv, muv, a1, np.zeros, He))
    margin26 = rc.neg("LMI (26)", M26, lmi_eps)
    rc.pos("U0 > 0", U0v, lmi_eps)
    # He(Q) <= -2 decay (1 + margin) U0 and the disk: eig(Phi0) in the ring they define
    rc.neg("He(Q) <= -2 decay U0", He(Qv) + 2.0 * decay * U0v, 2.0 * decay * margin * pd_margin(U0v))
    rc.pos("|eig(Phi0)| <= phi0_max", np.block([[phi0_max * U0v, Qv], [Qv.T, phi0_max * U0v]]),
           margin * phi0_max * pd_margin(U0v))
    if m > 0:
        rc.pos("U11 > 0", U11v, lmi_eps)
    e25 = float(np.linalg.norm(U11v @ F1n + U12v @ F2n)) / max(1e-300, np.linalg.norm(U11v, 2)) \
        if m > 0 else 0.0
    mu38v = float(sol["mu38"]) if "mu38" in sol.values else None

    # --- (15) and the blocks of (16)-(17) ---
    T = np.block([[Im, K], [np.zeros((p, m)), Ip]])
    Tc = T @ TY
    Tci = np.linalg.inv(Tc)
    Pz = Tc @ Phi @ Tci
    Thz = Tc @ Theta
    Fz = Tc @ F
    fz1 = float(np.linalg.norm(Fz[:m])) / float(np.linalg.norm(F)) if m > 0 else 0.0
    if eq25 == "exact":
        rc.equal("eq. (25) U11 F1 + U12 F2 = 0", e25, 1.0)
    else:
        rc.fact("eq. (38): F_z1 small", -fz1, -1e-2)
    Phi11b = Pz[:m, :m]
    absc11 = spectral_abscissa(Phi11b) if m > 0 else -np.inf
    if m > 0:
        rc.fact("Phi11bar = Phi11 + U11^-1 U12 Phi21 Hurwitz (Lemma 1)", -absc11, 1e-9)
    absc0 = spectral_abscissa(Phi0)
    rc.fact("Phi0 decay rate", -absc0, decay, decay)
    F2 = Fz[m:]
    F2pinv = np.linalg.solve(F2.T @ F2, F2.T)
    nF2 = float(np.linalg.norm(F2, 2))
    eta_v = 0.1 * nF2 * rho_a if eta is None else float(eta)
    if not (np.isfinite(eta_v) and eta_v > 0):
        raise ConfigError(f"design_hydraulic_smo: eta = {eta!r}; allowed: finite > 0 or None")
    k = nF2 * rho_a + eta_v
    Uz = np.block([[U11v, np.zeros((m, p))], [np.zeros((p, m)), U0v]])
    Uchi = Tc.T @ Uz @ Tc
    return HydraulicSMODesign(
        gains={"Phi11b": Phi11b, "Phi12b": Pz[:m, m:], "Phi21b": Pz[m:, :m],
               "Phi22b": Pz[m:, m:], "Theta1b": Thz[:m], "Theta2b": Thz[m:], "Phi0": Phi0,
               "U0": U0v, "F2": F2, "F2pinv": F2pinv, "k": np.array([k]), "Tc": Tc,
               "Tcinv": Tci},
        certificate={"U11": U11v, "U12": U12v, "U0": U0v, "Q": Qv, "alpha0": float(alpha0),
                     "alpha1": a1, "mu": muv,
                     "mu38": mu38v if mu38v is not None else e25,
                     "U": Uchi, "lambda": float(lipschitz), "Phi11b_abscissa": absc11,
                     "Phi0_abscissa": absc0, "margin26": margin26},
        solver_status=sol.record.status,
        margin=margin26,
        checks=rc.checks,
        residuals={"eq25": e25, "Fz1": fz1},
        TY=TY, T=T, n=n, p=p, r=r,
    )


def check_printed_smo(TY, Phi, F, U11, U12, U0, Phi0) -> dict[str, float]:
    """Numbers that say how far the paper's printed SMO gains are from (25)-(26).

    The printed T_Y of section 6.2.1 is singular (row 1 = -0.707 (row 2 + row 3)):
    that raises InfeasibleDesign; [-0.707, 0, 0.707] (the unit null vector of Y =
    [[1, 0, 1], [0, 1, 0]], which the other two rows define) is what it must have been.
    Returns the relative residual of (25) ``eq25``, the spectral abscissae of
    Phi11bar = Phi11 + U11^-1 U12 Phi21 and of Phi0, and min eig of U0 (all in the
    printed T_Y coordinates).
    """
    TY = np.asarray(TY, float)
    det = float(np.linalg.det(TY))
    if abs(det) < 1e-9:
        raise InfeasibleDesign(f"check_printed_smo: T_Y is singular (det = {det:.2e}); eq. (10) "
                               "needs det T_Y != 0", residual=abs(det))
    Pt = TY @ np.asarray(Phi, float) @ np.linalg.inv(TY)
    Ft = TY @ np.asarray(F, float).reshape(TY.shape[0], -1)
    U11 = np.atleast_2d(U11)
    U12 = np.atleast_2d(U12)
    m = U11.shape[0]
    e25 = float(np.linalg.norm(U11 @ Ft[:m] + U12 @ Ft[m:]) /
                (np.linalg.norm(U11, 2) * np.linalg.norm(Ft)))
    P11b = Pt[:m, :m] + np.linalg.solve(U11, U12) @ Pt[m:, :m]
    return {"eq25": e25, "Phi11b_abscissa": spectral_abscissa(P11b),
            "Phi0_abscissa": spectral_abscissa(np.asarray(Phi0, float)),
            "U0_min_eig": pd_margin(np.asarray(U0, float))}
