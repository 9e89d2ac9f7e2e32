"""Unknown-input observer for the position/velocity sensor faults (seed 000, section 4).

Seed: ``000_8930b98878fd397e.txt``, eqs. (51)-(80), steps 1-5. The design model (51)

.. math::

    \\dot\\chi = \\Phi\\chi + \\Theta u + f(\\chi, u) + \\Psi\\zeta, \\qquad y = Y\\chi + S f_s

is augmented into the descriptor system (52) with :math:`\\bar\\chi = [\\chi; f_s]`,
:math:`\\bar E = \\mathrm{diag}(I_n, 0_s)`, :math:`\\bar\\Phi = \\mathrm{diag}(\\Phi, -I_s)`,
:math:`\\bar\\Theta = [\\Theta; 0]`, :math:`\\bar\\Psi = [\\Psi; 0]`,
:math:`\\bar S = [0; I_s]`, :math:`\\bar Y = [Y\\ S]` (printed ``[Y 1]``). The observer (53)

.. math::

    \\dot{\\bar z} = M\\hat\\chi + K(\\bar y - \\bar Y\\hat\\chi) + G\\bar f(\\hat\\chi, u) + GNu,
    \\qquad \\hat\\chi = \\bar z + H\\bar y

with :math:`G\\bar E + H\\bar Y = I`, :math:`M = G\\bar\\Phi`, :math:`N = \\bar\\Theta` has the
error dynamics (61) :math:`\\dot{\\bar\\zeta} = (G\\bar\\Phi - K\\bar Y)\\bar\\zeta + G\\Delta\\bar f
+ G\\bar S f_s + G\\bar\\Psi\\zeta`.

Choices and reconstructions
---------------------------
* G and H: the paper's explicit selection :math:`G = [[I_n, 0], [-Y, 0]]`,
  :math:`H = [0; I_s]` (needs S = I_p, p = s). It gives :math:`G\\bar S = 0`: the
  sensor fault drops out of (61) and the :math:`PG\\bar S` column of (70) is zero.
  The general formulas (62)-(63) (:math:`H = \\Psi(Y\\Psi)^\\dagger + ...`) have the
  wrong dimensions for this G (n x p instead of (n+s) x p) and contradict the
  explicit choice; :math:`U_s, V_s` of (63) are still computed (step 2) and
  reported, not used.
* The gain the LMIs design is :math:`K = P^{-1}Q_s` (step 3, "Q_s = PL" of (71)); it
  is the error injection of (61). Step 5's :math:`L = K(I + \\bar YH) - G\\bar\\Phi H`
  (65) is reported as ``L65``; the observer's actual :math:`\\bar y` gain, from
  :math:`\\hat\\chi = \\bar z + H\\bar y`, is :math:`A_e H + K` with
  :math:`A_e = G\\bar\\Phi - K\\bar Y` (``Ky``). (65) equals it with H of the
  opposite sign. The paper's printed L matches :math:`P^{-1}Q` in its first column
  to 1 % (225.1 vs 222.9, -725.7 vs -723.1, ...), which supports reading its L as K.
* Structural fact (measured and provable): with this G, :math:`\\bar Y\\bar\\zeta`
  obeys :math:`\\dot e_y = -(YK_1 + K_2)e_y` and the state error
  :math:`\\dot e_\\chi = \\Phi e_\\chi - K_1 e_y + \\Psi\\zeta + \\Delta f`: the eigenvalues
  of :math:`\\Phi` are eigenvalues of :math:`A_e` for every K. With every output
  possibly faulty there is no redundancy: :math:`\\hat f_s = y - Y\\hat\\chi` rests on
  the open-loop model. Hence (71) is feasible only for a disk
  :math:`D(\\alpha_s, \\rho_s)` that contains eig(:math:`\\Phi`) (-0.379, -1463.9 for
  the paper's Phi); the printed :math:`\\alpha = r = 0.1` disk (centre +0.1!) is
  infeasible, and so is any disk that excludes them.
* Lipschitz structure: (70) with the unstructured :math:`PG` block and
  :math:`\\bar\\delta = \\mathrm{diag}(\\delta_s I_n, 0)` asks :math:`\\Phi + \\Delta` to be
  robustly stable for every :math:`\\|\\Delta\\| \\le \\delta_s`; the slow mode -0.379
  makes that infeasible for :math:`\\delta_s = 5` (the paper's value). The friction
  term of (8) enters only the velocity row, :math:`f = [0; -N_{frc}/M_p]`, so
  ``f_columns`` (default: the second state) restricts :math:`\\Delta\\bar f` to those
  rows: the (1, 2) block of (70) becomes :math:`PG\\bar B_f` with
  :math:`\\bar B_f = [I_n[:, cols]; 0]` and the (2, 2) block :math:`-\\varphi_s I`.
  ``f_columns=None`` is the paper's unstructured form.
* The fs block of (70) uses :math:`\\varepsilon_s` as the paper (fixed, default 0.1);
  :math:`\\gamma_s` is minimised.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mjfault.errors import ConfigError, InfeasibleDesign
from mjfault.synthesis.common import (
    Design,
    LMIProblem,
    Recheck,
    lmi_design,
    pd_margin,
    solve_lmi,
    spectral_abscissa,
    sym,
)


@dataclass(frozen=True, kw_only=True)
class HydraulicUIODesign(Design):
    """Gains and certificate of the UIO (53) of seed 000.

    gains: ``Ae`` = G Phibar - K Ybar (error matrix of (61)), ``Ky`` = Ae H + K (the
      ybar gain of the z equation), ``GTheta`` = G Thetabar, ``G``, ``H``, ``K``, ``L65``,
      ``Ybar``.
    certificate: ``P, Qs, gamma_s, phi_s, eps_s, delta_s, alpha_s, rho_s, Us, Vs``,
      ``spectral_abscissa``, ``margin70``, ``margin71``, ``eig_Ae``.
    """

    n: int
    s: int


def _mat(name, M, shape=None):
    try:
        A = np.atleast_2d(np.asarray(M, dtype=float))
    except (TypeError, ValueError):
        raise ConfigError(f"design_hydraulic_uio: {name} is not a numeric matrix") from None
    if A.ndim != 2 or not np.all(np.isfinite(A)):
        raise ConfigError(f"design_hydraulic_uio: {name} must be a finite 2-D matrix")
    if shape is not None and A.shape != shape:
        raise ConfigError(f"design_hydraulic_uio: {name} is {A.shape}; allowed: {shape}")
    return A


def augmented_descriptor(Phi, Theta, Psi, Y, S=None):
    """Matrices of (52): Ebar, Phibar, Thetabar, Psibar, Sbar, Ybar."""
    n = Phi.shape[0]
    p = Y.shape[0]
    S = np.eye(p) if S is None else S
    s = S.shape[1]
    Z = np.zeros
    Ebar = np.block([[np.eye(n), Z((n, s))], [Z((s, n)), Z((s, s))]])
    Phibar = np.block([[Phi, Z((n, s))], [Z((s, n)), -np.eye(s)]])
    return (Ebar, Phibar, np.vstack([Theta, Z((s, Theta.shape[1]))]),
            np.vstack([Psi, Z((s, Psi.shape[1]))]), np.vstack([Z((n, s)), np.eye(s)]),
            np.hstack([Y, S]))


@lmi_design
def design_hydraulic_uio(
    model,
    *,
    delta_s: float | None = None,
    f_columns: tuple[int, ...] | None = (1,),
    alpha_s: float = -1000.0,
    rho_s: float = 999.9,
    eps_s: float = 0.1,
    lmi_eps: float = 1e-3,
    margin: float = 0.01,
    region_margin: float = 1e-4,
    gain_weight: float = 1e-2,
    k_max: float = 1e5,
) -> HydraulicUIODesign:
    """Steps 1-5 of seed 000 section 4: LMIs (70) and (71), then K, H, G, N and L (65).

    Parameters
    ----------
    model : the design model (51) (:class:`mjfault.design_models.hydraulic_slider.DesignModel`):
        its Phi, Theta, Psi, Y, S (S = I_p: p sensors, each with its fault) and lipschitz_uio.
    delta_s : Lipschitz constant of (66) (step 1; default the model's; paper: 5).
    f_columns : state rows through which f enters (default (1,): the velocity row, the
        friction term of eq. 8); None = the paper's unstructured (70).
    alpha_s, rho_s : centre and radius of the D-region of Lemma 3 / (71). Must contain
        eig(Phi) (see the module docstring); default: the disk through -0.1 and -1999.9.
    eps_s : the fixed fs-attenuation scalar of (70) (paper: 0.1).
    k_max : bound on ||Qs|| (ours; keeps K bounded).
    lmi_eps : strictness of (70) and the lower bound of P.
    gain_weight : weight of ||Qs||_F / k_max + tr P added to gamma_s (ours): gamma_s alone
        leaves K on a flat optimal face (8 % apart between Clarabel tolerances, measured).
    margin : relative margin of P <= I and of the bound on Qs, so that their numpy
        rechecks have room above the solver's accuracy.
    region_margin : (71) is solved for the disk of radius rho_s (1 - region_margin) and
        rechecked for rho_s. Small: eig(Phi) are eigenvalues of Ae for every K, and the
        paper's slow mode -0.379 lies only 0.28 inside the default disk (2.8e-4 of rho_s).
    """
    Phi, Theta, Psi, Y, S = model.Phi, model.Theta, model.Psi, model.Y, model.S
    delta_s = model.lipschitz_uio if delta_s is None else delta_s
    Phi = _mat("Phi", Phi)
    n = Phi.shape[0]
    if Phi.shape != (n, n):
        raise ConfigError(f"design_hydraulic_uio: Phi is {Phi.shape}; allowed: square")
    Theta = _mat("Theta", np.reshape(Theta, (n, -1)))
    Psi = _mat("Psi", np.reshape(Psi, (n, -1)))
    Y = _mat("Y", Y)
    if Y.shape[1] != n:
        raise ConfigError(f"design_hydraulic_uio: Y is {Y.shape}; allowed: p x {n}")
    p = Y.shape[0]
    S = np.eye(p) if S is None else _mat("S", S)
    if not np.array_equal(S, np.eye(p)):
        raise ConfigError("design_hydraulic_uio: S must be I_p (every output has its own sensor "
                          "fault); the paper's G = [[I, 0], [-Y, 0]], H = [0; I] need it")
    for name, v in (("delta_s", delta_s), ("rho_s", rho_s), ("eps_s", eps_s),
                    ("lmi_eps", lmi_eps), ("k_max", k_max)):
        if not (np.isfinite(v) and v > 0):
            raise ConfigError(f"design_hydraulic_uio: {name} = {v!r}; allowed: finite > 0")
    if not np.isfinite(alpha_s):
        raise ConfigError(f"design_hydraulic_uio: alpha_s = {alpha_s!r}; allowed: finite")
    s = p
    nb = n + s
    Ebar, Phibar, Thetabar, Psibar, Sbar, Ybar = augmented_descriptor(Phi, Theta, Psi, Y, S)
    # step 2: (63), reported only
    YPsi = Y @ Psi
    YPp = np.linalg.pinv(YPsi)
    Us = Psi @ YPp
    Vs = np.eye(p) - YPsi @ YPp
    # step 4 (the paper's explicit selection below (61))
    G = np.block([[np.eye(n), np.zeros((n, s))], [-Y, np.zeros((s, s))]])
    H = np.vstack([np.zeros((n, p)), np.eye(p)])
    chk = np.abs(G @ Ebar + H @ Ybar - np.eye(nb)).max()
    if chk > 1e-12:
        raise InfeasibleDesign(f"design_hydraulic_uio: G Ebar + H Ybar != I ({chk:.1e})")
    GPhi = G @ Phibar
    if f_columns is None:
        Bf = np.eye(nb)
        delta_bar = np.diag(np.r_[np.full(n, delta_s), np.zeros(s)])
    else:
        cols = tuple(int(c) for c in f_columns)
        if not cols or any(not 0 <= c < n for c in cols):
            raise ConfigError(f"design_hydraulic_uio: f_columns = {f_columns!r}; allowed: "
                              f"non-empty state indices in [0, {n})")
        Bf = np.zeros((nb, len(cols)))
        Bf[list(cols), range(len(cols))] = 1.0
        delta_bar = np.diag(np.r_[np.full(n, delta_s), np.zeros(s)])
    nfw = Bf.shape[1]
    d = Psibar.shape[1]

    Z = np.zeros
    Ib = np.eye(nb)
    where = "design_hydraulic_uio"

    def m70(P, X, gam, phis, bmat):
        """The matrix of (70) with X = P G Phibar - Qs Ybar (cvxpy or numpy)."""
        th11 = X + X.T + phis * (delta_bar.T @ delta_bar)
        PGB, PGPsi, PGS = P @ G @ Bf, P @ G @ Psibar, P @ G @ Sbar
        return bmat([
            [th11, PGB, PGPsi, PGS, Ybar.T, Ybar.T],
            [PGB.T, -phis * np.eye(nfw), Z((nfw, d)), Z((nfw, s)), Z((nfw, p)), Z((nfw, p))],
            [PGPsi.T, Z((d, nfw)), -gam * np.eye(d), Z((d, s)), Z((d, p)), Z((d, p))],
            [PGS.T, Z((s, nfw)), Z((s, d)), -eps_s * np.eye(s), Z((s, p)), Z((s, p))],
            [Ybar, Z((p, nfw)), Z((p, d)), Z((p, s)), -gam * np.eye(p), Z((p, p))],
            [Ybar, Z((p, nfw)), Z((p, d)), Z((p, s)), Z((p, p)), -eps_s * np.eye(p)],
        ])

    # (71) on the disk of radius rho_in = rho_s (1 - region_margin), in the congruent
    # form [[-P, X71 / rho], [*, -P]] (the printed [[-P, X71], [*, -rho^2 P]] mixes
    # blocks 1e6 apart, which no solver meets to a useful accuracy)
    rho_in = rho_s * (1.0 - region_margin)

    def m71(P, X, bmat, rho):
        X71 = (X - alpha_s * P) / rho
        return bmat([[-P, X71], [X71.T, -P]])

    def build(cp):
        P = cp.Variable((nb, nb), symmetric=True)
        Qs = cp.Variable((nb, p))
        gam = cp.Variable(nonneg=True)
        phis = cp.Variable(nonneg=True)
        X = P @ GPhi - Qs @ Ybar
        L70 = m70(P, X, gam, phis, cp.bmat)
        L71 = m71(P, X, cp.bmat, rho_in)
        cons = [P >> lmi_eps * Ib, P << (1.0 - margin) * Ib,
                L70 << -lmi_eps * np.eye(L70.shape[0]),
                L71 << 0,
                cp.bmat([[k_max * Ib, Qs], [Qs.T, k_max * np.eye(p)]]) >> margin * k_max * np.eye(nb + p)]
        # gamma alone leaves K = P^-1 Qs free on a flat optimal face (measured: 8 %
        # between Clarabel's tolerances); the gain-norm term (ours) makes it unique
        objective = gam + gain_weight * cp.norm(Qs, "fro") / k_max + gain_weight * cp.trace(P)
        return LMIProblem(objective, cons, {"P": P, "Qs": Qs, "gam": gam, "phis": phis})

    eigs = np.linalg.eigvals(Phi)
    outside = [complex(e) for e in eigs if abs(e - alpha_s) >= rho_s]
    why = (f"; eig(Phi) {outside} lie outside D({alpha_s}, {rho_s}) and are eigenvalues of"
           " G Phibar - K Ybar for every K") if outside else ""
    try:
        sol = solve_lmi(where, "(70)/(71)", build)
    except InfeasibleDesign as exc:
        raise InfeasibleDesign(f"{exc}{why}", residual=exc.residual) from None
    Pv = sym(sol["P"])
    Qv = sol["Qs"]
    K = np.linalg.solve(Pv, Qv)
    Ae = GPhi - K @ Ybar
    # numpy recheck
    gv, pv = float(sol["gam"]), float(sol["phis"])
    rc = Recheck(where, sol)
    M70 = m70(Pv, Pv @ Ae, gv, pv, np.block)
    m70v = rc.neg("LMI (70)", M70, lmi_eps)
    # (71) says ||P^1/2 (Ae - alpha I) P^-1/2|| <= rho_in: rechecked in that form, which
    # has the radius margin rho_s - rho_in at the scale rho_s
    w, V = np.linalg.eigh(Pv)
    Ph, Phi_ = (V * np.sqrt(w)) @ V.T, (V / np.sqrt(w)) @ V.T
    smax = float(np.linalg.norm(Ph @ (Ae - alpha_s * Ib) @ Phi_, 2))
    m71v = rc.scalar("LMI (71), the D-region of radius rho_s", rho_s - smax, rho_s - rho_in, rho_s)
    rc.pos("P > 0", Pv, lmi_eps)
    rc.below("P <= I", Pv, 1.0, margin)
    rc.pos("||Qs|| <= k_max", np.block([[k_max * Ib, Qv], [Qv.T, k_max * np.eye(p)]]),
           margin * k_max)
    eig = np.linalg.eigvals(Ae)
    absc = spectral_abscissa(Ae)
    rc.fact("G Phibar - K Ybar Hurwitz", -absc, 1e-9)
    rc.fact("eig(Ae) inside the D-region", rho_s - float(np.abs(eig - alpha_s).max()), 0.0, rho_s)
    Ky = Ae @ H + K
    L65 = K @ (np.eye(p) + Ybar @ H) - GPhi @ H
    return HydraulicUIODesign(
        gains={"Ae": Ae, "Ky": Ky, "GTheta": G @ Thetabar, "G": G, "H": H, "K": K,
               "L65": L65, "Ybar": Ybar},
        certificate={"P": Pv, "Qs": Qv, "gamma_s": gv, "phi_s": pv, "eps_s": float(eps_s),
                     "delta_s": float(delta_s), "alpha_s": float(alpha_s), "rho_s": float(rho_s),
                     "Us": Us, "Vs": Vs, "spectral_abscissa": absc, "margin70": m70v,
                     "margin71": m71v, "eig_Ae": eig},
        solver_status=sol.record.status,
        margin=min(m70v, m71v),
        checks=rc.checks,
        residuals={"GE_plus_HY": float(chk), "GSbar": float(np.abs(G @ Sbar).max())},
        n=n, s=s,
    )
