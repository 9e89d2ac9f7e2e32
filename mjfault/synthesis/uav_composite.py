r"""Fault diagnosis observer, disturbance observer and sliding surface of seed 003.

Seed: ``003_05df4b6d9b2c6654.txt`` (Zhang, Zhu, Yi, Electronics 2021), sections
3-4, for the system (1) with every state measured (the observers (2), (7)-(8)
use x itself):

.. math::

    \dot x = A x + B_1 (u + F) + B_2 d, \qquad d = V w, \quad \dot w = W w \quad (1), (4)

One pure function, :func:`design_uav_composite`, returns a rechecked
:class:`CompositeDesign` with

* the FDO gain :math:`L_1 = P_1^{-1} R_1` from LMI (11) (Theorem 1),

  .. math::

     \begin{bmatrix} \mathrm{sym}(R_1 B_1) + 2\alpha P_1 & P_1 & R_1 B_2 \\
     P_1 & -\lambda_0^2 I & 0 \\ B_2^T R_1^T & 0 & -\lambda_1^2 I \end{bmatrix} < 0,

  so that the fault error of (3), :math:`\dot e_F = L_1 B_1 e_F - L_1 B_2 e_d - \dot F`,
  is input-to-state stable;
* the DO gain :math:`L_2 = P_2^{-1} R_2` from LMI (15) (Theorem 2),

  .. math::

     \begin{bmatrix} \mathrm{sym}(P_2 W + R_2 B_2 V) + 2\alpha P_2 & R_2 B_1 \\
     B_1^T R_2^T & -\lambda_2^2 I \end{bmatrix} < 0,

  for the error (9), :math:`\dot e_w = (W + L_2 B_2 V) e_w - L_2 B_1 e_F`
  (:math:`R_2 B_1 = P_2 L_2 B_1`: the garbled "R 0 B 1" block);
* the sliding-surface matrix :math:`P_3` of (19), :math:`s = B_1^T P_3 x`, from
  (20) written for :math:`X = P_3^{-1}` (a congruence, which makes it an LMI),
  with our decay rate :math:`\beta` of the sliding motion:

  .. math::

     A X + X A^T + 2\beta X - \gamma^{-1} B_1 B_1^T + \eta^2 B_u B_u^T < 0, \qquad
     B_u = \bar B_1 \bar B_1^{+} B_2 ,

  with :math:`\bar B_1` an orthonormal basis of null(:math:`B_1^T`), so that
  :math:`B_1 B_1^{+} + \bar B_1 \bar B_1^{+} = I` and :math:`B_u` is the
  unmatched part of :math:`B_2` (the proof of Theorem 3);
* what the controller (22) needs: :math:`G = (B_1^T P_3 B_1)^{-1} B_1^T P_3`,
  :math:`H = G B_2` (below (22)) and :math:`B_1^T P_3 B_1`.

What is ours, not the paper's
-----------------------------
* **The decay rate** :math:`\alpha` in (11) and (15) (``decay``). As printed,
  both LMIs only ask for *some* stable error dynamics; with P free they are
  met by arbitrarily slow observers. The paper's own gains give
  :math:`|L_1 B_1| \approx 1.5` /s in both models, too slow for the
  sinusoidal fault of Model 2 (:math:`|\dot F| = 0.5`: the error of (3)
  alone is :math:`0.5/|j + 1.5|`, an NRMSE near 0.2).
* **Normalisation and objective.** :math:`P_1 \succeq I`, :math:`P_2 \succeq I`
  and the smallest Frobenius norm of :math:`R_1`, :math:`R_2` (the gains
  multiply the measurement noise); :math:`X \succeq I`, :math:`\min
  \mathrm{tr}\, X` for (20). The paper prints no objective. (20) is not
  homogeneous in X: the bound :math:`X \succeq I` fixes the scale and with it
  the surface, and it is kept apart from the LMIs' strictness margin so that
  the surface does not depend on a solver tolerance.
* **The sliding motion's decay rate** :math:`\beta` (``sliding_decay``, 0.05
  /s): with :math:`\beta = 0` the minimal-trace X is almost I and the
  sliding motion keeps a 0.012 /s mode (slower than the design model's own
  phugoid); (20) stays feasible up to :math:`\beta \approx 0.056` for both
  models of section 5.
* The sign of the :math:`\eta` term of (20) is lost in the extraction: the
  proof bounds the unmatched term by Young's inequality, so it enters with
  :math:`+\eta^{2}` (printed) and the bound with :math:`\eta^{-2}\omega_2^2`.
* :math:`\lambda_0` is not printed for either model (only :math:`\lambda_1 =
  \lambda_2`, :math:`\gamma`, :math:`\eta`, h): ``lambda0`` defaults to 1.

The rechecks (numpy, after the solve): the margins of (11), (15), (20); the
coupled error matrix of (10),

.. math::

    \dot\rho = \begin{bmatrix} W + L_2 B_2 V & -L_2 B_1 \\ -L_1 B_2 V & L_1 B_1
    \end{bmatrix}\rho + \begin{bmatrix} 0 \\ -I \end{bmatrix}\dot F, \quad
    \rho = (e_w, e_F),

must be Hurwitz (the two theorems bound each error given the other; only the
coupled matrix says the pair converges); and the sliding motion (the
equivalent control on :math:`s = 0`), :math:`(I - B_1 G) A`, must be stable
apart from its structural zero eigenvalue along :math:`B_1`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from mjfault.errors import ConfigError, InfeasibleDesign
from mjfault.synthesis.common import (
    Design,
    LMIProblem,
    Recheck,
    lmi_design,
    lmi_margin,
    pd_margin,
    solve_lmi,
    spectral_abscissa,
    sym,
)

__all__ = ["CompositeDesign", "design_uav_composite", "lmi11", "lmi15", "lmi20"]

@dataclass(frozen=True)
class CompositeDesign(Design):
    """:class:`~mjfault.synthesis.common.Design` of seed 003 plus the model it was made for.

    gains: ``L1`` (m1, n), ``L2`` (q, n), ``P3`` (n, n), ``G`` (m1, n),
    ``H`` (m1, m2), ``B1P3B1`` (m1, m1). certificate: ``P1``, ``P2``, ``X``
    (= P3^-1), the LMI margins, ``coupled_eigs`` (of (10)), ``sliding_eigs``
    (of (I - B1 G) A without its zero along B1), both as rows (real, imag),
    ``decay``, and the parameters used.
    """

    A: np.ndarray | None = None
    B1: np.ndarray | None = None
    B2: np.ndarray | None = None
    W: np.ndarray | None = None
    V: np.ndarray | None = None


def lmi11(P1, R1, B1, B2, decay, lambda0, lambda1) -> np.ndarray:
    """The matrix of LMI (11) with our decay term, for given numeric P1, R1."""
    m1, m2 = B1.shape[1], B2.shape[1]
    RB1 = R1 @ B1
    return np.block([
        [RB1 + RB1.T + 2 * decay * P1, P1, R1 @ B2],
        [P1, -lambda0 ** 2 * np.eye(m1), np.zeros((m1, m2))],
        [(R1 @ B2).T, np.zeros((m2, m1)), -lambda1 ** 2 * np.eye(m2)],
    ])


def lmi15(P2, R2, W, V, B1, B2, decay, lambda2) -> np.ndarray:
    """The matrix of LMI (15) with our decay term."""
    S = P2 @ W + R2 @ B2 @ V
    m1 = B1.shape[1]
    return np.block([[S + S.T + 2 * decay * P2, R2 @ B1],
                     [(R2 @ B1).T, -lambda2 ** 2 * np.eye(m1)]])


def unmatched_part(B1: np.ndarray, B2: np.ndarray) -> np.ndarray:
    r""":math:`B_u = \bar B_1 \bar B_1^+ B_2`: the part of B2 outside range(B1)."""
    Bbar = scipy.linalg.null_space(B1.T)
    return Bbar @ np.linalg.pinv(Bbar) @ B2


def lmi20(X, A, B1, B2, gamma, eta, sliding_decay=0.0) -> np.ndarray:
    """(20) in X = P3^-1: A X + X A^T + 2 beta X - B1 B1^T / gamma + eta^2 Bu Bu^T."""
    Bu = unmatched_part(B1, B2)
    return A @ X + X @ A.T + 2 * sliding_decay * X - B1 @ B1.T / gamma + eta ** 2 * Bu @ Bu.T


def _pairs(eigs) -> np.ndarray:
    """Eigenvalues as rows (real, imaginary), sorted: plain floats for JSON."""
    eigs = np.sort_complex(np.asarray(eigs, dtype=complex))
    return np.column_stack([eigs.real, eigs.imag])


def _positive(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
        raise ConfigError(f"design_uav_composite: {name} = {value!r}; must be a finite number > 0")
    return float(value)


@lmi_design
def design_uav_composite(model, *, lambda0: float = 1.0, lambda1: float = 1.0,
                         lambda2: float = 1.0, gamma: float = 1.0, eta: float = 0.1,
                         decay: float = 4.0, sliding_decay: float = 0.05, margin: float = 1e-2,
                         tie_weight: float = 1e-3) -> CompositeDesign:
    """Gains of the FDO (2), the DO (7)-(8) and the sliding surface (19) for ``model`` (the design
    model (26), :class:`mjfault.design_models.uav_longitudinal.DesignModel`: its A, B1, B2 and the
    exosystem's W, V); see the module doc.

    ``margin``: every inequality is imposed with it (P1, P2, X >= (1 + margin) I, (11),
    (15), (20) <= -margin I) so that the numpy rechecks have room above the solver's
    accuracy. ``tie_weight``: weight of tr P1, tr P2 next to ||R1||, ||R2||.
    """

    A, B1, B2, W, V = (np.atleast_2d(np.asarray(M, dtype=float))
                       for M in (model.A, model.B1, model.B2, model.W, model.V))
    n, m1 = B1.shape
    m2 = B2.shape[1]
    q = W.shape[0]
    if A.shape != (n, n) or B2.shape[0] != n or W.shape != (q, q) or V.shape != (m2, q):
        raise ConfigError(f"design_uav_composite: shapes A {A.shape}, B1 {B1.shape}, B2 {B2.shape}, "
                          f"W {W.shape}, V {V.shape} do not fit (1) and (4)")
    lambda0, lambda1, lambda2, gamma, eta, decay, sliding_decay = (
        _positive(k, v) for k, v in (("lambda0", lambda0), ("lambda1", lambda1), ("lambda2", lambda2),
                                     ("gamma", gamma), ("eta", eta), ("decay", decay),
                                     ("sliding_decay", sliding_decay)))

    where = "seed 003"
    Im1, Iq, In = np.eye(m1), np.eye(q), np.eye(n)

    # LMI (11): the fault diagnosis observer. Objective (ours): the smallest ||R1||_F
    # (the gain multiplies the measurement noise) plus tr P1, which fixes P1 where
    # ||R1|| alone would leave it free.
    def build11(cp):
        P1 = cp.Variable((m1, m1), symmetric=True)
        R1 = cp.Variable((m1, n))
        M11 = cp.bmat([
            [R1 @ B1 + (R1 @ B1).T + 2 * decay * P1, P1, R1 @ B2],
            [P1, -lambda0 ** 2 * Im1, np.zeros((m1, m2))],
            [(R1 @ B2).T, np.zeros((m2, m1)), -lambda1 ** 2 * np.eye(m2)],
        ])
        cons = [0.5 * (M11 + M11.T) << -margin * np.eye(2 * m1 + m2),
                P1 >> (1.0 + margin) * Im1]
        return LMIProblem(cp.norm(R1, "fro") + tie_weight * cp.trace(P1), cons, {"P1": P1, "R1": R1})

    s11 = solve_lmi(where, "LMI (11)", build11)
    P1v, R1v = sym(s11["P1"]), s11["R1"]
    L1 = np.linalg.solve(P1v, R1v)

    # LMI (15): the disturbance observer (same objective)
    def build15(cp):
        P2 = cp.Variable((q, q), symmetric=True)
        R2 = cp.Variable((q, n))
        S = P2 @ W + R2 @ B2 @ V
        M15 = cp.bmat([[S + S.T + 2 * decay * P2, R2 @ B1], [(R2 @ B1).T, -lambda2 ** 2 * Im1]])
        cons = [0.5 * (M15 + M15.T) << -margin * np.eye(q + m1), P2 >> (1.0 + margin) * Iq]
        return LMIProblem(cp.norm(R2, "fro") + tie_weight * cp.trace(P2), cons, {"P2": P2, "R2": R2})

    s15 = solve_lmi(where, "LMI (15)", build15)
    P2v, R2v = sym(s15["P2"]), s15["R2"]
    L2 = np.linalg.solve(P2v, R2v)

    # (20) in X = P3^-1: the sliding surface
    Bu = unmatched_part(B1, B2)

    def build20(cp):
        X = cp.Variable((n, n), symmetric=True)
        M20 = A @ X + X @ A.T + 2 * sliding_decay * X - B1 @ B1.T / gamma + eta ** 2 * Bu @ Bu.T
        cons = [0.5 * (M20 + M20.T) << -margin * In, X >> (1.0 + margin) * In]
        return LMIProblem(cp.trace(X), cons, {"X": X})

    s20 = solve_lmi(where, "inequality (20)", build20)
    Xv = sym(s20["X"])
    P3 = np.linalg.inv(Xv)
    P3 = 0.5 * (P3 + P3.T)
    B1P3B1 = B1.T @ P3 @ B1
    G = np.linalg.solve(B1P3B1, B1.T @ P3)
    H = G @ B2

    # numpy rechecks
    rc = Recheck(where, s11, s15, s20)
    margins = {
        "lmi11": rc.neg("LMI (11)", lmi11(P1v, R1v, B1, B2, decay, lambda0, lambda1), margin),
        "lmi15": rc.neg("LMI (15)", lmi15(P2v, R2v, W, V, B1, B2, decay, lambda2), margin),
        "lmi20_X": rc.neg("(20) in X = P3^-1", lmi20(Xv, A, B1, B2, gamma, eta, sliding_decay),
                          margin),
        "P1": rc.pos("P1 >= I", P1v, margin, bound=1.0),
        "P2": rc.pos("P2 >= I", P2v, margin, bound=1.0),
        "X": rc.pos("X >= I", Xv, margin, bound=1.0),
        "P3": pd_margin(P3),
    }
    # (20) in P3 itself, as printed (a congruence of the X form: same sign, P3's scale)
    margins["lmi20"] = lmi_margin(P3 @ A + A.T @ P3 + 2 * sliding_decay * P3
                                  - P3 @ B1 @ B1.T @ P3 / gamma + eta ** 2 * P3 @ Bu @ Bu.T @ P3)
    rc.fact("(20) in P3 = X^-1 (a congruence of the X form)", margins["lmi20"], 0.0)
    coupled = np.block([[W + L2 @ B2 @ V, -L2 @ B1], [-L1 @ B2 @ V, L1 @ B1]])
    sliding = (np.eye(n) - B1 @ G) @ A
    sliding_eigs = np.linalg.eigvals(sliding)
    abscissa = spectral_abscissa(coupled)
    rc.fact("the coupled error matrix (10) Hurwitz", -abscissa, 1e-9)
    # the sliding motion: n - m1 eigenvalues < 0 and m1 structural zeros (along B1)
    order = np.argsort(np.abs(sliding_eigs))
    rc.fact("(I - B1 G) A: m1 structural zeros along B1",
            -float(np.abs(sliding_eigs[order[:m1]]).max()), -1e-6 * max(1.0, np.abs(A).max()))
    rc.fact("(I - B1 G) A: the sliding motion is stable", -float(sliding_eigs[order[m1:]].real.max()),
            1e-9)
    certificate = {
        "P1": P1v, "P2": P2v, "X": Xv, "decay": decay, "lambda0": lambda0, "lambda1": lambda1,
        "lambda2": lambda2, "gamma": gamma, "eta": eta, "sliding_decay": sliding_decay,
        "coupled_eigs": _pairs(np.linalg.eigvals(coupled)),
        "sliding_eigs": _pairs(sliding_eigs[order[m1:]]),
        **{f"margin_{k}": v for k, v in margins.items()},
    }
    return CompositeDesign(
        gains={"L1": L1, "L2": L2, "P3": P3, "G": G, "H": H, "B1P3B1": B1P3B1},
        certificate=certificate, solver_status=s20.record.status,
        margin=min(v for k, v in margins.items() if k != "lmi20"),
        checks=rc.checks,
        residuals={"lmi20_in_P3": margins["lmi20"]},
        A=A, B1=B1, B2=B2, W=W, V=V,
    )
